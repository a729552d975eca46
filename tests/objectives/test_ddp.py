"""DDP: the all-reduced statistic over two gloo ranks equals the single-process full-batch one."""

from pathlib import Path

import torch

from aniso_rl.objectives import LambdaReg
from tests.ranks import run_ranks

from ._ddp_worker import global_mask

WORKER = Path(__file__).with_name("_ddp_worker.py")


def _single_process(mask=None):
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(4, 64, 12, generator=gen, dtype=torch.float64)
    enc = torch.nn.Linear(12, 8, bias=False).double()
    with torch.no_grad():
        enc.weight.copy_(torch.randn(8, 12, generator=gen, dtype=torch.float64) * 0.5)
    reg = LambdaReg(8, kappa=2.0, num_directions=128).double()
    with torch.no_grad():
        reg.target.alpha.copy_(torch.linspace(-0.3, 0.3, 8, dtype=torch.float64))
    stat = reg(enc(x), step=5, mask=mask)
    stat.backward()
    return stat.detach(), enc.weight.grad, reg.target.alpha.grad


def _run_ranks(tmp_path, *extra):
    run_ranks(WORKER, [[r, 2, tmp_path / "init", tmp_path / f"out{r}.pt", *extra] for r in range(2)], timeout=120)
    return [torch.load(tmp_path / f"out{r}.pt", weights_only=True) for r in range(2)]


def test_two_rank_gloo_statistic_and_gradients_match_single_process(tmp_path):
    outs = _run_ranks(tmp_path)
    stat, enc_grad, alpha_grad = _single_process()
    for out in outs:
        # float64: the all-reduce only regroups the N = 64 cos/sin sums (32 + 32) and averages two gradients;
        # ~64 eps x the statistic's amplification |ecf| / |ecf - phi| (~8) = 1e-13 (measured 2e-16 relative,
        # gradients of size 0.07-3 to 2e-15) -> 1e-10 relative
        assert abs(float(out["stat"]) - float(stat)) < 1e-10 * max(1.0, abs(float(stat)))
        assert torch.allclose(out["enc_grad"], enc_grad, rtol=1e-10, atol=1e-12)
        assert torch.allclose(out["alpha_grad"], alpha_grad, rtol=1e-10, atol=1e-12)
    # Without the all-reduce each rank would see a different statistic (N = 32, its own half).
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(4, 64, 12, generator=gen, dtype=torch.float64)
    w = torch.randn(8, 12, generator=gen, dtype=torch.float64) * 0.5
    reg = LambdaReg(8, kappa=2.0, num_directions=128).double()
    with torch.no_grad():
        reg.target.alpha.copy_(torch.linspace(-0.3, 0.3, 8, dtype=torch.float64))
    half = reg(x[:, :32] @ w.T, step=5)
    assert abs(float(half) - float(stat)) > 1e-3  # measured 4.2 apart


def test_masked_two_rank_statistic_sums_the_valid_counts(tmp_path):
    """With a padding mask the global N_t is the sum of the ranks' valid counts (20 + 32, 32 + 1, 1 + 32)."""
    mask = global_mask()
    outs = _run_ranks(tmp_path, "mask")
    stat, enc_grad, alpha_grad = _single_process(mask)
    for out in outs:
        # the same float64 margins as the unmasked run: the all-reduce regroups the valid rows' sums
        assert abs(float(out["stat"]) - float(stat)) < 1e-10 * max(1.0, abs(float(stat)))
        assert torch.allclose(out["enc_grad"], enc_grad, rtol=1e-10, atol=1e-12)
        assert torch.allclose(out["alpha_grad"], alpha_grad, rtol=1e-10, atol=1e-12)
    unmasked, _, _ = _single_process()
    assert abs(float(unmasked) - float(stat)) > 1e-3  # the mask matters
