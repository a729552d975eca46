"""The training loop: LeWM's recipe around any ``LossModule`` whose ``loss_*`` terms are summed.

One step: sample a batch, (bf16 autocast on CUDA), sum the ``loss_*`` keys, backward, (all-reduce the
gradients over a process group: DDP semantics), clip the gradient norm at 1.0, AdamW step (its post-hook
clips the Lambda-Reg logits), scheduler step. Logs every term with a TorchRL logger, shows a progress
bar, writes atomic checkpoints (state_dicts + optimiser + scheduler + RNG + config) and resumes from
the latest one: an interrupted deterministic run resumes to the same parameters.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tqdm.auto import tqdm

from .checkpoints import load_checkpoint, save_checkpoint

__all__ = ["Trainer", "all_reduce_gradients"]

log = logging.getLogger(__name__)


def all_reduce_gradients(parameters, process_group=None) -> None:
    """Average gradients over the ranks of ``process_group`` (what DistributedDataParallel does).

    Flattened into one buffer per dtype so there is one collective call per step.
    """
    import torch.distributed as dist

    world = dist.get_world_size(process_group)
    grads = [p.grad for p in parameters if p.grad is not None]
    by_dtype: dict[torch.dtype, list[torch.Tensor]] = {}
    for g in grads:
        by_dtype.setdefault(g.dtype, []).append(g)
    for group in by_dtype.values():
        flat = torch.cat([g.reshape(-1) for g in group])
        dist.all_reduce(flat, group=process_group)
        flat /= world
        offset = 0
        for g in group:
            g.copy_(flat[offset : offset + g.numel()].view_as(g))
            offset += g.numel()


class Trainer:
    """Train a loss module from a batch sampler.

    Args:
        loss_module: e.g. :class:`~aniso_rl.objectives.LeWMLoss`; its output ``loss_*`` keys are summed.
        optimizer: e.g. from :func:`~aniso_rl.training.make_optimizer` (clips the logits in a hook).
        sample: a callable returning the next batch TensorDict (``replay_buffer.sample``).
        total_steps: the step budget (the scheduler's horizon).
        scheduler: stepped after every optimizer step (optional).
        device: where batches go (the model must already be there).
        grad_clip: max gradient norm (LeWM: 1.0; ``None`` disables).
        autocast: ``"auto"`` = bf16 on CUDA, off on CPU (bf16 brings nothing on these CPUs); or a bool.
        logger: a TorchRL logger (``CSVLogger`` ...) or ``None``.
        log_every: log scalars every this many steps.
        checkpoint_path: where to save/resume (``None``: no checkpoints).
        checkpoint_every: save every this many steps (and at the end).
        config: JSON-able run configuration stored in each checkpoint.
        process_group: all-reduce gradients over it (multi-process training), or ``None``.
        progress: show a tqdm bar.
        extra_state: callables (name -> (get, set)) for more state to checkpoint, e.g. a sampler's RNG.
        callbacks: called as ``callback(trainer, metrics)`` at every logging step (e.g. to record the
            learned target spectrum).

    Example:
        >>> from tensordict import TensorDict
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> from aniso_rl.objectives import LeWMLoss, SIGReg
        >>> from aniso_rl.training import make_optimizer
        >>> model = LeWorldModel(world_model_config("smoke"))
        >>> loss = LeWMLoss(model, SIGReg(num_directions=16))
        >>> batch = lambda: TensorDict({"pixels": torch.randn(4, 4, 3, 32, 32), "action": torch.randn(4, 4, 10)}, [4, 4])
        >>> trainer = Trainer(loss, make_optimizer(model.parameters()), batch, total_steps=2, progress=False)
        >>> metrics = trainer.train()
        >>> trainer.step
        2
    """

    def __init__(
        self,
        loss_module: torch.nn.Module,
        optimizer: torch.optim.Optimizer,
        sample: Callable[[], TensorDictBase],
        total_steps: int,
        *,
        scheduler=None,
        device: str | torch.device = "cpu",
        grad_clip: float | None = 1.0,
        autocast: str | bool = "auto",
        logger=None,
        log_every: int = 10,
        checkpoint_path: str | Path | None = None,
        checkpoint_every: int = 500,
        config: dict[str, Any] | None = None,
        process_group=None,
        progress: bool = True,
        extra_state: dict[str, tuple[Callable[[], Any], Callable[[Any], None]]] | None = None,
        callbacks: list[Callable[["Trainer", dict[str, float]], None]] | None = None,
    ):
        if total_steps <= 0:
            raise ValueError(f"total_steps must be positive, got {total_steps}")
        self.loss_module, self.optimizer, self.scheduler = loss_module, optimizer, scheduler
        self.sample, self.total_steps = sample, int(total_steps)
        self.device = torch.device(device)
        self.grad_clip = grad_clip
        self.use_autocast = self.device.type == "cuda" if autocast == "auto" else bool(autocast)
        self.logger, self.log_every = logger, max(1, int(log_every))
        self.checkpoint_path = None if checkpoint_path is None else Path(checkpoint_path)
        self.checkpoint_every = max(1, int(checkpoint_every))
        self.config = dict(config or {})
        self.process_group, self.progress = process_group, progress
        self.extra_state = dict(extra_state or {})
        self.callbacks = list(callbacks or [])
        self.step = 0
        self.history: list[dict[str, float]] = []
        self._params = [p for g in optimizer.param_groups for p in g["params"]]

    # ---- checkpoints -------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        state = {
            "step": self.step,
            "loss_module": self.loss_module.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": None if self.scheduler is None else self.scheduler.state_dict(),
            "rng_cpu": torch.get_rng_state(),
            "config": self.config,
            "extra": {name: get() for name, (get, _) in self.extra_state.items()},
        }
        if torch.cuda.is_available():
            state["rng_cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.loss_module.load_state_dict(state["loss_module"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.scheduler is not None and state.get("scheduler") is not None:
            self.scheduler.load_state_dict(state["scheduler"])
        torch.set_rng_state(state["rng_cpu"])
        if "rng_cuda" in state and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["rng_cuda"])
        for name, value in state.get("extra", {}).items():
            if name in self.extra_state:
                self.extra_state[name][1](value)
        self.step = int(state["step"])

    def save(self) -> Path | None:
        if self.checkpoint_path is None:
            return None
        return save_checkpoint(self.state_dict(), self.checkpoint_path)

    def maybe_resume(self) -> bool:
        """Resume from ``checkpoint_path`` if it exists; returns whether it did."""
        if self.checkpoint_path is None or not self.checkpoint_path.is_file():
            return False
        self.load_state_dict(load_checkpoint(self.checkpoint_path, map_location=self.device))
        log.info("resumed from %s at step %d", self.checkpoint_path, self.step)
        return True

    # ---- the loop ----------------------------------------------------------------------------------
    def train_step(self) -> dict[str, float]:
        self.loss_module.train()
        batch = self.sample().to(self.device)
        with torch.autocast(device_type=self.device.type, dtype=torch.bfloat16, enabled=self.use_autocast):
            out = self.loss_module(batch)
        loss_keys = [k for k in out.keys() if isinstance(k, str) and k.startswith("loss_")]
        total = sum(out[k] for k in loss_keys)
        if not torch.isfinite(total):
            terms = {k: float(out[k].detach()) for k in loss_keys}
            raise FloatingPointError(f"non-finite loss at step {self.step}: {terms}")
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        if self.process_group is not None:
            all_reduce_gradients(self._params, self.process_group)
        metrics = {k: float(v.detach()) for k, v in out.items() if isinstance(k, str) and v.numel() == 1}
        if self.grad_clip is not None:
            metrics["grad_norm"] = float(torch.nn.utils.clip_grad_norm_(self._params, self.grad_clip))
        self.optimizer.step()
        if self.scheduler is not None:
            self.scheduler.step()
        metrics["loss_total"] = float(total.detach())
        metrics["lr"] = float(self.optimizer.param_groups[0]["lr"])
        return metrics

    def train(self, num_steps: int | None = None, stop_at: int | None = None) -> dict[str, float]:
        """Run until ``total_steps`` (or ``num_steps`` more steps / until ``stop_at``); returns the last metrics."""
        end = self.total_steps if num_steps is None else min(self.total_steps, self.step + num_steps)
        if stop_at is not None:
            end = min(end, stop_at)
        metrics: dict[str, float] = {}
        bar = tqdm(total=end, initial=self.step, desc="train", disable=not self.progress, dynamic_ncols=True)
        try:
            while self.step < end:
                metrics = self.train_step()
                self.step += 1
                if self.step % self.log_every == 0 or self.step == end:
                    self.history.append({"step": self.step, **metrics})
                    if self.logger is not None:
                        for name, value in metrics.items():
                            if math.isfinite(value):
                                self.logger.log_scalar(name, value, step=self.step)
                    for callback in self.callbacks:
                        callback(self, metrics)
                    bar.set_postfix(loss=f"{metrics['loss_total']:.4f}", refresh=False)
                if self.step % self.checkpoint_every == 0:
                    self.save()
                bar.update(1)
        finally:
            bar.close()
        self.save()
        return metrics
