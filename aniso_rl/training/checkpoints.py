"""Checkpoints as plain state_dicts plus a JSON-able config, written atomically and verified on load.

A checkpoint is a dict of tensors, numbers, strings, lists and dicts only, so it loads with
``torch.load(path, weights_only=True)`` (no pickled objects). It is written atomically
(:func:`aniso_rl.files.atomic_torch_save`: a temporary file in the same folder, fsync'ed and moved into
place with ``os.replace``): an interruption never leaves a half-written checkpoint under the final name
(a kill during the write leaves ``<name>.<random>.tmp``, removed by :func:`remove_stale_temporaries` on
the next start).

Integrity: :func:`save_checkpoint` stores a BLAKE2b digest of every leaf (tensor bytes with dtype and
shape, and every number / string) under ``"integrity"``; :func:`load_checkpoint` recomputes it and
raises :class:`CorruptCheckpointError` on a mismatch, so bytes overwritten inside tensor data (which
``torch.load`` happily returns) are caught. Hashing costs ~1 s per GB (72 MB for the paper model).
Files written before the digest existed still load (nothing to verify).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from ..files import atomic_torch_save, remove_stale_temporaries

__all__ = ["save_checkpoint", "load_checkpoint", "CorruptCheckpointError", "payload_digest",
           "remove_stale_temporaries", "config_diff", "check_finite_state", "checkpoint_path",
           "check_process_count", "ProcessCountMismatchError"]

log = logging.getLogger(__name__)

INTEGRITY = "integrity"


class CorruptCheckpointError(RuntimeError):
    """A checkpoint file that cannot be read, fails its digest, or holds non-finite parameters."""


class ProcessCountMismatchError(RuntimeError):
    """A run folder holds the checkpoints of a run with another number of processes."""


def checkpoint_path(run_dir: str | os.PathLike, rank: int, world: int) -> Path:
    """Where rank ``rank`` of a ``world``-process run checkpoints: ``checkpoint.pt`` for one process,
    ``checkpoint_rank<r>.pt`` for each rank of a multi-process run (every rank saves its own state)."""
    return Path(run_dir) / ("checkpoint.pt" if world == 1 else f"checkpoint_rank{rank}.pt")


def check_process_count(run_dir: str | os.PathLike, world: int) -> None:
    """Refuse a run folder whose checkpoints were written by a run with another number of processes.

    Without this a one-process run in the folder of a two-process run finds no ``checkpoint.pt``, trains
    from step 0 and replaces ``model.pt``, ``metrics.csv`` and ``result.json`` beside the stale
    ``checkpoint_rank*.pt`` (and the reverse).

    Example:
        >>> import tempfile, pathlib
        >>> run = pathlib.Path(tempfile.mkdtemp()); _ = (run / "checkpoint_rank0.pt").write_bytes(b"")
        >>> _ = (run / "checkpoint_rank1.pt").write_bytes(b"")
        >>> check_process_count(run, 2)
        >>> check_process_count(run, 1)
        Traceback (most recent call last):
        ...
        aniso_rl.training.checkpoints.ProcessCountMismatchError: ... a 2-process run ...
    """
    run_dir = Path(run_dir)
    single = (run_dir / "checkpoint.pt").is_file()
    ranks = sorted(int(p.stem[len("checkpoint_rank"):]) for p in run_dir.glob("checkpoint_rank*.pt")
                   if p.stem[len("checkpoint_rank"):].isdigit())
    if not single and not ranks:
        return
    found = 1 if single and not ranks else (len(ranks) if not single else None)
    if found == world and (world == 1 or ranks == list(range(world))):
        return
    held = ("checkpoint.pt" if single else "") + (" and " if single and ranks else "") + \
        (", ".join(f"checkpoint_rank{r}.pt" for r in ranks) if ranks else "")
    what = "one-process and multi-process checkpoints" if found is None else (
        "a one-process run" if found == 1 else f"a {found}-process run")
    raise ProcessCountMismatchError(
        f"{run_dir} holds the checkpoints of {what} ({held}), and this run has {world} process(es): resume "
        f"it with the process count it started with (torchrun --nproc_per_node N for N > 1), or use another "
        f"out_dir")


def _leaves(obj: Any, path: str = ""):
    # Deterministic order: dict keys sorted by their string form (optimizer state has int keys).
    if isinstance(obj, dict):
        for key in sorted(obj, key=lambda k: (type(k).__name__, str(k))):
            yield from _leaves(obj[key], f"{path}/{type(key).__name__}:{key}")
    elif isinstance(obj, (list, tuple)):
        yield path + f"#{type(obj).__name__}{len(obj)}", None
        for i, item in enumerate(obj):
            yield from _leaves(item, f"{path}[{i}]")
    else:
        yield path, obj


def payload_digest(payload: dict[str, Any]) -> str:
    """BLAKE2b over every leaf of ``payload`` (its ``"integrity"`` entry excluded)."""
    h = hashlib.blake2b(digest_size=32)
    for path, leaf in _leaves({k: v for k, v in payload.items() if k != INTEGRITY}):
        h.update(path.encode())
        if isinstance(leaf, torch.Tensor):
            t = leaf.detach().cpu().contiguous()
            h.update(f"|{t.dtype}|{tuple(t.shape)}|".encode())
            if t.numel():
                h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
        else:
            h.update(b"|" + json.dumps(leaf, default=repr).encode())
    return h.hexdigest()


def save_checkpoint(payload: dict[str, Any], path: str | os.PathLike) -> Path:
    """Atomically write ``payload`` (state_dicts + config) with its digest to ``path``; returns the path."""
    payload = {**payload, INTEGRITY: {"blake2b": payload_digest(payload)}}
    return atomic_torch_save(payload, path)


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint with ``weights_only=True`` and verify its digest.

    Raises:
        FileNotFoundError: nothing at ``path``.
        CorruptCheckpointError: unreadable file, or the digest of its content differs from the stored one.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises RuntimeError / UnpicklingError / zip errors for damaged files
        raise CorruptCheckpointError(f"{path} cannot be read as a checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(payload, dict):
        raise CorruptCheckpointError(f"{path} holds a {type(payload).__name__}, not a checkpoint dict")
    stored = payload.pop(INTEGRITY, None)
    if stored is None:
        log.warning("%s has no integrity digest (written by an older version): not verified", path)
    elif stored.get("blake2b") != payload_digest(payload):
        raise CorruptCheckpointError(f"{path} is corrupt: its content does not match the digest stored when it "
                                     "was written (the file was modified or damaged on disk)")
    return payload


def check_finite_state(state_dict: dict[str, torch.Tensor], where: str) -> None:
    """Raise :class:`CorruptCheckpointError` naming the first floating tensor with a NaN / inf."""
    for name, value in state_dict.items():
        if isinstance(value, torch.Tensor) and value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise CorruptCheckpointError(f"{where}: parameter {name!r} has non-finite values")


def config_diff(old: Any, new: Any, ignore: tuple[str, ...] = (), prefix: str = "",
                defaults: Mapping[str, Any] | None = None) -> list[str]:
    """Dotted keys where two nested JSON-like configs differ (``ignore``: dotted prefixes to skip).

    ``defaults``: dotted key -> the value a key absent from ``old`` stands for (a field added to the
    configuration after ``old`` was written, e.g. ``{"preset.model.name": "lewm"}``: every run before the
    field existed trained LeWM).

    Example:
        >>> config_diff({"model": {"width": 16}}, {"model": {"width": 16, "name": "lewm"}},
        ...             defaults={"model.name": "lewm"})
        []
        >>> config_diff({"model": {"width": 16}}, {"model": {"width": 32, "name": "frozen"}},
        ...             defaults={"model.name": "lewm"})
        ["model.name: 'lewm' -> 'frozen'", 'model.width: 16 -> 32']
    """
    defaults = defaults or {}
    if any(prefix == i or prefix.startswith(i + ".") for i in ignore if prefix):
        return []
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new), key=str):
            sub = f"{prefix}.{key}" if prefix else str(key)
            if key not in old and sub in defaults:
                out.extend(config_diff(defaults[sub], new.get(key, defaults[sub]), ignore, sub, defaults))
            elif key not in old or key not in new:
                if not any(sub == i or sub.startswith(i + ".") for i in ignore):
                    out.append(f"{sub}: {old.get(key, '<absent>')!r} -> {new.get(key, '<absent>')!r}")
            else:
                out.extend(config_diff(old[key], new[key], ignore, sub, defaults))
        return out
    return [] if old == new else [f"{prefix}: {old!r} -> {new!r}"]
