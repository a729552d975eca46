"""Local cost geometry (paper Fig. ``cost-main``, App. "Additional local cost geometry").

Shape letters: Gy Gx grid size, K grid points per side, D latent dim, h w image size.

A grid of object positions around the goal with everything else fixed; the latent cost
||z(x) - z_g||^2 against the physical distance, Spearman rho, and the lowest-10 % latent-cost region
against the physical neighbourhood holding the same fraction of the grid (the dashed circle).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ._model_input import default_preprocess

__all__ = ["spearman_rho", "LocalCostGrid", "local_cost_grid", "render_via_set_state"]


def spearman_rho(x, y) -> float:
    """Spearman's rank correlation: ``scipy.stats.spearmanr`` on the flattened inputs, as a float.

    ``nan`` if either input is constant (scipy's value, without its ``ConstantInputWarning``); inputs of
    different sizes are refused.

    Example:
        >>> x = np.arange(10.0)
        >>> round(spearman_rho(x, np.exp(x)), 12), round(spearman_rho(x, -x ** 3), 12)
        (1.0, -1.0)
    """
    import warnings

    from scipy.stats import ConstantInputWarning, spearmanr  # here: scipy.stats costs ~2 s to import

    x = np.asarray(x, dtype=np.float64).reshape(-1)
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    if x.shape != y.shape:
        raise ValueError(f"x {x.shape} and y {y.shape} differ")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConstantInputWarning)  # a constant input is nan, as documented
        return float(spearmanr(x, y).statistic)


@dataclass
class LocalCostGrid:
    """Latent cost on a grid of object positions around the goal (one checkpoint).

    Attributes:
        center: goal object position [2].
        positions: [Gy, Gx, 2] = center + offsets.
        latent_cost: [Gy, Gx] ||z(x) - z_g||^2.
        physical_distance: [Gy, Gx] ||x - center||.
        spearman: rho(latent cost, physical distance) over the grid.
        low_fraction: the fraction defining the low-cost regions (paper: 0.1).
        latent_low: [Gy, Gx] bool, the lowest ``low_fraction`` of latent cost.
        physical_low: [Gy, Gx] bool, the same number of points nearest the goal.
        radius: the physical neighbourhood's radius (the dashed circle).
        iou: |latent_low & physical_low| / |latent_low | physical_low|.
        inside_circle: fraction of latent-low points within ``radius``.
        goal_pixels: the rendered goal observation (for the arena panel).
    """

    center: np.ndarray
    positions: np.ndarray
    latent_cost: np.ndarray
    physical_distance: np.ndarray
    spearman: float
    low_fraction: float
    latent_low: np.ndarray
    physical_low: np.ndarray
    radius: float
    iou: float
    inside_circle: float
    goal_pixels: np.ndarray | None = None

    def summary(self) -> dict[str, float]:
        return {"spearman": self.spearman, "iou": self.iou, "inside_circle": self.inside_circle,
                "radius": self.radius, "low_fraction": self.low_fraction}

    def to_dict(self) -> dict[str, Any]:
        return self.summary() | {"center": self.center.tolist(), "positions": self.positions.tolist(),
                                 "latent_cost": self.latent_cost.tolist()}


def _offset_grid(offsets) -> np.ndarray:
    off = np.asarray(offsets, dtype=np.float64)
    if off.ndim == 1:  # a square grid: x along columns, y along rows
        dx, dy = np.meshgrid(off, off, indexing="xy")
        return np.stack([dx, dy], axis=-1)
    if off.ndim == 3 and off.shape[-1] == 2:
        return off
    raise ValueError(f"offsets must be [K] (square grid) or [Gy, Gx, 2], got {off.shape}")


def _lowest(values: np.ndarray, fraction: float) -> tuple[np.ndarray, float]:
    """Mask of the ceil(fraction n) lowest values (ties at the threshold included) and the threshold."""
    flat = values.reshape(-1)
    m = max(1, math.ceil(fraction * flat.size))
    threshold = float(np.partition(flat, m - 1)[m - 1])
    return values <= threshold, threshold


def local_cost_grid(
    encode_fn: Callable[[Tensor], Tensor],
    render_fn: Callable[[Any], Any],
    base_state,
    goal_state,
    set_position: Callable[[Any, np.ndarray], Any],
    offsets,
    *,
    center,
    low_fraction: float = 0.1,
    batch_size: int = 64,
    preprocess: Callable | None = None,
    device=None,
) -> LocalCostGrid:
    """Latent cost against physical distance on a grid of positions around the goal.

    Every grid state is ``set_position(base_state, center + offset)`` (the object moved, everything
    else fixed); the goal latent is ``encode(render(goal_state))``. Pass ``base_state = goal_state`` to
    vary only the object's position relative to the goal configuration.

    Args:
        encode_fn: float [B, 3, h, w] -> [B, D] (``model.encode``; put the model in eval mode).
        render_fn: state -> pixels uint8 [h, w, 3] (or model-ready float [3, h, w]), e.g.
            :func:`render_via_set_state`.
        base_state, goal_state: env states.
        set_position: (state, xy [2]) -> a new state with the object (PushT block, Cube cube) at xy.
        offsets: [K] for a K x K square grid, or an explicit [Gy, Gx, 2] offset grid.
        center: the goal object's xy [2] (e.g. ``goal_state[2:4]`` in PushT).
        low_fraction: size of the compared low-cost regions (paper: lowest 10 %).
        batch_size: frames per encoder call.
        preprocess: see :func:`~aniso_rl.eval.feature_spectra.encode_probe`.

    Example:
        >>> enc = lambda x: x.flatten(1)[:, :2] * 3.0       # latent = isotropic map of position
        >>> render = lambda s: torch.tensor(s, dtype=torch.float32).reshape(2, 1, 1).repeat(2, 1, 1)[:3]
        >>> grid = local_cost_grid(enc, render, np.zeros(2), np.zeros(2), lambda s, xy: xy,
        ...                        np.arange(-5.0, 6.0), center=np.zeros(2))
        >>> grid.spearman, grid.iou
        (1.0, 1.0)
    """
    preprocess = preprocess or default_preprocess
    off = _offset_grid(offsets)
    c = np.asarray(center, dtype=np.float64).reshape(2)
    positions = c + off
    gy, gx = off.shape[:2]
    flat_pos = positions.reshape(-1, 2)
    goal_pixels = render_fn(goal_state)
    goal_np = np.asarray(goal_pixels.cpu() if isinstance(goal_pixels, Tensor) else goal_pixels).copy()
    with torch.inference_mode():
        z_goal = encode_fn(_to(preprocess(_stack([goal_pixels])), device)).double().cpu()[0]
        costs = []
        for i in range(0, flat_pos.shape[0], batch_size):
            frames = [render_fn(set_position(base_state, xy)) for xy in flat_pos[i : i + batch_size]]
            z = encode_fn(_to(preprocess(_stack(frames)), device)).double().cpu()
            costs.append((z - z_goal).pow(2).sum(-1))
    latent = torch.cat(costs).numpy().reshape(gy, gx)
    dist = np.linalg.norm(off, axis=-1)
    latent_low, _ = _lowest(latent, low_fraction)
    physical_low, radius = _lowest(dist, low_fraction)
    union = np.logical_or(latent_low, physical_low).sum()
    iou = float(np.logical_and(latent_low, physical_low).sum() / union)
    inside = float((dist[latent_low] <= radius).mean())
    return LocalCostGrid(c, positions, latent, dist, spearman_rho(latent, dist), float(low_fraction),
                         latent_low, physical_low, float(radius), iou, inside, goal_np)


def _stack(frames):
    if isinstance(frames[0], Tensor):
        return torch.stack([f.cpu() for f in frames])
    return np.stack([np.asarray(f) for f in frames])


def _to(x: Tensor, device) -> Tensor:
    return x if device is None else x.to(device)


def render_via_set_state(env, pixel_key: str = "pixels") -> Callable[[Any], np.ndarray]:
    """``state -> env.set_state(state)[pixel_key]`` for an aniso_envs env (wrappers bypassed)."""
    base = getattr(env, "unwrapped", env)

    def render(state):
        return np.asarray(base.set_state(state)[pixel_key]).copy()

    return render
