"""The README's torchrun line, for real: `torchrun --nproc_per_node 2 recipes/train_lewm.py` (gloo, smoke
preset) keeps both ranks' parameters identical and ends where a one-process run of the same global batches
ends (float tolerance: the shards reduce in another order)."""

from __future__ import annotations

import sys

import torch

from .conftest import model_tensors, run_recipe, smoke_overrides

TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]


def _args(data, out, *extra):
    # 8 steps of a global batch of 8 clips (4 per rank); kappa 2 so the target logits train too.
    return smoke_overrides(data, out, "kappa=2.0", "preset.train.steps=8", "preset.train.checkpoint_every=4",
                           *extra)


def test_torchrun_two_ranks_equal_one_process_on_the_same_batches(smoke_data, tmp_path):
    ddp = run_recipe(_args(smoke_data, tmp_path / "ddp"), timeout=300, launcher=TORCHRUN)
    assert ddp.returncode == 0, ddp.stderr[-4000:]
    ranks = [torch.load(tmp_path / "ddp" / f"checkpoint_rank{r}.pt", weights_only=True) for r in range(2)]
    assert ranks[0]["step"] == ranks[1]["step"] == 8
    s0, s1 = ranks[0]["loss_module"], ranks[1]["loss_module"]
    # Same initial weights (DDP broadcast), same averaged gradients, global BatchNorm statistics: every
    # parameter and buffer (running stats, SIGReg step) is bit-identical across ranks.
    assert s0.keys() == s1.keys()
    assert [k for k in s0 if not torch.equal(s0[k], s1[k])] == []

    one = run_recipe(_args(smoke_data, tmp_path / "one"))
    assert one.returncode == 0, one.stderr[-4000:]
    other = run_recipe(_args(smoke_data, tmp_path / "other", "seed=7", f"data_dir={smoke_data}"))
    assert other.returncode == 0, other.stderr[-4000:]
    a, b, c = (model_tensors(tmp_path / d / "model.pt") for d in ("ddp", "one", "other"))
    float_keys = [k for k in a if a[k].is_floating_point()]
    gap = max(float((a[k] - b[k]).abs().max()) for k in float_keys)
    seed_gap = max(float((c[k] - b[k]).abs().max()) for k in float_keys)
    # Tolerance: the two runs differ only by float32 summation order (shard sums vs one sum, ~1e-7
    # relative per reduction). Adam normalises updates, so a rounding-level gradient difference moves a
    # parameter by at most ~lr x (relative gradient error) per step: 8 steps x 1e-3 x 1e-3 ~ 1e-5 even
    # for gradients near 0. Another seed (other clips, other init) moves parameters by O(1e-1).
    assert gap < 1e-4, f"DDP vs one process: max |diff| {gap:.3g} (another seed: {seed_gap:.3g})"
    assert seed_gap > 100 * max(gap, 1e-7)
    # And the model files agree on what was trained.
    ma = torch.load(tmp_path / "ddp" / "model.pt", weights_only=True)
    assert ma["run_config"]["world_size"] == 2 and ma["data"]["env"] == "tworoom"
