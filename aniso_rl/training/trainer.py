"""The training loop: LeWM's recipe around any ``LossModule`` whose ``loss_*`` terms are summed.

One step: sample a batch, (bf16 autocast where ``precision`` resolves to bf16), sum the ``loss_*`` keys,
backward (under a process group through ``DistributedDataParallel``, which averages the gradients), clip
the gradient norm at 1.0, AdamW step (the post-hook registered by ``loss.attach(optimizer)`` clips the
Lambda-Reg logits), scheduler step. Logs every term with a TorchRL logger, shows a progress bar, writes
atomic, digest-verified checkpoints (state_dicts + optimiser + scheduler + every RNG + config) and
resumes from the latest one: an interrupted run resumes to the same parameters as an uninterrupted one,
bit for bit (``tests/reliability/test_resume.py``).

Host syncs: the step's metrics stay tensors; they are read (one sync) only at logging steps and before
a checkpoint, where a non-finite loss of any step since the last check raises ``FloatingPointError``
(on a GPU a ``float()`` per metric per step would stall the queue).
"""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import Tensor
from tqdm.auto import tqdm

from ..precision import autocast, resolve_precision
from ..validation import as_bool
from .checkpoints import check_finite_state, config_diff, load_checkpoint, remove_stale_temporaries, save_checkpoint

__all__ = ["Trainer", "ConfigMismatchError"]

log = logging.getLogger(__name__)


class ConfigMismatchError(ValueError):
    """Resuming a checkpoint written with another configuration."""


def _numpy_rng_state() -> dict[str, Any]:
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
            "has_gauss": int(has_gauss), "cached": float(cached)}


def _set_numpy_rng_state(state: dict[str, Any]) -> None:
    np.random.set_state((state["name"], state["keys"].numpy().astype(np.uint32), state["pos"],
                         state["has_gauss"], state["cached"]))


def _python_rng_state() -> dict[str, Any]:
    version, internal, gauss = random.getstate()
    return {"version": version, "internal": torch.tensor(internal, dtype=torch.int64), "gauss": gauss}


def _set_python_rng_state(state: dict[str, Any]) -> None:
    random.setstate((state["version"], tuple(int(x) for x in state["internal"].tolist()), state["gauss"]))


