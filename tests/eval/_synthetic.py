"""Synthetic world models and envs where the diagnostics' answers are known.

* Positions are encoded in the pixels: a float "image" [3, 2, 2] whose channel 0 is x, channel 1 is y
  and channel 2 a constant (so pixels are model-ready floats and need no conversion).
* :class:`LinearWorldModel`: ``encode`` = W @ (x, y); ``rollout`` integrates the actions exactly
  (z_{t+1} = z_t + W @ sum of the block's raw 2-D actions), so predicted = encoded reached latent.
* :class:`PointEnv`: the matching physics, p_{t+1} = p_t + a_t, outcome = ||p - g|| / threshold; it
  terminates on success (the ordering protocol must ignore that and read the outcome at H).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

THRESHOLD = 0.5


def position_pixels(xy) -> np.ndarray:
    """xy [.., 2] -> float32 pixels [.., 3, 2, 2]."""
    xy = np.asarray(xy, dtype=np.float32)
    chans = np.stack([xy[..., 0], xy[..., 1], np.ones_like(xy[..., 0])], axis=-1)  # [.., 3]
    return np.broadcast_to(chans[..., None, None], (*chans.shape, 2, 2)).copy()


class LinearWorldModel(nn.Module):
    """Latent = W @ position; rollout integrates the action blocks (frameskip k of 2-D actions). A
    :class:`~aniso_rl.modules.LatentWorldModel` (D = rows of W, history 1, A = 2 k, 2 x 2 "images")."""

    history, image_size = 1, 2

    def __init__(self, weight, frameskip: int = 1):
        super().__init__()
        self.weight = nn.Parameter(torch.as_tensor(weight, dtype=torch.float32), requires_grad=False)
        self.frameskip = frameskip
        self.latent_dim, self.action_dim = self.weight.shape[0], 2 * frameskip

    def encode(self, pixels: torch.Tensor) -> torch.Tensor:
        xy = pixels[..., :2, :, :].mean((-1, -2))
        return xy @ self.weight.T

    def rollout(self, embeddings: torch.Tensor, actions: torch.Tensor, context_actions=None, *, use_cache=True,
                compute_dtype=None) -> torch.Tensor:
        """[B, c, D], [B, N, H, A] -> [B, N, H, D] from the latest latent."""
        b, n, h, a = actions.shape
        moves = actions.reshape(b, n, h, self.frameskip, 2).sum(3) @ self.weight.T  # [B, N, H, D]
        return embeddings[:, -1, None, None, :] + moves.cumsum(2)


class PointEnv:
    """A 2-D point with the aniso_envs contract (set_state, set_goal_state, step -> info["outcome"])."""

    def __init__(self):
        self.p = np.zeros(2)
        self.g = np.zeros(2)

    def set_state(self, state):
        self.p = np.asarray(state, dtype=np.float64).copy()
        return self._obs()

    def set_goal_state(self, goal):
        self.g = np.asarray(goal, dtype=np.float64).copy()

    def outcome(self):
        return float(np.linalg.norm(self.p - self.g) / THRESHOLD)

    def _obs(self):
        return {"pixels": position_pixels(self.p), "state": self.p.copy()}

    def step(self, action):
        self.p = self.p + np.asarray(action, dtype=np.float64)
        out = self.outcome()
        return self._obs(), -out, out < 1.0, False, {"outcome": out, "is_success": out < 1.0}
