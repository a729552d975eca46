"""iCEM (Pinneri et al., 2020, "Sample-efficient cross-entropy method for real-time planning") on the latent
world model's batched rollout (a :class:`~aniso_rl.planners.mpc.LatentMPCPlanner`).

Shape letters: B environments, N candidates, H planning horizon (action blocks), A action-block dim,
K elites, E kept elites.

What it changes in CEM:

* colored noise: candidates are ``mean + std * eps`` with ``eps`` of power spectrum ``|f|^-beta`` along the
  horizon (:func:`colored_noise`, by FFT; ``beta = 0`` is CEM's white noise, larger beta smoother plans);
* a decaying population: iteration ``i`` samples ``N_i = max(int(N * gamma^-i), 2K)`` plans;
* kept elites: the best ``E = round(keep_elites * K)`` plans of an iteration join the next iteration's
  population, and those of the last iteration, shifted by ``replan_every`` blocks (padded with 0), join the
  first iteration of the next replan (carried in ``("planner", "elites")``, ``[E, H, A]`` per env);
* momentum: ``mean = (1 - alpha) mean_elites + alpha mean`` (likewise the std);
* the plan is the best plan evaluated over all iterations (not the last mean).

Each iteration is ONE ``world_model.rollout`` call for the ``B x (N_i + E)`` candidates.
"""

from __future__ import annotations

import math

import torch
from tensordict import NestedKey
from torch import Tensor

from .. import keys
from ..envs.model_based import LatentWorldModelEnv
from ..validation import as_int, as_real
from .mpc import LatentMPCPlanner, PlanProblem

__all__ = ["LatentICEMPlanner", "colored_noise"]


def colored_noise(shape: tuple[int, ...], horizon: int, action_dim: int, beta: float, *,
                  generator: torch.Generator | None = None, device=None, dtype=torch.float32) -> Tensor:
    """Gaussian noise ``[*shape, H, A]``, unit variance per entry, power spectrum ``~ |f|^-beta`` along H.

    Each of the A action dims is an independent series along the horizon: complex Gaussian coefficients
    scaled by ``max(f, 1/H)^(-beta / 2)`` over ``rfftfreq(H)`` (the DC term takes the lowest frequency's
    scale), the DC and Nyquist coefficients real, inverse real FFT, then divided by the exact std of the
    result, ``sqrt(2 s_0^2 + 4 sum_{0<k<H/2} s_k^2 + 2 s_{H/2}^2 [H even]) / H``. ``beta = 0`` is white.

    Example:
        >>> eps = colored_noise((20000,), 16, 1, 2.0, generator=torch.Generator().manual_seed(0))
        >>> eps.shape, round(float(eps.var()), 1)
        (torch.Size([20000, 16, 1]), 1.0)
        >>> float(torch.corrcoef(torch.stack([eps[:, 0, 0], eps[:, 1, 0]]))[0, 1]) > 0.7  # smooth along H (0.78)
        True
    """
    freqs = torch.fft.rfftfreq(horizon, device=device, dtype=torch.float64)
    scale = freqs.clamp_min(1.0 / horizon).pow(-beta / 2.0)  # [F]
    f = scale.shape[0]
    real = torch.randn((*shape, action_dim, f), generator=generator, device=device, dtype=torch.float64) * scale
    imag = torch.randn((*shape, action_dim, f), generator=generator, device=device, dtype=torch.float64) * scale
    weight = torch.full_like(scale, 4.0)  # variance of y_t contributed by coefficient k, times H^2 / s_k^2
    imag[..., 0] = 0.0
    real[..., 0] *= math.sqrt(2.0)
    weight[0] = 2.0
    if horizon % 2 == 0 and f > 1:
        imag[..., -1] = 0.0
        real[..., -1] *= math.sqrt(2.0)
        weight[-1] = 2.0
    sigma = (weight * scale.pow(2)).sum().sqrt() / horizon
    y = torch.fft.irfft(torch.complex(real, imag), n=horizon, dim=-1) / sigma  # [*shape, A, H]
    return y.transpose(-1, -2).to(dtype)


