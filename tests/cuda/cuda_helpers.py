"""Helpers of the CUDA tests (imported as ``cuda_helpers``: pytest puts this folder on ``sys.path``)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import nn


def clip_batch(batch: int, image_size: int, action_dim: int, seed: int = 0) -> TensorDict:
    """Random clips ``[batch, 4]`` (pixels ``[batch, 4, 3, image_size, image_size]``, actions ``[batch, 4,
    action_dim]``) on the CPU, drawn from their own generator: the Trainer moves them to its device."""
    gen = torch.Generator().manual_seed(seed)
    return TensorDict({"pixels": torch.randn(batch, 4, 3, image_size, image_size, generator=gen),
                       "action": torch.randn(batch, 4, action_dim, generator=gen)}, [batch, 4])


def flat_parameters(module: nn.Module) -> torch.Tensor:
    """Every parameter of ``module``, detached, flattened and on the CPU."""
    return torch.cat([p.detach().reshape(-1).cpu() for p in module.parameters()])


def randomise(model: nn.Module, scale: float = 0.15, seed: int = 0) -> nn.Module:
    """Every matrix of ``model`` drawn from N(0, scale^2) on the CPU, in eval mode (tests/conftest.py's:
    AdaLN-zero makes a fresh predictor ignore the actions, and the ranking would compare ties)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            if p.ndim > 1:
                p.copy_(torch.randn(p.shape, generator=gen) * scale)
    return model.eval()
