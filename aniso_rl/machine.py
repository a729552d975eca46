"""What a measurement records about the machine: CPU model and flags, threads, load, matmul peaks, FLOPs.

Machines differ between runs (an AVX2-only CPU at ~75 GFLOP/s fp32, a Sapphire Rapids with AMX-BF16 at
~330 fp32 / ~2,000 bf16 GFLOP/s): a number without its CPU is meaningless. Every benchmark JSON
(``benchmarks/``) and the recipes' timed records (planner sweep, decomposition) use these.

Example:
    >>> import torch
    >>> count_flops(lambda: torch.ones(4, 8) @ torch.ones(8, 3))  # 2 * 4 * 8 * 3
    192
    >>> sorted(cpu_description())
    ['cpus', 'flags', 'model']
"""

from __future__ import annotations

import math
import os
import platform
import subprocess
import time

import torch
from torch.utils.flop_counter import (
    FlopCounterMode,
    flop_registry,
    register_flop_formula,
)

from .precision import cpu_has_bf16_matmul

__all__ = ["FLAGS_OF_INTEREST", "bf16_skip_reason", "count_flops", "cpu_description", "machine_record",
           "matmul_peak_gflops"]

FLAGS_OF_INTEREST = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile", "avx512_fp16")


def cpu_description() -> dict:
    model, flags = platform.processor() or platform.machine(), set()
    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        for line in text.splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "Model name":
                model = value.strip()
            elif key.strip() == "Flags":
                flags = set(value.split())
    except (OSError, subprocess.SubprocessError):
        pass
    return {"model": model, "flags": [f for f in FLAGS_OF_INTEREST if f in flags], "cpus": os.cpu_count()}


def matmul_peak_gflops(dtype: torch.dtype = torch.float32, n: int = 2048, repeats: int = 5) -> float:
    """Best n x n x n GEMM throughput in ``dtype`` at the current thread count."""
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n**3 / best / 1e9


if hasattr(torch.ops.mkldnn, "_linear_pointwise") and torch.ops.mkldnn._linear_pointwise not in flop_registry:
    # The fused oneDNN Linear (+ GELU / SiLU) of the inference fast paths is not an aten matmul: without this
    # formula the counter skips it and the fraction of the peak reads low (1.36 vs 1.73 TFLOP on a paper plan).
    # Registered once per process (the registry refuses a second formula for the same op).
    @register_flop_formula(torch.ops.mkldnn._linear_pointwise)
    def _fused_linear_flops(x_shape, w_shape, *args, out_shape=None, **kwargs) -> int:
        return 2 * math.prod(x_shape[:-1]) * x_shape[-1] * w_shape[0]


class _GlobalOnly:
    """FlopCounterMode's module tracker, tracking nothing (every count goes to "Global", the total): the real
    one hooks every module's backward, which ``torch.autograd.grad`` on a leaf (the gradient planners' Adam
    steps) refuses inside the counter ("A leaf node was passed to _will_engine_execute_node")."""

    parents = frozenset({"Global"})

    def __enter__(self):
        return self

    def __exit__(self, *args) -> None:
        return None


def count_flops(fn) -> int:
    """FLOPs of one call of ``fn`` (``torch.utils.flop_counter``: matmuls, convolutions and their
    backward, attention, and the fused oneDNN Linear registered above; element-wise work is not counted).
    The total only (no per-module table), so ``fn`` may call ``torch.autograd.grad``."""
    counter = FlopCounterMode(display=False)
    counter.mod_tracker = _GlobalOnly()
    with counter:
        fn()
    return int(counter.get_total_flops())


def machine_record(threads: int) -> dict:
    """The ``"machine"`` entry of a benchmark JSON (matmul peaks measured now, at ``threads`` threads).

    Without bf16 matrix hardware (no AMX / AVX512-BF16, no CUDA) torch emulates bf16 GEMMs at ~1.5
    GFLOP/s (an AVX2 EPYC: 512^3 in 0.2 s), and a 2048^3 one did not finish in 10 minutes there, so the
    bf16 peak is then measured at 512^3 (``bf16_peak_size``).
    """
    hardware = torch.cuda.is_available() or cpu_has_bf16_matmul()
    bf16_n = 2048 if hardware else 512
    return {
        "cpu": cpu_description(), "torch": torch.__version__, "threads": threads,
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "load_average": os.getloadavg(),
        "matmul_peak_gflops": {"fp32": matmul_peak_gflops(torch.float32),
                               "bf16": matmul_peak_gflops(torch.bfloat16, n=bf16_n)},
        "bf16_matmul_hardware": hardware,
        "bf16_peak_size": bf16_n,
    }


def bf16_skip_reason(record: dict, emulated: bool = False) -> str | None:
    """Why a benchmark leaves out its bf16 variants on this machine, or None where it runs them.

    Without bf16 matrix hardware torch emulates bf16 GEMMs ~50x below the fp32 peak (``machine_record``):
    a bf16 plan or training step there would take hours and measure the emulation, not the method.
    ``emulated=True`` runs them anyway (e.g. to check that the bf16 code path works on such a CPU).
    """
    if emulated or record.get("bf16_matmul_hardware", True):
        return None
    return (f"no bf16 matrix hardware on {record['cpu']['model']!r} (flags: {' '.join(record['cpu']['flags'])}): "
            f"bf16 is emulated at {record['matmul_peak_gflops']['bf16']:.1f} GFLOP/s vs "
            f"{record['matmul_peak_gflops']['fp32']:.0f} fp32")
