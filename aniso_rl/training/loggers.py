"""Run logging: TorchRL loggers by name, and a recorder of the learned target spectrum over training."""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["make_logger", "SpectrumRecorder"]


LOGGERS = ("csv", "tensorboard", "wandb", "none")


def make_logger(kind: str, log_dir: str | Path, exp_name: str, create: bool = True):
    """A TorchRL logger: ``"csv"`` (default, no extra dependency), ``"tensorboard"``, ``"wandb"`` or ``"none"``.

    ``create=False`` only validates ``kind`` and returns ``None`` (non-zero ranks of a DDP run), so a
    typo fails on every rank before any work.
    """
    kind = (kind or "none").lower()
    if kind not in LOGGERS:
        raise ValueError(f"unknown logger {kind!r}: use one of {', '.join(LOGGERS)}")
    if kind == "none" or not create:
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


class SpectrumRecorder:
    """Trainer callback appending ``{"step", "variances"}`` (sorted, descending) to a JSON-lines file.

    The learned target of Lambda-Reg (``loss_module.regularizer.target``); a no-op for SIGReg.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def truncate_after(self, step: int) -> None:
        """Drop entries logged after ``step`` (a killed run logs past its last checkpoint; a resume redoes them)."""
        if not self.path.is_file():
            return
        lines = [ln for ln in self.path.read_text().splitlines() if ln.strip()]
        kept = [ln for ln in lines if json.loads(ln)["step"] <= step]
        if len(kept) != len(lines):
            self.path.write_text("".join(ln + "\n" for ln in kept))

    def __call__(self, trainer, metrics) -> None:
        target = getattr(getattr(trainer.loss_module, "regularizer", None), "target", None)
        if target is None:
            return
        v = target.variances().detach().float().sort(descending=True).values.cpu().tolist()
        with self.path.open("a") as f:
            f.write(json.dumps({"step": trainer.step, "variances": v}) + "\n")
