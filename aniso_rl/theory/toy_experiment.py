"""Train and evaluate the toy MLP world model of the prediction-planning separation (paper Fig. "toy").

Shape letters: B batch, T time slices (2: x and x'), D = 2 latent dim, C candidate actions, G goals.

One run = one (noise scale, seed, method): an MLP encoder f and an action-conditioned MLP predictor g,
trained on :class:`~aniso_rl.theory.toy_system.ToySystem` transitions with

    L = mean ||g(f(x), a) - f(x')||^2 + lam * R_hat([f(x); f(x')])

where R_hat is the real finite-batch statistic (:class:`~aniso_rl.objectives.regularizers.SIGReg`, or
:class:`~aniso_rl.objectives.regularizers.LambdaReg` with its learnable target), on T = 2 slices of N
independent samples each, no stop-gradient (as LeWM). Then:

* held-out conditional-mean prediction error: E||g(f(x), a) - E[f(x') | x, a]||^2 / tr Cov f(x), the
  conditional mean by Monte Carlo over the process noise, with the Monte Carlo variance subtracted so the
  estimate is unbiased;
* planning by exhaustive search over a polar grid of the action disk: argmin_a ||g(f(x_0), a) - f(y)||^2,
  and its normalised physical regret (:meth:`ToySystem.normalized_regret`);
* the local pullback metric J^T J of the encoder at x_0 (J the [D, 2] Jacobian), compared with Sigma^(-1)
  (or the Lambda-Reg limit metric) up to scale.

Example:
    >>> from aniso_rl.theory.toy_system import ToySystem
    >>> cfg = ToyTrainConfig(steps=20, num_train=512, batch_size=64, hidden=16)
    >>> res = run_toy(ToySystem(noise_std=0.1), cfg, seed=0, method="sigreg")
    >>> 0.0 <= res["normalized_regret"] and len(res["chosen_actions"]) == 4
    True
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn

from ..objectives.regularizers import LambdaReg, SIGReg
from .toy_system import ToySystem

__all__ = [
    "ToyTrainConfig",
    "make_mlp",
    "ToyWorldModel",
    "train_toy_world_model",
    "conditional_mean_error",
    "plan_exhaustive",
    "pullback_metric",
    "metric_agreement",
    "run_toy",
    "t_interval",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ToyTrainConfig:
    """Training / evaluation hyper-parameters of one toy run (all explicit, recipe-independent).

    Attributes:
        steps: optimiser steps; batch_size: N per statistic slice; num_train / num_heldout: dataset sizes.
        hidden / depth: MLP width and number of hidden layers (encoder and predictor).
        lr / target_lr: Adam learning rates of the networks / the target logits (own group, no decay).
        lam: regulariser weight; num_directions: directions per statistic call.
        num_noise_samples: Monte Carlo samples of the conditional mean; grid_radii / grid_angles: the
        exhaustive-search grid.
    """

    steps: int = 1000
    batch_size: int = 128
    num_train: int = 16384
    num_heldout: int = 2048
    hidden: int = 64
    depth: int = 2
    lr: float = 3e-3
    target_lr: float = 3e-2
    lam: float = 0.1
    num_directions: int = 32
    num_noise_samples: int = 64
    grid_radii: int = 40
    grid_angles: int = 720


def make_mlp(in_dim: int, out_dim: int, hidden: int, depth: int) -> nn.Sequential:
    """Linear -> SiLU (x depth) -> Linear."""
    layers: list[nn.Module] = []
    d = in_dim
    for _ in range(depth):
        layers += [nn.Linear(d, hidden), nn.SiLU()]
        d = hidden
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class ToyWorldModel(nn.Module):
    """Encoder f: x [.., 2] -> z [.., D]; predictor g: (z, a) -> z' [.., D]."""

    def __init__(self, hidden: int = 64, depth: int = 2, latent_dim: int = 2, action_dim: int = 2):
        super().__init__()
        self.encoder = make_mlp(2, latent_dim, hidden, depth)
        self.predictor = make_mlp(latent_dim + action_dim, latent_dim, hidden, depth)

    def encode(self, x: Tensor) -> Tensor:
        return self.encoder(x)

    def predict(self, z: Tensor, a: Tensor) -> Tensor:
        return self.predictor(torch.cat([z, a], dim=-1))


