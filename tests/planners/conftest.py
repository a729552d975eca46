"""Shared fixtures of the planner tests: a linear latent model with a known optimum, a randomised LeWM, and
a small CEM budget (the presets' named budgets, aniso_rl.planners.CEM_BUDGETS, are tested in test_budgets.py)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch
from torch import nn

from aniso_rl.modules import LeWorldModel, world_model_config


class LinearLatentModel(nn.Module):
    """A Markov linear latent model with LeWorldModel's planning interface: z_{t+1} = z_t R + a_t W.

    The terminal state after H blocks is affine in the plan, z_H = z_0 R^H + vec(U) G, so the terminal
    cost ||z_H - z_g||^2 is a quadratic with the unique minimiser vec(U*) = (z_g - z_0 R^H) G^-1 when
    G ([H*A, D], D = H*A) is invertible. ``rollout_calls`` counts rollout calls (and their shapes).
    """

    def __init__(self, horizon: int = 3, action_dim: int = 2, history: int = 3, seed: int = 0):
        super().__init__()
        gen = torch.Generator().manual_seed(seed)
        d = horizon * action_dim
        # In a random orthonormal basis Q: W writes the action into block 0 of the latent and R shifts
        # block i to block i + 1 (damped by 0.95), so G is a scaled permutation times Q (condition
        # number 0.95^-(H-1) ~ 1.1): CEM's optimum is well defined in every direction.
        q, _ = torch.linalg.qr(torch.randn(d, d, generator=gen))
        shift = 0.95 * torch.roll(torch.eye(d), shifts=action_dim, dims=1)
        w = torch.eye(action_dim, d)
        self.register_buffer("R", q.T @ shift @ q)
        self.register_buffer("W", w @ q)
        self.latent_dim, self.history, self.horizon = d, history, horizon
        self.config = SimpleNamespace(action_dim=action_dim, image_size=4)
        self.rollout_calls: list[tuple[int, ...]] = []

    def encode(self, pixels: torch.Tensor) -> torch.Tensor:
        """Pixels [.., 3, 4, 4] -> the first D values (a fixed 'encoder' for the TensorDict path)."""
        return pixels.flatten(-3)[..., : self.latent_dim]

    def rollout(self, embeddings, actions, context_actions=None, use_cache=True):
        self.rollout_calls.append(tuple(actions.shape))
        squeeze = actions.ndim == 3
        if squeeze:
            actions = actions.unsqueeze(1)
        z = embeddings[:, -1].unsqueeze(1).expand(-1, actions.shape[1], -1)
        out = []
        for t in range(actions.shape[2]):
            z = z @ self.R + actions[:, :, t] @ self.W
            out.append(z)
        out = torch.stack(out, dim=2)
        return out.squeeze(1) if squeeze else out

    def gain(self) -> torch.Tensor:
        """G [H*A, D]: z_H = z_0 R^H + vec(U) G."""
        rows = [self.W @ torch.linalg.matrix_power(self.R, self.horizon - 1 - t) for t in range(self.horizon)]
        return torch.cat(rows, dim=0)

    def problem(self, batch: int, seed: int = 1):
        """Start latents, goals and the optimal plans [B, H, A] of B random problems (optimum ~ N(0, 0.5^2))."""
        gen = torch.Generator().manual_seed(seed)
        d, h, a = self.latent_dim, self.horizon, self.config.action_dim
        z0 = torch.randn(batch, d, generator=gen)
        best = 0.5 * torch.randn(batch, h, a, generator=gen)
        goal = z0 @ torch.linalg.matrix_power(self.R, h) + best.reshape(batch, -1) @ self.gain()
        return z0, goal, best


def randomise(model: nn.Module, scale: float = 0.15, seed: int = 0) -> nn.Module:
    """AdaLN-zero makes a fresh predictor ignore actions: randomise every matrix so plans matter."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            if p.ndim > 1:
                p.copy_(torch.randn(p.shape, generator=gen) * scale)
    return model.eval()


@pytest.fixture
def linear_model() -> LinearLatentModel:
    return LinearLatentModel()


@pytest.fixture
def smoke_model() -> LeWorldModel:
    return randomise(LeWorldModel(world_model_config("smoke")))


# Small enough for the tests' smoke model; the planner's outputs in these tests were checked with it.
SMOKE_CEM = {"planning_horizon": 5, "optim_steps": 3, "num_candidates": 16, "top_k": 4}


@pytest.fixture
def smoke_cem() -> dict[str, int]:
    """A fresh copy of a small CEM budget (``planning_horizon``, ``optim_steps``, ``num_candidates``, ``top_k``)."""
    return dict(SMOKE_CEM)
