"""Latent costs of ranking candidates under one world model (paper Eq. ``ranking_costs``).

Shape letters: N candidates per case, H environment steps (raw actions), a raw action dim, k frameskip,
Hb = H / k action blocks, A action-block dim (k * a), D latent dim, h w image size, c context frames.

* J_enc = ||f(o_H) - f(o_g)||^2 on the reached observation (representation only): :func:`encoded_costs`.
* J_pred = ||z^_H - f(o_g)||^2 from the predictor rollout (the planner's cost): :func:`predicted_costs`.

Both are the planner's own pieces, not copies: the distance and the terminal cost are
:class:`~aniso_rl.goal_costs.GoalCost`'s, raw actions become model blocks through the planning env's
:func:`~aniso_rl.envs.transforms.normalize_blocks`, and the model is switched to eval mode (and found on
its device) by the planner's helpers. Every function needs only the ``encode(pixels [.., 3, h, w]) -> [.., D]``
and ``rollout(embeddings [B, c, D], actions [B, N, Hb, A]) -> [B, N, Hb, D]`` of a
:class:`~aniso_rl.modules.LatentWorldModel`; it need not be an ``nn.Module``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor

from ..envs.transforms import normalize_blocks
from ..goal_costs import GoalCost, TerminalGoalCost, squared_distance
from ..modules.utils import eval_mode, module_device
from ._model_input import default_preprocess
from .ranking_cases import RankingCase

__all__ = ["action_blocks", "squared_distance", "terminal_cost", "encoded_costs", "predicted_costs"]

#: LeWM's planning cost ||z^_Hb - z_g||^2: predicted [B, N, Hb, D], goal [B, D] -> [B, N] (the planner's
#: :class:`~aniso_rl.planners.TerminalGoalCost`). Any ``aniso_rl.planners.GoalCost`` (e.g. a cumulative
#: cost) can be passed as ``planner_cost`` instead.
terminal_cost = TerminalGoalCost()

#: The training pipeline floors the action std at this value (``aniso_rl.data.replay.ClipTransform``).
_STD_FLOOR = 1e-6


def action_blocks(actions, frameskip: int, mean=None, std=None) -> Tensor:
    """Raw actions [.., H, a] -> model action blocks [.., H / k, k * a], z-scored per raw dim first
    (the training pipeline's order, ``aniso_rl.data.replay.ClipTransform``; the planner's
    :func:`~aniso_rl.envs.transforms.normalize_blocks` on each block of k steps).

    Args:
        actions: raw actions (array or tensor).
        frameskip: k.
        mean, std: dataset statistics per raw dim [a] (or per block dim [k * a]); ``None``: 0 and 1.
            The std is floored at 1e-6 as in training.

    Example:
        >>> action_blocks(torch.arange(20.).reshape(10, 2), 5).shape
        torch.Size([2, 10])
    """
    x = torch.as_tensor(np.asarray(actions) if not isinstance(actions, Tensor) else actions, dtype=torch.float32)
    if x.shape[-2] % frameskip:
        raise ValueError(f"H = {x.shape[-2]} is not a multiple of frameskip {frameskip}")
    if std is not None:
        std = torch.as_tensor(std, dtype=torch.float32).clamp_min(_STD_FLOOR)
    raw = x.unflatten(-2, (x.shape[-2] // frameskip, frameskip))  # [.., Hb, k, a]
    return normalize_blocks(raw, mean, std)


def _device(model, device) -> torch.device:
    """``device`` if given, else the model's (:func:`~aniso_rl.modules.module_device`: the CPU for a plain object)."""
    return module_device(model) if device is None else torch.device(device)


def _encode(model, pixels, preprocess, device, batch_size) -> Tensor:
    """Encode [M, ...] pixels in chunks -> [M, D] float64 on the CPU."""
    out = []
    for i in range(0, len(pixels), batch_size):
        x = preprocess(pixels[i : i + batch_size]).to(device)
        out.append(model.encode(x).double().cpu())
    return torch.cat(out)


def encoded_costs(model, case: RankingCase, *, preprocess: Callable | None = None,
                  cost: Callable[[Tensor, Tensor], Tensor] = squared_distance,
                  batch_size: int = 256, device=None) -> np.ndarray:
    """J_enc [N] = cost(f(o_H(U)), f(o_g)): the representation alone, no predictor.

    Args:
        model: anything with ``encode``.
        case: needs ``reached_pixels``.
        preprocess: pixels -> model input [.., 3, h, w]; default: uint8 through ``to_model_pixels``
            (no resize), float as is.
        cost: terminal cost (default squared distance; ordering is scale-invariant).
    """
    if case.reached_pixels is None:
        raise ValueError(f"case {case.case_id} has no reached_pixels: J_enc needs o_H")
    preprocess = preprocess or default_preprocess
    dev = _device(model, device)
    with torch.inference_mode(), eval_mode(model):
        z_goal = model.encode(preprocess(case.goal_pixels).to(dev).unsqueeze(0))[0].double().cpu()
        z = _encode(model, case.reached_pixels, preprocess, dev, batch_size)
        return cost(z, z_goal).numpy()


def predicted_costs(model, case: RankingCase, *, action_transform: Callable | None = None,
                    preprocess: Callable | None = None,
                    planner_cost: Callable[[Tensor, Tensor], Tensor] = terminal_cost,
                    batch_size: int = 256, device=None) -> np.ndarray:
    """J_pred [N] = planner_cost(z^_1..Hb(U), f(o_g)): the cost the planner minimises on the rollout.

    Args:
        model: anything with ``encode`` and ``rollout``.
        case: ``start_pixels`` [h, w, 3] (c = 1, as LeWM plans) or [c, h, w, 3] with
            ``context_actions``.
        action_transform: raw actions [N, H, a] -> model blocks [N, Hb, A], e.g.
            ``lambda u: action_blocks(u, 5, mean, std)`` with the checkpoint's dataset statistics;
            ``None``: the actions are already model blocks.
        preprocess: see :func:`encoded_costs`.
        planner_cost: predicted [1, n, Hb, D], goal [1, D] -> [1, n] (default :data:`terminal_cost`,
            LeWM's; pass the planner's cost module to score exactly what it minimises).
        batch_size: candidates per rollout call (one [1, batch, Hb, A] rollout each).
    """
    preprocess = preprocess or default_preprocess
    dev = _device(model, device)
    actions = action_transform(case.actions) if action_transform is not None else case.actions
    actions = torch.as_tensor(actions, dtype=torch.float32)
    with torch.inference_mode(), eval_mode(model):
        start = preprocess(case.start_pixels).to(dev)
        if start.ndim == 3:
            start = start.unsqueeze(0)  # c = 1
        z0 = model.encode(start).unsqueeze(0)  # [1, c, D]
        z_goal = model.encode(preprocess(case.goal_pixels).to(dev).unsqueeze(0)).double().cpu()  # [1, D]
        kwargs = {}
        if z0.shape[1] > 1:
            kwargs["context_actions"] = torch.as_tensor(case.context_actions, dtype=torch.float32,
                                                        device=dev).unsqueeze(0)
        out = []
        for i in range(0, actions.shape[0], batch_size):
            chunk = actions[i : i + batch_size].to(dev).unsqueeze(0)  # [1, n, Hb, A]
            z_hat = model.rollout(z0, chunk, **kwargs).double().cpu()  # [1, n, Hb, D]
            out.append(planner_cost(z_hat, z_goal)[0])
        return torch.cat(out).numpy()
