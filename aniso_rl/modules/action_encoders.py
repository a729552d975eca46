"""LeWM's action encoder: one embedding per action block.

The 5 raw actions between kept frames are concatenated into a block (10-D for 2-D actions, 25-D for
Cube), z-scored with the dataset statistics (done by the data pipeline), then embedded with
Conv1d(k=1, to 10) -> Linear(10, 768) -> SiLU -> Linear(768, 192) (0.16 M parameters for 10-D blocks).
A kernel-1 Conv1d over time is a per-step linear map; we keep the Conv1d for parameter parity.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .onednn import fused_linear_applies, onednn_linear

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

    def inference(self, actions: Tensor) -> Tensor:
        """:meth:`forward` without autograd (the planner embeds 10 envs x 300 candidates x 5 blocks per CEM
        iteration): on CPU the kernel-1 Conv1d folded into the first Linear (two affine maps: one), SiLU in
        its oneDNN epilogue, the second Linear with its bias in the epilogue. Equal to :meth:`forward` to
        float rounding; ``forward`` itself where the fused kernels do not apply (autograd, autocast,
        :func:`~aniso_rl.modules.onednn.reference_kernels`). Measured [15000, 10] -> 256 + SiLU, fp32:
        1.16 ms fused vs 9.0 ms as Linear then SiLU.

        On an accelerator the Conv1d runs as the matmul it is: torch lets cuDNN convolutions compute
        float32 in TF32 by default (``torch.backends.cudnn.allow_tf32``, 10 mantissa bits), float32 matmuls
        not (``torch.backends.cuda.matmul.allow_tf32``), so the planner's fp32 candidates stay fp32."""
        first, _, last = self.mlp
        if actions.device.type != "cpu":
            if actions.ndim < 2 or actions.shape[-1] != self.action_dim:
                raise ValueError(f"actions must be [..., T, {self.action_dim}], got {tuple(actions.shape)}")
            return self.mlp(torch.nn.functional.linear(actions, self.conv.weight[:, :, 0], self.conv.bias))
        if not fused_linear_applies(actions, first.weight, (torch.float32, torch.bfloat16)):
            return self(actions)
        if actions.ndim < 2 or actions.shape[-1] != self.action_dim:
            raise ValueError(f"actions must be [..., T, {self.action_dim}], got {tuple(actions.shape)}")
        weight, bias = self._folded_first_layer()
        h = onednn_linear(actions, weight, bias, "swish")
        return onednn_linear(h, last.weight, last.bias, "none")

    def _folded_first_layer(self) -> tuple[Tensor, Tensor]:
        """Conv1d(k=1) then Linear as one Linear: W' = W1 Wc, b' = W1 bc + b1 (float64; cached until a weight
        changes)."""
        first = self.mlp[0]
        tensors = (self.conv.weight, self.conv.bias, first.weight, first.bias)
        version = tuple((t.data_ptr(), t._version) for t in tensors if t is not None)
        cached = getattr(self, "_folded", None)
        if cached is None or cached[0] != version:
            with torch.no_grad():
                conv_w = self.conv.weight.double()[:, :, 0]  # [conv_dim, A]
                weight = first.weight.double() @ conv_w  # [hidden, A]
                bias = (first.bias.double() if first.bias is not None
                        else torch.zeros(weight.shape[0], dtype=torch.float64))
                if self.conv.bias is not None:
                    bias = bias + first.weight.double() @ self.conv.bias.double()
                cached = self._folded = (version, weight.to(first.weight.dtype), bias.to(first.weight.dtype))
        return cached[1], cached[2]
