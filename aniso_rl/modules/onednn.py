"""Inference-only fused kernels: oneDNN Linear layers with the bias and the activation in the GEMM epilogue.

PyTorch's ``F.linear`` (MKL ``addmm``) first writes the broadcast bias over the whole output, then
accumulates, and an activation after it is one more pass; at the planner's sizes (3,000 candidate rows
x 128-512 features) those passes cost as much as the GEMM. ``torch.ops.mkldnn._linear_pointwise`` does
all three in one call. Measured, 2 threads, AMX CPU (docs/performance.md):

| shape (rows, in -> out) | dtype | unfused | fused |
|---|---|---|---|
| 15000, 128 -> 768 (AdaLN modulation, 10 envs) | bf16 | 3.63 ms | 1.23 ms |
| 3000, 128 -> 512 + GELU (``pred_proj``) | fp32 | 5.53 ms | 2.29 ms |
| 15000, 10 -> 256 + SiLU (action encoder) | fp32 | 9.00 ms (Linear + F.silu) | 1.16 ms |

Outputs are bit-identical for the plain Linear, equal to float rounding with an activation. The paths
apply only without autograd, outside autocast, on CPU, with input and weight of one dtype, and in bf16
only where oneDNN computes bf16 on this CPU (AVX512-core and later; not on AVX2-only CPUs); inside
:func:`reference_kernels` every caller uses the training kernels instead (the reference the fast paths
are tested and benchmarked against).
"""

from __future__ import annotations

import contextlib

import torch
from torch import Tensor

__all__ = ["fast_paths_enabled", "fused_linear_applies", "onednn_linear", "reference_kernels"]

_HAS_FUSED_LINEAR = torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_linear_pointwise")
# oneDNN has no bf16 inner product below AVX512-core: on an AVX2-only CPU (e.g. AMD Zen 3) the fused call
# raises "could not create a primitive descriptor"; bf16 then keeps the module's own kernels.
_ONEDNN_BF16 = _HAS_FUSED_LINEAR and bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
_FAST_PATHS = {"enabled": True}
_ACTIVATIONS = {"none": "", "gelu": "none", "swish": ""}  # oneDNN attr -> its algorithm argument


def fast_paths_enabled() -> bool:
    """False inside :func:`reference_kernels`."""
    return _FAST_PATHS["enabled"]


@contextlib.contextmanager
def reference_kernels():
    """Within this context inference uses the training kernels (SDPA, separate GELU, unfused Linear layers):
    the computation the fast paths must equal, and the baseline benchmarks/bench_planner.py times them against."""
    previous = _FAST_PATHS["enabled"]
    _FAST_PATHS["enabled"] = False
    try:
        yield
    finally:
        _FAST_PATHS["enabled"] = previous


def fused_linear_applies(x: Tensor, weight: Tensor, dtypes=(torch.bfloat16,)) -> bool:
    """Whether :func:`onednn_linear` may replace the module call for ``x`` (see the module docstring)."""
    return (_FAST_PATHS["enabled"] and _HAS_FUSED_LINEAR and x.device.type == "cpu" and not torch.is_grad_enabled()
            and not torch.is_autocast_enabled("cpu") and x.dtype == weight.dtype and x.dtype in dtypes
            and (x.dtype != torch.bfloat16 or _ONEDNN_BF16))


def onednn_linear(x: Tensor, weight: Tensor, bias: Tensor | None, activation: str = "none") -> Tensor:
    """``activation(x @ weight.T + bias)`` in one oneDNN call; ``x`` [..., in], ``weight`` [out, in] -> [..., out].

    ``activation``: ``"none"``, ``"gelu"`` (exact erf GELU) or ``"swish"`` (SiLU)."""
    if activation not in _ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
    lead = x.shape[:-1]
    y = torch.ops.mkldnn._linear_pointwise(x.reshape(-1, x.shape[-1]), weight, bias, activation, [],
                                           _ACTIVATIONS[activation])
    return y.reshape(*lead, -1)
