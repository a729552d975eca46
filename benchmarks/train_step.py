"""One LeWM training step as a benchmark callable (shared by bench_objectives.py and bench_model_size.py).

The step is what ``aniso_rl.training.Trainer`` does per batch, minus data loading: the LeWM loss with
Lambda-Reg (kappa = 2) forward under the chosen precision, backward, gradient clipping at 1.0 and AdamW.
The batch is random pixels [B, T=4, 3, H, W] and actions [B, 4, A]: the cost does not depend on the values.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch
from tensordict import TensorDict

from aniso_rl.modules import LeWorldModel
from aniso_rl.modules.world_model import WorldModelConfig
from aniso_rl.objectives import LambdaReg, LeWMLoss
from aniso_rl.precision import autocast
from aniso_rl.training import make_optimizer


def time_calls(fn: Callable[[], object], repeats: int, warmup: int = 2) -> list[float]:
    """Wall seconds of ``repeats`` calls of ``fn`` after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return times


def train_step(cfg: WorldModelConfig, batch: int, seed: int = 0) -> tuple[Callable[[torch.dtype], Callable[[], None]], LeWorldModel]:
    """``(step, model)``: ``step(dtype)`` returns a callable that runs one training step of a fresh
    ``LeWorldModel(cfg)`` on ``batch`` clips of 4 frames under ``dtype`` autocast (fp32: none)."""
    torch.manual_seed(seed)
    model = LeWorldModel(cfg)
    loss = LeWMLoss(model, LambdaReg(cfg.latent_dim, kappa=2.0))
    opt = make_optimizer(loss.model_parameters(), loss.target_parameters())
    loss.attach(opt)
    td = TensorDict(
        {"pixels": torch.randn(batch, 4, 3, cfg.image_size, cfg.image_size), "action": torch.randn(batch, 4, cfg.action_dim)},
        [batch, 4],
    )

    def step(dtype: torch.dtype) -> Callable[[], None]:
        def f() -> None:
            with autocast(dtype, "cpu"):
                out = loss(td)
            opt.zero_grad()
            (out["loss_prediction"] + out["loss_lambdareg"]).backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
        return f

    return step, model
