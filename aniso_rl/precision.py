"""Numeric precision of training, planning and evaluation: ``"auto" | "fp32" | "bf16"``.

``"auto"`` is bf16 on CUDA and on CPUs whose matrix units compute bf16 in hardware, fp32 elsewhere.
Detection on CPU (:func:`cpu_has_bf16_matmul`): the ``amx_bf16`` or ``avx512_bf16`` flag in
``/proc/cpuinfo`` (Linux; Intel Sapphire Rapids and later, AMD Zen 4 and later). Without those flags
oneDNN emulates bf16 with fp32 arithmetic plus conversions, which is slower than fp32, so ``auto``
stays fp32 there (measured on an AVX2-only CPU: bf16 brought nothing).

What runs in bf16 where bf16 is chosen (measured on a Sapphire Rapids CPU, 2 threads,
benchmarks/bench_planner.py and bench_objectives.py): matmuls and convolutions (AMX: 2.0 TFLOP/s bf16
vs 0.33 fp32 for 2048^3); torch 2.13's CPU SDPA is 2x slower in bf16 than fp32 at the predictor's 3-token
windows and its backward ~5x slower at 64 px ViT-Tiny, so attention never runs bf16 SDPA on CPU: the
planner and ViT sequences of <= 128 tokens use eager attention (bf16 matmuls, fp32 softmax), the rest
fp32 SDPA;
SIGReg / Lambda-Reg always compute in fp32 (a sum of 17 x 1024 squared small differences); the planner's
cost, the predictor's final LayerNorm and projector run in fp32 so candidates are ranked at fp32 precision.
"""

from __future__ import annotations

import contextlib
import functools
from pathlib import Path

import torch

__all__ = ["PRECISIONS", "cpu_has_bf16_matmul", "cpuinfo_has_bf16_matmul", "cpu_model_name", "describe_compute",
           "resolve_precision", "autocast", "fp32_attention_region"]

PRECISIONS = ("auto", "fp32", "bf16")


@functools.lru_cache(maxsize=1)
def cpu_has_bf16_matmul() -> bool:
    """Whether this CPU has bf16 matrix / dot-product instructions (``amx_bf16`` or ``avx512_bf16``)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:  # not Linux: assume no (fp32 is always correct)
        return False
    return cpuinfo_has_bf16_matmul(text)


def cpuinfo_has_bf16_matmul(text: str) -> bool:
    """Whether the first ``flags`` line of a ``/proc/cpuinfo`` text lists ``amx_bf16`` or ``avx512_bf16``.

    Example:
        >>> cpuinfo_has_bf16_matmul("flags\t: fpu avx2 fma avx512_bf16 amx_tile")
        True
        >>> cpuinfo_has_bf16_matmul("flags\t: fpu avx avx2 fma")   # AVX2-only (e.g. AMD Zen 3)
        False
    """
    for line in text.splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            return bool(flags & {"amx_bf16", "avx512_bf16"})
    return False


@functools.lru_cache(maxsize=1)
def cpu_model_name() -> str | None:
    """The CPU's model name from ``/proc/cpuinfo`` (``None`` where it cannot be read)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return None


def describe_compute(precision: str, device: str | torch.device = "cpu") -> dict:
    """What a run computed on: the device, its model, bf16 hardware, and the dtype ``precision`` resolved
    to there. ``"auto"`` means bf16 on one machine and fp32 on another, so a result records this beside
    its numbers (provenance: two runs of one config can differ by precision only).

    Example:
        >>> info = describe_compute("fp32", "cpu")
        >>> info["dtype"], info["device"]
        ('float32', 'cpu')
    """
    dtype = resolve_precision(precision, device)
    dev = torch.device(device)
    if dev.type == "cuda":
        name, bf16 = torch.cuda.get_device_name(dev), True
    else:
        name, bf16 = cpu_model_name(), cpu_has_bf16_matmul()
    return {"device": dev.type, "name": name, "bf16_matmul": bf16, "precision": precision,
            "dtype": str(dtype).removeprefix("torch."), "threads": torch.get_num_threads(), "torch": torch.__version__}


def resolve_precision(precision: str, device: str | torch.device = "cpu") -> torch.dtype:
    """``torch.float32`` or ``torch.bfloat16`` for ``precision`` on ``device``.

    Example:
        >>> resolve_precision("fp32", "cpu")
        torch.float32
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if precision == "fp32":
        return torch.float32
    if precision == "bf16":
        return torch.bfloat16
    dev = torch.device(device)
    if dev.type == "cuda" or (dev.type == "cpu" and cpu_has_bf16_matmul()):
        return torch.bfloat16
    return torch.float32


def autocast(dtype: torch.dtype, device: str | torch.device):
    """``torch.autocast`` to ``dtype`` on ``device``'s type, or a no-op context for fp32."""
    dev = torch.device(device)
    if dtype == torch.float32:
        return contextlib.nullcontext()
    return torch.autocast(device_type=dev.type, dtype=dtype)


def fp32_attention_region(x: torch.Tensor) -> bool:
    """Inside CPU bf16 autocast: attention should leave it and run in fp32 (see the module docstring)."""
    return x.device.type == "cpu" and torch.is_autocast_enabled("cpu")
