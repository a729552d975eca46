"""LeWM's action encoder: one embedding per action block.

The 5 raw actions between kept frames are concatenated into a block (10-D for 2-D actions, 25-D for
Cube), z-scored with the dataset statistics (done by the data pipeline), then embedded with
Conv1d(k=1, to 10) -> Linear(10, 768) -> SiLU -> Linear(768, 192) (0.16 M parameters for 10-D blocks).
A kernel-1 Conv1d over time is a per-step linear map; we keep the Conv1d for parameter parity.
"""

from __future__ import annotations

from torch import Tensor, nn

__all__ = ["ActionEncoder"]


class ActionEncoder(nn.Module):
    """Embed action blocks [..., T, A] into [..., T, D].

    Args:
        action_dim: A, the block size (frameskip x raw action dim; 10 for 2-D actions).
        embed_dim: D (192). hidden_dim: MLP hidden size (768). conv_dim: Conv1d output channels (10).

    Example:
        >>> import torch
        >>> ActionEncoder(10)(torch.randn(8, 4, 10)).shape
        torch.Size([8, 4, 192])
    """

    def __init__(self, action_dim: int, embed_dim: int = 192, hidden_dim: int = 768, conv_dim: int = 10):
        super().__init__()
        self.action_dim, self.embed_dim = action_dim, embed_dim
        self.conv = nn.Conv1d(action_dim, conv_dim, kernel_size=1)
        self.mlp = nn.Sequential(nn.Linear(conv_dim, hidden_dim), nn.SiLU(), nn.Linear(hidden_dim, embed_dim))

    def forward(self, actions: Tensor) -> Tensor:
        if actions.ndim < 2 or actions.shape[-1] != self.action_dim:
            raise ValueError(f"actions must be [..., T, {self.action_dim}], got {tuple(actions.shape)}")
        lead, (t, a) = actions.shape[:-2], actions.shape[-2:]
        x = actions.reshape(-1, t, a).transpose(1, 2)  # [B, A, T]: Conv1d channels = block dims
        x = self.conv(x).transpose(1, 2)  # [B, T, conv_dim]
        return self.mlp(x).reshape(*lead, t, self.embed_dim)
