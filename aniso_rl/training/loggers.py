"""Run logging: TorchRL loggers by name, and a recorder of the learned target spectrum over training."""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["make_logger", "SpectrumRecorder"]


def make_logger(kind: str, log_dir: str | Path, exp_name: str):
    """A TorchRL logger: ``"csv"`` (default, no extra dependency), ``"tensorboard"``, ``"wandb"`` or ``"none"``."""
    kind = (kind or "none").lower()
    if kind == "none":
        return None
    from torchrl.record.loggers import CSVLogger

    if kind == "csv":
        return CSVLogger(exp_name=exp_name, log_dir=str(log_dir))
    if kind == "tensorboard":
        from torchrl.record.loggers import TensorboardLogger

        return TensorboardLogger(exp_name=exp_name, log_dir=str(log_dir))
    if kind == "wandb":
        from torchrl.record.loggers import WandbLogger

        return WandbLogger(exp_name=exp_name, save_dir=str(log_dir))
    raise ValueError(f"unknown logger {kind!r}: use csv, tensorboard, wandb or none")


class SpectrumRecorder:
    """Trainer callback appending ``{"step", "variances"}`` (sorted, descending) to a JSON-lines file.

    The learned target of Lambda-Reg (``loss_module.regularizer.target``); a no-op for SIGReg.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def __call__(self, trainer, metrics) -> None:
        target = getattr(getattr(trainer.loss_module, "regularizer", None), "target", None)
        if target is None:
            return
        v = target.variances().detach().float().sort(descending=True).values.cpu().tolist()
        with self.path.open("a") as f:
            f.write(json.dumps({"step": trainer.step, "variances": v}) + "\n")
