"""One LeWM training step as a benchmark callable (shared by bench_objectives.py, bench_model_size.py and
gpu_check.py).

The step is what ``aniso_rl.training.Trainer`` does per batch, minus data loading: the LeWM loss with
Lambda-Reg (kappa = 2) forward under the chosen precision, backward, gradient clipping at 1.0 and AdamW.
The batch is random pixels [B, T=4, 3, H, W] and actions [B, 4, A]: the cost does not depend on the values.
On a GPU the model and the batch live there and the autocast is CUDA's; :func:`time_calls` then waits for
the queued kernels before it reads the clock (a CUDA call returns as soon as its kernels are queued).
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


def synchronize(device: str | torch.device = "cpu") -> None:
    """Wait for the kernels queued on ``device`` (CUDA); nothing to wait for on the CPU."""
    device = torch.device(device)
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_calls(fn: Callable[[], object], repeats: int, warmup: int = 2, device: str | torch.device = "cpu") -> list[float]:
    """Wall seconds of ``repeats`` calls of ``fn`` after ``warmup`` untimed ones, each call's kernels on
    ``device`` finished before the clock is read."""
    for _ in range(warmup):
        fn()
    synchronize(device)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        synchronize(device)
        times.append(time.perf_counter() - t0)
    return times


def train_step(cfg: WorldModelConfig, batch: int, seed: int = 0,
               device: str | torch.device = "cpu") -> tuple[Callable[[torch.dtype], Callable[[], None]], LeWorldModel]:
    """``(step, model)``: ``step(dtype)`` returns a callable that runs one training step of a fresh
    ``LeWorldModel(cfg)`` on ``device`` on ``batch`` clips of 4 frames under ``dtype`` autocast (fp32: none)."""
    device = torch.device(device)
    torch.manual_seed(seed)
    model = LeWorldModel(cfg).to(device)
    loss = LeWMLoss(model, LambdaReg(cfg.latent_dim, kappa=2.0).to(device))
    opt = make_optimizer(loss.model_parameters(), loss.target_parameters())
    loss.attach(opt)
    td = TensorDict(
        {"pixels": torch.randn(batch, 4, 3, cfg.image_size, cfg.image_size), "action": torch.randn(batch, 4, cfg.action_dim)},
        [batch, 4],
    ).to(device)

    def step(dtype: torch.dtype) -> Callable[[], None]:
        def f() -> None:
            with autocast(dtype, device):
                out = loss(td)
            opt.zero_grad()
            (out["loss_prediction"] + out["loss_lambdareg"]).backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
        return f

    return step, model