class LatentICEMPlanner(LatentMPCPlanner):
    """Improved CEM (colored noise, kept elites, decaying population) on the latent rollout.

    Args:
        env: the :class:`~aniso_rl.envs.LatentWorldModelEnv` (:meth:`from_world_model` builds it).
        planning_horizon: H blocks (5). optim_steps: iterations (10). num_candidates: N, the first
            iteration's population (300). top_k: K elites (30), ``2 <= K`` and ``2K <= N``.
        noise_beta: the colored noise's exponent beta (>= 0; the paper's 2 to 3.5 on its tasks).
        population_decay: gamma >= 1 of ``N_i = max(int(N * gamma^-i), 2K)`` (1: constant N).
        keep_elites: the fraction of the K elites kept for the next iteration and the next replan, in [0, 1].
        momentum: alpha in [0, 1) of the mean and std updates.
        keep_mean: evaluate the current mean as candidate 0 of every iteration.
        elites_key: where the kept elites are carried between steps.
        **kwargs: those of :class:`~aniso_rl.planners.mpc.LatentMPCPlanner` (``replan_every``, ``seed``, ...).

    Returns, per plan: the best plan evaluated ``[B, H, A]``, the last std, its cost ``[B]``.

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> model = LeWorldModel(world_model_config("smoke")).eval()
        >>> planner = LatentICEMPlanner.from_world_model(model, planning_horizon=4, optim_steps=3,
        ...                                              num_candidates=32, top_k=4, population_decay=2.0)
        >>> [planner.population(i) for i in range(3)], planner.num_kept
        ([32, 16, 8], 1)
        >>> mean, std, cost = planner.plan(torch.randn(2, 32), torch.randn(2, 32))
        >>> mean.shape, cost.shape
        (torch.Size([2, 4, 10]), torch.Size([2]))
    """

    def __init__(
        self,
        env: LatentWorldModelEnv,
        planning_horizon: int = 5,
        optim_steps: int = 10,
        num_candidates: int = 300,
        top_k: int = 30,
        *,
        noise_beta: float = 2.0,
        population_decay: float = 1.25,
        keep_elites: float = 0.3,
        momentum: float = 0.1,
        keep_mean: bool = True,
        elites_key: NestedKey = keys.PLANNER_ELITES,
        **kwargs,
    ):
        self.optim_steps = as_int("optim_steps", optim_steps, low=1)
        self.num_candidates = as_int("num_candidates", num_candidates, low=4)
        self.top_k = as_int("top_k", top_k, low=2)
        if 2 * self.top_k > self.num_candidates:
            raise ValueError(f"need 2 * top_k <= num_candidates (the smallest population is 2K), got "
                             f"top_k={self.top_k}, num_candidates={self.num_candidates}")
        self.noise_beta = as_real("noise_beta", noise_beta, low=0.0)
        self.population_decay = as_real("population_decay", population_decay, low=1.0)
        self.keep_elites = as_real("keep_elites", keep_elites, low=0.0, high=1.0)
        self.momentum = as_real("momentum", momentum, low=0.0, high=1.0)
        if self.momentum == 1.0:
            raise ValueError("momentum must be in [0, 1), got 1.0 (the mean would never move)")
        self.keep_mean, self.elites_key = bool(keep_mean), elites_key
        self.num_kept = int(round(self.keep_elites * self.top_k))  # E
        super().__init__(env, planning_horizon, **kwargs)

    def population(self, iteration: int) -> int:
        """``N_i = max(int(N * gamma^-i), 2K)`` sampled plans at iteration ``i`` (the E kept elites come on top)."""
        return max(int(self.num_candidates * self.population_decay ** -iteration), 2 * self.top_k)

    def carry_specs(self) -> dict[NestedKey, tuple[int, ...]]:
        return {self.elites_key: (self.num_kept, self.planning_horizon, self.action_dim)} if self.num_kept else {}

    def _shift_carry(self, carry, shift):
        if not carry:
            return carry
        elites = carry[self.elites_key]
        pad = elites.new_zeros(*elites.shape[:2], shift, elites.shape[-1])
        return {self.elites_key: torch.cat([elites[:, :, shift:], pad], dim=2)}

    def _noise(self, problem: PlanProblem, n: int) -> Tensor:
        e = problem.embeddings
        return colored_noise((problem.batch, n), problem.horizon, problem.action_dim, self.noise_beta,
                             generator=problem.generator, device=e.device, dtype=e.dtype)

    def _optimise(self, problem: PlanProblem, mean: Tensor, std: Tensor, carry, fresh):
        b, h, a, k, e = problem.batch, problem.horizon, problem.action_dim, self.top_k, self.num_kept
        alpha = self.momentum
        best_plan, best_cost = mean, torch.full((b,), float("inf"), device=mean.device, dtype=mean.dtype)
        kept = None
        with torch.inference_mode():
            for i in range(self.optim_steps):
                n = self.population(i)
                sampled = e if (i == 0 and e) else 0  # a fresh env's first iteration samples its E extra plans
                cand = torch.addcmul(mean.unsqueeze(1), std.unsqueeze(1), self._noise(problem, n + sampled))
                if self.keep_mean:
                    cand[:, 0] = mean
                if i == 0 and e:  # the shifted elites of the previous plan, where there was one
                    previous = carry[self.elites_key].to(cand.dtype)
                    cand[:, n:] = torch.where(fresh.view(-1, 1, 1, 1), cand[:, n:], previous)
                elif kept is not None:
                    cand = torch.cat([cand, kept], dim=1)
                cand = problem.clamp(cand)
                cost = problem.cost(cand)  # [B, N_i + E], one rollout call
                top_cost, top_idx = cost.topk(k, dim=1, largest=False)
                elites = cand.gather(1, top_idx[:, :, None, None].expand(b, k, h, a))  # [B, K, H, A]
                mean = (1 - alpha) * elites.mean(1) + alpha * mean
                std = (1 - alpha) * elites.std(1) + alpha * std
                better = top_cost[:, 0] < best_cost
                best_cost = torch.where(better, top_cost[:, 0], best_cost)
                best_plan = torch.where(better.view(-1, 1, 1), elites[:, 0], best_plan)
                kept = elites[:, :e] if e else None
        new_carry = {self.elites_key: kept} if e else carry
        return best_plan, std, best_cost, new_carry