class Trainer:
    """Train a loss module from a batch sampler.

    Args:
        loss_module: e.g. :class:`~aniso_rl.objectives.LeWMLoss`; its output ``loss_*`` keys are summed.
        optimizer: e.g. from :func:`~aniso_rl.training.make_optimizer`, with the loss attached
            (``loss_module.attach(optimizer)``: the Lambda-Reg logits are clipped after every step;
            :func:`~aniso_rl.training.make_optimization` does both).
        sample: a callable returning the next batch TensorDict (``replay_buffer.sample``).
        total_steps: the step budget (the scheduler's horizon).
        scheduler: stepped after every optimizer step (optional).
        device: where batches go (the model must already be there).
        grad_clip: max gradient norm (LeWM: 1.0; ``None`` disables).
        precision: ``"fp32"`` (default: the same numbers on every machine), ``"bf16"`` (autocast), or
            ``"auto"`` (bf16 on CUDA and on CPUs with bf16 matrix hardware, fp32 elsewhere); see
            :mod:`aniso_rl.precision` for what stays fp32 inside.
        logger: a TorchRL ``Logger`` (:func:`~aniso_rl.training.loggers.make_logger`: ``metrics.csv``) or ``None``.
        log_every: log scalars every this many steps.
        checkpoint_path: where to save/resume (``None``: no checkpoints).
        checkpoint_every: save every this many steps (and at the end).
        config: JSON-able run configuration stored in each checkpoint; a resume compares it with the
            stored one and raises :class:`ConfigMismatchError` listing the differing keys.
        config_ignore: dotted config keys that may change between a run and its resume (e.g.
            ``"evaluate"``, ``"preset.eval"``: they do not affect training).
        config_defaults: dotted key -> the value that key has in a stored configuration that lacks it (a
            field added after the checkpoint was written: ``{"preset.model.name": "lewm"}``).
        allow_config_change: resume even if the configuration changed (logs the differences).
        process_group: train with ``DistributedDataParallel`` over this group (global BatchNorm, rank 0's
            initial parameters broadcast, gradients averaged); ``None`` for one process.
        progress: show a tqdm bar.
        extra_state: callables (name -> (get, set)) for more state to checkpoint, e.g. the replay
            sampler's RNG (``(replay.get_rng_state, replay.set_rng_state)``).
        callbacks: called as ``callback(trainer, metrics)`` at every logging step (e.g. to record the
            learned target spectrum).

    Example:
        >>> from tensordict import TensorDict
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> from aniso_rl.objectives import LambdaReg, LeWMLoss
        >>> from aniso_rl.training import make_optimizer
        >>> model = LeWorldModel(world_model_config("smoke"))
        >>> loss = LeWMLoss(model, LambdaReg(32, kappa=2.0, num_directions=16))
        >>> opt = make_optimizer(loss.model_parameters(), loss.target_parameters())
        >>> handle = loss.attach(opt)  # the logits stay in the kappa box after every step
        >>> batch = lambda: TensorDict({"pixels": torch.randn(4, 4, 3, 32, 32), "action": torch.randn(4, 4, 10)},
        ...                            [4, 4])
        >>> trainer = Trainer(loss, opt, batch, total_steps=2, progress=False)
        >>> metrics = trainer.train()
        >>> trainer.step, sorted(k for k in metrics if k.startswith("loss_"))
        (2, ['loss_lambdareg', 'loss_prediction', 'loss_total'])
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
        precision: str = "fp32",
        logger=None,
        log_every: int = 10,
        checkpoint_path: str | Path | None = None,
        checkpoint_every: int = 500,
        config: dict[str, Any] | None = None,
        config_ignore: tuple[str, ...] = (),
        config_defaults: dict[str, Any] | None = None,
        allow_config_change: bool = False,
        process_group=None,
        progress: bool = True,
        extra_state: dict[str, tuple[Callable[[], Any], Callable[[Any], None]]] | None = None,
        callbacks: list[Callable[["Trainer", dict[str, float]], None]] | None = None,
    ):
        if isinstance(total_steps, bool) or not isinstance(total_steps, int) or total_steps <= 0:
            raise ValueError(f"total_steps must be a positive integer, got {total_steps!r}")
        if grad_clip is not None and not (math.isfinite(grad_clip) and grad_clip > 0):
            raise ValueError(f"grad_clip must be a positive number or None, got {grad_clip!r}")
        self.loss_module, self.optimizer, self.scheduler = loss_module, optimizer, scheduler
        self.sample, self.total_steps = sample, int(total_steps)
        self.device = torch.device(device)
        self.grad_clip = grad_clip
        self.precision = precision
        self.compute_dtype = resolve_precision(precision, self.device)
        self.logger, self.log_every = logger, max(1, int(log_every))
        self.checkpoint_path = None if checkpoint_path is None else Path(checkpoint_path)
        self.checkpoint_every = max(1, int(checkpoint_every))
        self.config = dict(config or {})
        self.config_ignore = tuple(config_ignore)
        self.config_defaults = dict(config_defaults or {})
        self.allow_config_change = as_bool("allow_config_change", allow_config_change)
        self.process_group, self.progress = process_group, progress
        self.extra_state = dict(extra_state or {})
        self.callbacks = list(callbacks or [])
        self.step = 0
        self.history: list[dict[str, float]] = []
        self._params = [p for g in optimizer.param_groups for p in g["params"]]
        self._forward_module = loss_module
        if process_group is not None:
            from .distributed import wrap_distributed

            self._forward_module = wrap_distributed(loss_module, process_group)
        self._nonfinite: list[Tensor] = []  # total losses since the last sync, checked lazily

    # ---- checkpoints -------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        state = {
            "step": self.step,
            "loss_module": self.loss_module.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": None if self.scheduler is None else self.scheduler.state_dict(),
            "rng_cpu": torch.get_rng_state(),
            "rng_numpy": _numpy_rng_state(),
            "rng_python": _python_rng_state(),
            "config": self.config,
            "extra": {name: get() for name, (get, _) in self.extra_state.items()},
        }
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            state["rng_cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        missing = [name for name in self.extra_state if name not in state.get("extra", {})]
        if missing:
            raise ValueError(f"the checkpoint lacks the state of {missing} (written by another setup): it "
                             "cannot resume this run exactly")
        check_finite_state(state["loss_module"], "checkpoint")
        self.loss_module.load_state_dict(state["loss_module"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.scheduler is not None and state.get("scheduler") is not None:
            self.scheduler.load_state_dict(state["scheduler"])
        torch.set_rng_state(state["rng_cpu"])
        if "rng_numpy" in state:
            _set_numpy_rng_state(state["rng_numpy"])
        if "rng_python" in state:
            _set_python_rng_state(state["rng_python"])
        if "rng_cuda" in state and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["rng_cuda"])
        for name, value in state["extra"].items():
            if name in self.extra_state:
                self.extra_state[name][1](value)
        self.step = int(state["step"])

    def save(self) -> Path | None:
        if self.checkpoint_path is None:
            return None
        self._check_finite()
        return save_checkpoint(self.state_dict(), self.checkpoint_path)

    def maybe_resume(self) -> bool:
        """Resume from ``checkpoint_path`` if it exists; returns whether it did.

        Removes temporaries a killed save left behind, and refuses (:class:`ConfigMismatchError`) a
        checkpoint written with another configuration unless ``allow_config_change``.
        """
        if self.checkpoint_path is None:
            return False
        remove_stale_temporaries(self.checkpoint_path)
        if not self.checkpoint_path.is_file():
            return False
        # Loaded on the CPU: the RNG states must be CPU byte tensors (torch.set_rng_state and the CUDA
        # generators refuse device tensors), and load_state_dict copies every parameter and optimiser
        # state onto its parameter's device.
        state = load_checkpoint(self.checkpoint_path, map_location="cpu")
        diff = config_diff(state.get("config", {}), self.config, self.config_ignore, defaults=self.config_defaults)
        if diff:
            msg = (f"{self.checkpoint_path} was written by a run with another configuration:\n  "
                   + "\n  ".join(diff))
            if not self.allow_config_change:
                raise ConfigMismatchError(msg + "\nUse another output directory, or allow the change explicitly.")
            log.warning("%s\nresuming anyway (allow_config_change)", msg)
        self.load_state_dict(state)
        log.info("resumed from %s at step %d", self.checkpoint_path, self.step)
        return True

    # ---- the loop ----------------------------------------------------------------------------------
    def _check_finite(self) -> None:
        if not self._nonfinite:
            return
        losses = torch.stack(self._nonfinite)
        self._nonfinite.clear()
        bad = ~torch.isfinite(losses)
        if bool(bad.any()):
            first = self.step - len(losses) + int(bad.nonzero()[0]) + 1
            raise FloatingPointError(f"non-finite loss at step {first} (found at step {self.step}); nothing "
                                     "after the last finite checkpoint was saved")

    def train_step(self) -> dict[str, Tensor]:
        """One optimisation step; returns the step's scalar metrics as detached tensors (no host sync)."""
        self.loss_module.train()
        batch = self.sample().to(self.device)
        with autocast(self.compute_dtype, self.device):
            out = self._forward_module(batch)
        loss_keys = [k for k in out.keys() if isinstance(k, str) and k.startswith("loss_")]
        total = sum(out[k] for k in loss_keys)
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        metrics = {k: v.detach() for k, v in out.items() if isinstance(k, str) and v.numel() == 1}
        if self.grad_clip is not None:
            metrics["grad_norm"] = torch.nn.utils.clip_grad_norm_(self._params, self.grad_clip).detach()
        metrics["lr"] = torch.tensor(float(self.optimizer.param_groups[0]["lr"]))  # the rate this step used
        self.optimizer.step()
        if self.scheduler is not None:
            self.scheduler.step()
        metrics["loss_total"] = total.detach()
        self._nonfinite.append(metrics["loss_total"].float().reshape(()))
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
                step_metrics = self.train_step()
                self.step += 1
                if self.step % self.log_every == 0 or self.step == end:
                    self._check_finite()
                    metrics = {k: float(v) for k, v in step_metrics.items()}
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
        self._check_finite()
        return metrics
