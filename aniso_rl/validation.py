"""Argument checks shared by the library: real scalars (Python, NumPy or 0-d tensors), integers, booleans,
devices, finite tensors and image sides.

Each check runs at the call, before any work, and its message names the argument: ``kappa=np.float32(2.0)``
or ``torch.tensor(2.)`` are numbers and pass, while ``True``, ``"2"``, ``nan``, ``2.5`` episodes,
``max_steps=-1`` or ``resolution=0`` are refused there instead of yielding an untrainable dataset or an
error deep inside a library (``range() arg 3 must not be zero``, ``ZeroDivisionError``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from aniso_envs.base import MIN_RESOLUTION

__all__ = ["MIN_RESOLUTION", "as_real", "as_int", "as_bool", "check_int", "check_resolution", "check_booleans",
           "check_device", "non_finite_tensors", "check_finite_tensors"]

# How many offending tensors a refusal names: a corrupted file can hold hundreds; the count says the rest.
_MAX_NAMED = 10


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


def check_int(name: str, value: Any, minimum: int | None = None, *, allow_none: bool = False) -> int | None:
    """:func:`as_int` with ``low=minimum``, and ``None`` passed through when ``allow_none``.

    Raises:
        TypeError: not an integer (e.g. ``episodes=2.5``; ``2.0`` is refused too: a float count is a bug).
        ValueError: below ``minimum``.

    Examples:
        >>> check_int("episodes", 3, 1), check_int("max_steps", None, 1, allow_none=True)
        (3, None)
        >>> check_int("episodes", 2.5, 1)
        Traceback (most recent call last):
        ...
        TypeError: episodes must be an integer, got 2.5 (float)
    """
    if value is None and allow_none:
        return None
    return as_int(name, value, low=minimum)


def check_resolution(name: str, value: Any, *, allow_none: bool = False) -> int | None:
    """An image side for a stored dataset: an integer >= :data:`MIN_RESOLUTION` (16 px, the smallest side
    the environments render at: ``aniso_envs.base.MIN_RESOLUTION``, defined there since ``aniso_envs``
    knows nothing of this library).

    Examples:
        >>> check_resolution("resolution", 3)
        Traceback (most recent call last):
        ...
        ValueError: resolution must be >= 16 pixels (MIN_RESOLUTION), got 3
    """
    value = check_int(name, value, allow_none=allow_none)
    if value is not None and value < MIN_RESOLUTION:
        raise ValueError(f"{name} must be >= {MIN_RESOLUTION} pixels (MIN_RESOLUTION), got {value}")
    return value


def as_bool(name: str, value) -> bool:
    """``value`` if it is a real boolean (Python or NumPy ``bool``), else a ``TypeError`` naming ``name``.

    Strings are refused, ``"false"`` and ``"no"`` included: ``bool("no")`` is True, so a string flag would
    mean "yes" (``overwrite=no`` would delete a dataset). Hydra parses ``true`` / ``false`` on the command
    line as booleans; ``0`` / ``1`` are refused too (a flag is not a count).

    Example:
        >>> as_bool("overwrite", False)
        False
        >>> as_bool("overwrite", "no")
        Traceback (most recent call last):
        ...
        TypeError: overwrite must be true or false, got 'no' (str)
    """
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise TypeError(f"{name} must be true or false, got {value!r} ({type(value).__name__})")


def check_booleans(options: Mapping, names) -> None:
    """:func:`as_bool` on each option of ``names`` present in ``options``, raising once for all offenders.

    For the flags of a recipe's configuration, checked before any work starts. A dotted name
    (``"preset.eval.parallel"``) looks into nested mappings.

    Example:
        >>> check_booleans({"evaluate": "no", "eval": {"parallel": "off"}}, ["evaluate", "eval.parallel"])
        Traceback (most recent call last):
        ...
        TypeError: these options must be true or false: evaluate='no' (str), eval.parallel='off' (str)
    """
    bad = []
    for name in names:
        node, found = options, True
        for part in name.split("."):
            if not isinstance(node, Mapping) or part not in node:
                found = False
                break
            node = node[part]
        if found and not isinstance(node, (bool, np.bool_)):
            bad.append(f"{name}={node!r} ({type(node).__name__})")
    if bad:
        raise TypeError("these options must be true or false: " + ", ".join(bad))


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


def non_finite_tensors(tensors: Mapping) -> dict[str, tuple[int, int, int]]:
    """``{name: (nan_count, inf_count, numel)}`` of the floating / complex tensors holding a NaN or inf.

    Integer, bool and non-tensor entries (``num_batches_tracked``, step counters) cannot hold either and
    are skipped. A tensor on the ``meta`` device has no values and is skipped too.

    Example:
        >>> non_finite_tensors({"w": torch.tensor([1.0, float("nan"), float("inf")]), "n": torch.tensor(3)})
        {'w': (1, 1, 3)}
    """
    out = {}
    for name, value in tensors.items():
        if not isinstance(value, torch.Tensor) or value.is_meta:
            continue
        if not (value.is_floating_point() or value.is_complex()):
            continue
        finite = torch.isfinite(value)
        if bool(finite.all()):
            continue
        nan = int(torch.isnan(value).sum())
        out[str(name)] = (nan, int((~finite).sum()) - nan, int(value.numel()))
    return out


def check_finite_tensors(tensors: Mapping, where: str, *, error: type[Exception] = ValueError) -> None:
    """Raise ``error`` naming every tensor of ``tensors`` with a NaN or inf (see :func:`non_finite_tensors`).

    Why every loader of weights calls it: a NaN weight loads without complaint and yields NaN
    embeddings, which a planner then ranks as if they were costs (every candidate "ties").

    Example:
        >>> check_finite_tensors({"a": torch.ones(2), "b": torch.tensor([0.0, float("inf")])}, "model.pt")
        Traceback (most recent call last):
        ...
        ValueError: model.pt: 1 tensor holds non-finite values: 'b' has non-finite values (0 NaN, 1 inf of 2)
    """
    bad = non_finite_tensors(tensors)
    if not bad:
        return
    named = [f"{name!r} has non-finite values ({nan} NaN, {inf} inf of {numel})"
             for name, (nan, inf, numel) in list(bad.items())[:_MAX_NAMED]]
    if len(bad) > _MAX_NAMED:
        named.append(f"and {len(bad) - _MAX_NAMED} more")
    holds = "tensor holds" if len(bad) == 1 else "tensors hold"
    raise error(f"{where}: {len(bad)} {holds} non-finite values: " + "; ".join(named))
