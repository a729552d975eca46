"""The open-loop prediction term: the world model's own multi-step rollout against the encoded frames.

Shape letters: B clips, T frames per clip, D latent dim, A action-block dim, S rollout steps.

LeWM's prediction term is teacher-forced: every predicted frame is conditioned on encoded real frames.
A planner never sees those: from one real frame it feeds the predictor's outputs back for H blocks
(``world_model.rollout``), so errors compound over the horizon. This term trains that computation:

    z_hat_1 .. z_hat_S = world_model.rollout(z_0, a_0 .. a_{S-1})        (c = 1 real frame, as a plan)
    loss_open_loop     = coeff * mean((z_hat_{1..S} - z_{1..S})^2)        (over batch, steps and features)

with gradient into the encoder, the action encoder and the predictor (no stop-gradient, as LeWM's term);
``stop_gradient_targets=True`` detaches the targets z_1 .. z_S, so the encoder learns from the term only
through the rollout's start z_0 (the targets no longer move towards what the predictor finds easy to reach).
It is an option of :class:`~aniso_rl.objectives.LeWMLoss` (``open_loop_steps``, default 0: LeWM's loss
exactly), a lever on the dynamics where planning on the latent rollout loses most against the same search
on the true simulator with the latent cost (docs/planning.md, "Where planning fails").
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from ..validation import as_int

__all__ = ["open_loop_loss"]


def open_loop_loss(world_model, embeddings: Tensor, actions: Tensor, steps: int, *,
                   reduction: str = "mean", stop_gradient_targets: bool = False) -> Tensor:
    """MSE between the rollout of ``steps`` action blocks from each clip's first latent and the next latents.

    Args:
        world_model: a :class:`~aniso_rl.modules.LatentWorldModel` whose ``rollout`` is differentiable (LeWM's).
        embeddings: encoded frames z_0 .. z_{T-1} ``[B, T, D]``, T >= ``steps`` + 1.
        actions: z-scored action blocks ``[B, T, A]`` (block t is taken from frame t; NaN read as 0).
        steps: S >= 1, the blocks rolled out (a plan's horizon H: 5 at the cpu and paper presets).
        reduction: ``"mean"`` (a scalar) or ``"none"`` (the squared errors ``[B, S, D]``), in fp32.
        stop_gradient_targets: detach z_1 .. z_S (the value is the same; only the gradient changes).

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> model = LeWorldModel(world_model_config("smoke", action_dim=2))
        >>> z, a = torch.randn(3, 6, 32), torch.randn(3, 6, 2)
        >>> loss = open_loop_loss(model, z, a, steps=5)
        >>> loss.shape, open_loop_loss(model, z, a, steps=5, reduction="none").shape
        (torch.Size([]), torch.Size([3, 5, 32]))
    """
    steps = as_int("steps", steps, low=1)
    if reduction not in ("mean", "none"):
        raise ValueError(f"reduction must be 'mean' or 'none', got {reduction!r}")
    if embeddings.ndim != 3 or actions.ndim != 3 or embeddings.shape[:2] != actions.shape[:2]:
        raise ValueError(f"expected embeddings [B, T, D] and actions [B, T, A] with the same B, T; got "
                         f"{tuple(embeddings.shape)} and {tuple(actions.shape)}")
    if embeddings.shape[1] < steps + 1:
        raise ValueError(f"{steps} open-loop steps need clips of at least {steps + 1} frames, got "
                         f"T = {embeddings.shape[1]} (preset.train.num_frames)")
    blocks = torch.nan_to_num(actions[:, :steps], nan=0.0)
    predicted = world_model.rollout(embeddings[:, :1], blocks)  # [B, S, D]
    targets = embeddings[:, 1:steps + 1]
    if stop_gradient_targets:
        targets = targets.detach()
    return F.mse_loss(predicted.float(), targets.float(), reduction=reduction)
