"""Argument checks shared by the library: real scalars (Python, NumPy or 0-d tensors) and integers.

Why a helper: ``kappa=np.float32(2.0)`` or ``torch.tensor(2.)`` are legitimate numbers a user passes,
while ``True``, ``"2"``, ``nan`` or ``2.5`` episodes are mistakes that used to pass or fail far away.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
import torch

__all__ = ["as_real", "as_int", "check_device"]


def as_real(name: str, value, *, low: float | None = None, low_inclusive: bool = True,
            high: float | None = None, finite: bool = True) -> float:
    """``value`` as a float, or a ``ValueError`` / ``TypeError`` naming ``name`` and the allowed range.

    Accepts Python and NumPy reals and one-element tensors; refuses bools, strings, NaN (and inf
    when ``finite``), and values outside ``[low, high]`` (``(low, high]`` without ``low_inclusive``).

    Example:
        >>> as_real("kappa", np.float32(2.0), low=1.0)
        2.0
    """
    if isinstance(value, torch.Tensor):
        if value.numel() != 1 or value.is_complex():
            raise TypeError(f"{name} must be a real scalar, got a tensor of shape {tuple(value.shape)}")
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    out = float(value)
    if math.isnan(out) or (finite and math.isinf(out)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if low is not None and (out < low or (out == low and not low_inclusive)):
        raise ValueError(f"{name} must be {'>=' if low_inclusive else '>'} {low}, got {value!r}")
    if high is not None and out > high:
        raise ValueError(f"{name} must be <= {high}, got {value!r}")
    return out


def as_int(name: str, value, *, low: int | None = None) -> int:
    """``value`` as an int (Python or NumPy integer, or a one-element integer tensor), else an error.

    Floats are refused, ``2.0`` included: a float count (``episodes=2.5``) is a bug, not a rounding matter.

    Example:
        >>> as_int("batch_size", np.int64(8), low=1)
        8
    """
    if isinstance(value, torch.Tensor) and value.numel() == 1 and not value.is_floating_point():
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    out = int(value)
    if low is not None and out < low:
        raise ValueError(f"{name} must be >= {low}, got {out}")
    return out


def check_device(device) -> "torch.device":
    """``device`` as a ``torch.device`` that exists on this machine, else a ``ValueError`` saying why.

    Example:
        >>> check_device("cpu")
        device(type='cpu')
    """
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"device {device!r} is not a torch device ({exc})") from exc
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device={device!r} was asked for, but this machine has no usable CUDA GPU "
                             "(use device=cpu)")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(f"device={device!r}: only {torch.cuda.device_count()} CUDA device(s) here")
    elif dev.type not in ("cpu", "mps", "xpu"):
        raise ValueError(f"device {device!r}: unsupported device type {dev.type!r}")
    return dev