def train_toy_world_model(
    system: ToySystem, cfg: ToyTrainConfig, *, seed: int, method: str = "sigreg", kappa: float = 1.0
) -> tuple[ToyWorldModel, nn.Module, dict]:
    """Train one toy world model; ``method`` is ``"sigreg"`` or ``"lambdareg"`` (with ``kappa``).

    Returns the model, the regulariser module (its target holds the learned variances) and a log dict.
    """
    gen = torch.Generator().manual_seed(10_000 + int(seed))
    torch.manual_seed(int(seed))
    x, a, x_next = system.sample_transitions(cfg.num_train, gen)
    model = ToyWorldModel(cfg.hidden, cfg.depth)
    if method == "sigreg":
        reg: nn.Module = SIGReg(num_directions=cfg.num_directions, seed=1_000_003 * int(seed))
    elif method == "lambdareg":
        reg = LambdaReg(2, kappa=kappa, num_directions=cfg.num_directions, seed=1_000_003 * int(seed))
    else:
        raise ValueError(f"method must be 'sigreg' or 'lambdareg', got {method!r}")
    groups = [{"params": model.parameters(), "lr": cfg.lr}]
    if method == "lambdareg" and not reg.target.is_isotropic:
        groups.append({"params": reg.target.parameters(), "lr": cfg.target_lr, "weight_decay": 0.0})
    opt = torch.optim.Adam(groups)
    base_lrs = [g["lr"] for g in opt.param_groups]
    t0 = time.perf_counter()
    for step in range(cfg.steps):
        # cosine decay to 1 % with a 5 % linear warm-up
        frac = step / max(cfg.steps - 1, 1)
        scale = min(1.0, (step + 1) / max(1, cfg.steps // 20)) * (0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * frac)))
        for g, base in zip(opt.param_groups, base_lrs):
            g["lr"] = base * scale
        idx = torch.randint(0, cfg.num_train, (cfg.batch_size,), generator=gen)
        z, z_next = model.encode(x[idx]), model.encode(x_next[idx])
        pred = model.predict(z, a[idx])
        loss_pred = (pred - z_next).square().mean()
        loss_reg = reg(torch.stack([z, z_next]), step=step)
        loss = loss_pred + cfg.lam * loss_reg
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if method == "lambdareg":
            reg.target.clip_()  # after every step: cond(Lambda) <= kappa
    info = {
        "train_seconds": time.perf_counter() - t0,
        "final_prediction_loss": float(loss_pred.detach()),
        "final_regularizer": float(loss_reg.detach()),
    }
    return model, reg, info


@torch.no_grad()
def conditional_mean_error(
    model: ToyWorldModel, system: ToySystem, num: int, num_noise_samples: int, generator: torch.Generator
) -> dict:
    """Held-out prediction errors, normalised by the latent variance tr Cov f(x).

    Returns ``conditional_mean_error`` (E||g(f(x), a) - E[f(x')|x, a]||^2 / tr Cov f(x), unbiased: the
    Monte Carlo variance of the K-sample mean is subtracted) and ``prediction_mse`` (against one noisy
    f(x'), which includes the irreducible noise).
    """
    x, a, x_next = system.sample_transitions(num, generator)
    z = model.encode(x)
    pred = model.predict(z, a)
    mean_next = system.conditional_mean(x, a)
    k = num_noise_samples
    noise = torch.randn(k, num, 2, generator=generator) * system.noise_std
    fz = model.encode(mean_next.unsqueeze(0) + noise)  # [K, B, D]
    m_hat = fz.mean(0)
    mc_var = fz.var(0, unbiased=True).sum(-1) / k  # E||m_hat - m||^2 per sample
    err = ((pred - m_hat).square().sum(-1) - mc_var).mean()
    scale = z.var(0, unbiased=True).sum()
    mse = (pred - model.encode(x_next)).square().sum(-1).mean()
    return {"conditional_mean_error": float(err / scale), "prediction_mse": float(mse / scale),
            "latent_variance": float(scale)}


@torch.no_grad()
def plan_exhaustive(model: ToyWorldModel, system: ToySystem, candidates: Tensor, goals: Tensor) -> Tensor:
    """argmin_a ||g(f(x_0), a) - f(y)||^2 over ``candidates`` [C, 2] for each goal [G, 2]: actions [G, 2]."""
    dtype = next(model.parameters()).dtype
    x0 = system.evaluation_state().to(dtype)
    z0 = model.encode(x0).expand(candidates.shape[0], -1)
    pred = model.predict(z0, candidates.to(dtype))  # [C, D]
    zg = model.encode(goals.to(dtype))  # [G, D]
    cost = torch.cdist(zg, pred).square()  # [G, C]
    return candidates[cost.argmin(dim=-1)]


def pullback_metric(model: ToyWorldModel, state: Tensor) -> Tensor:
    """J^T J [2, 2] of the encoder at ``state`` [2] (float64 result)."""
    dtype = next(model.parameters()).dtype
    jac = torch.autograd.functional.jacobian(model.encode, state.to(dtype))  # [D, 2]
    return (jac.T @ jac).to(torch.float64).detach()


def metric_agreement(metric: Tensor, reference: Tensor) -> dict:
    """Compare two 2x2 metrics up to scale: relative Frobenius distance of the trace-normalised matrices,
    both condition numbers, and the angle (degrees) between their top eigenvectors."""
    m = metric / torch.trace(metric)
    r = reference / torch.trace(reference)
    em, vm = torch.linalg.eigh(m)
    er, vr = torch.linalg.eigh(r)
    cos = float(abs(vm[:, -1] @ vr[:, -1]).clamp(max=1.0))
    return {
        "relative_distance": float((m - r).norm() / r.norm()),
        "condition": float(em[-1] / em[0]),
        "reference_condition": float(er[-1] / er[0]),
        "axis_angle_deg": math.degrees(math.acos(cos)),
    }


def run_toy(system: ToySystem, cfg: ToyTrainConfig, *, seed: int, method: str = "sigreg", kappa: float = 1.0) -> dict:
    """Train and evaluate one (noise, seed, method) run; returns a JSON-serialisable dict."""
    model, reg, info = train_toy_world_model(system, cfg, seed=seed, method=method, kappa=kappa)
    gen = torch.Generator().manual_seed(20_000 + int(seed))
    pred_err = conditional_mean_error(model, system, cfg.num_heldout, cfg.num_noise_samples, gen)
    candidates = system.action_grid(cfg.grid_radii, cfg.grid_angles)
    goals = system.goals()
    chosen = plan_exhaustive(model, system, candidates, goals)
    regret = system.normalized_regret(chosen, goals, candidates)
    metric = pullback_metric(model, system.evaluation_state())
    reference = system.target_metric(kappa if method == "lambdareg" else 1.0)
    variances = reg.target.variances().detach().tolist() if method == "lambdareg" else [1.0, 1.0]
    return {
        "method": method,
        "kappa": kappa,
        "seed": int(seed),
        "noise_std": system.noise_std,
        **pred_err,
        "normalized_regret": float(regret.mean()),
        "normalized_regret_per_goal": regret.tolist(),
        "chosen_actions": chosen.tolist(),
        "metric": metric.tolist(),
        "metric_vs_reference": metric_agreement(metric, reference),
        "metric_vs_sigma_inv": metric_agreement(metric, torch.linalg.inv(system.stationary_covariance())),
        "target_variances": variances,
        **info,
        "config": asdict(cfg),
    }


def t_interval(values, level: float = 0.95) -> dict:
    """Mean and the two-sided Student-t confidence half-width over seeds.

    Example:
        >>> r = t_interval([1.0, 2.0, 3.0])
        >>> r["mean"], round(r["half_width"], 4)  # t_{0.975, 2} = 4.3027, s / sqrt(3) = 0.5774
        (2.0, 2.4841)
    """
    from scipy.stats import t as student_t

    x = torch.as_tensor(list(values), dtype=torch.float64)
    n = x.numel()
    if n == 0:
        raise ValueError("no values")
    mean = float(x.mean())
    if n == 1:
        return {"mean": mean, "half_width": float("nan"), "low": float("nan"), "high": float("nan"), "n": 1}
    half = float(student_t.ppf(0.5 + level / 2, n - 1)) * float(x.std(unbiased=True)) / math.sqrt(n)
    return {"mean": mean, "half_width": half, "low": mean - half, "high": mean + half, "n": n}
