"""``aniso_rl.precision``: the names, what ``auto`` resolves to on which hardware, and the record of it."""

import pytest
import torch

from aniso_rl import precision
from aniso_rl.precision import autocast, cpuinfo_has_bf16_matmul, describe_compute, resolve_precision

SPR = "processor\t: 0\nflags\t\t: fpu sse2 avx2 fma avx512f avx512_bf16 amx_bf16 amx_tile\n"
ZEN3 = "processor\t: 0\nmodel name\t: AMD EPYC 7B13\nflags\t\t: fpu sse2 avx avx2 fma\n"


def test_explicit_names_resolve_everywhere():
    assert resolve_precision("fp32", "cpu") == torch.float32
    assert resolve_precision("bf16", "cpu") == torch.bfloat16


@pytest.mark.parametrize("bad", ["float32", "BF16", "", "fp16"])
def test_unknown_precision_is_refused(bad):
    with pytest.raises(ValueError, match="precision must be one of"):
        resolve_precision(bad, "cpu")


def test_cpuinfo_flags():
    assert cpuinfo_has_bf16_matmul(SPR) and not cpuinfo_has_bf16_matmul(ZEN3)
    assert not cpuinfo_has_bf16_matmul("")  # no flags line (not Linux x86): fp32, always correct


@pytest.mark.parametrize("has_bf16, expected", [(True, torch.bfloat16), (False, torch.float32)])
def test_auto_follows_the_cpus_bf16_hardware(monkeypatch, has_bf16, expected):
    monkeypatch.setattr(precision, "cpu_has_bf16_matmul", lambda: has_bf16)
    assert resolve_precision("auto", "cpu") == expected
    info = describe_compute("auto", "cpu")
    assert info["bf16_matmul"] is has_bf16 and info["dtype"] == str(expected).removeprefix("torch.")
    assert info["precision"] == "auto" and info["device"] == "cpu" and info["threads"] == torch.get_num_threads()


def test_fp32_autocast_is_a_no_op_and_bf16_autocast_casts_matmuls():
    a = torch.randn(4, 8)
    with autocast(torch.float32, "cpu"):
        assert (a @ a.T).dtype == torch.float32 and not torch.is_autocast_enabled("cpu")
    with autocast(torch.bfloat16, "cpu"):
        assert (a @ a.T).dtype == torch.bfloat16
