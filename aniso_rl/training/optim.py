"""LeWM's optimiser recipe: AdamW groups (model / target logits), warmup + cosine stepped per batch.

LEWM_REFERENCE.md "Training": AdamW, lr 5e-5, weight decay 1e-3 for the model and 0 for the target
logits (paper Table "Implementation settings": same learning-rate schedule for both), linear warmup over
the first 1 % of the budget, then cosine to 0, stepped every batch; gradient clipping at norm 1.0 (done
by the trainer). The Lambda-Reg logits are clipped into the kappa box after every optimiser step
through a step post-hook registered here.
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["make_optimizer", "warmup_cosine_schedule", "warmup_cosine_factor"]


def make_optimizer(
    model_parameters,
    target_parameters=(),
    *,
    lr: float = 5e-5,
    weight_decay: float = 1e-3,
    betas: tuple[float, float] = (0.9, 0.999),
    eps: float = 1e-8,
    clip_modules: tuple[nn.Module, ...] = (),
) -> torch.optim.AdamW:
    """AdamW with two groups: ``model`` (weight decay) and ``target`` (the Lambda-Reg logits, decay 0).

    Args:
        model_parameters: encoder / predictor / projector / action-encoder parameters.
        target_parameters: the target logits (``LeWMLoss.target_parameters()``), possibly empty.
        lr, weight_decay, betas, eps: AdamW settings (LeWM: 5e-5, 1e-3, torch's defaults).
        clip_modules: modules with a ``clip_()`` method (e.g. the ``LeWMLoss``) called after every step.

    Example:
        >>> from aniso_rl.objectives import GaussianTarget
        >>> target = GaussianTarget(4, kappa=2.0)
        >>> opt = make_optimizer(nn.Linear(2, 2).parameters(), target.parameters(), clip_modules=(target,))
        >>> [g["weight_decay"] for g in opt.param_groups]
        [0.001, 0.0]
    """
    groups = [{"params": list(model_parameters), "weight_decay": weight_decay, "name": "model"}]
    target_parameters = list(target_parameters)
    if target_parameters:
        groups.append({"params": target_parameters, "weight_decay": 0.0, "name": "target"})
    opt = torch.optim.AdamW(groups, lr=lr, betas=betas, eps=eps)
    for module in clip_modules:
        opt.register_step_post_hook(lambda *_, m=module: m.clip_())
    return opt


def warmup_cosine_factor(step: int, total_steps: int, warmup_steps: int, min_factor: float = 0.0) -> float:
    """Learning-rate multiplier: linear warmup 1/w .. 1 over ``warmup_steps``, then cosine to ``min_factor``."""
    if total_steps <= 0:
        raise ValueError(f"total_steps must be positive, got {total_steps}")
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    progress = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    return min_factor + (1 - min_factor) * 0.5 * (1 + math.cos(math.pi * progress))


def warmup_cosine_schedule(
    optimizer: torch.optim.Optimizer, total_steps: int, warmup_fraction: float = 0.01, min_factor: float = 0.0
) -> torch.optim.lr_scheduler.LambdaLR:
    """LambdaLR with :func:`warmup_cosine_factor` for all groups (LeWM: warmup over 1 % of the budget)."""
    warmup = max(1, int(round(warmup_fraction * total_steps)))
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: warmup_cosine_factor(s, total_steps, warmup, min_factor)
    )
