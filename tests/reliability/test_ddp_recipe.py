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
    # adam_eps 1e-3 (instead of 1e-8) keeps AdamW's update Lipschitz in the gradient: the bias of the
    # Linear before each BatchNorm has an analytic gradient of exactly 0, and with eps 1e-8 AdamW turns
    # its +-4e-8 rounding noise into full +-lr steps whose sign depends on the summation order (measured:
    # the gradients of the two runs agree to 1e-5 relative, the eps-1e-8 parameters after 8 steps by 5e-3).
    return smoke_overrides(data, out, "kappa=2.0", "preset.train.steps=8", "preset.train.checkpoint_every=4",
                           "preset.train.adam_eps=1e-3", *extra)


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
    buffers = {k for k in a if "running_" in k or k.endswith("num_batches_tracked")}
    params = [k for k in a if a[k].is_floating_point() and k not in buffers]
    gap = max(float((a[k] - b[k]).abs().max()) for k in params)
    seed_gap = max(float((c[k] - b[k]).abs().max()) for k in params)
    # Tolerance: the runs differ only by float32 summation order (shard sums vs one sum): gradients agree
    # to ~1e-5 relative, so each update agrees to ~lr x 1e-5 and 8 steps to ~1e-7 (measured: 1.3e-6 at
    # most); 1e-5 leaves room. Another seed (other clips, other init) moves parameters by O(1).
    assert gap < 1e-5, f"DDP vs one process: max |diff| {gap:.3g} (another seed: {seed_gap:.3g})"
    assert seed_gap > 1e4 * gap
    # BatchNorm running statistics are means / variances over the 32 rows of a step's activations: the
    # ~1e-6 parameter differences of the 32 -> 64 layer before them add up to ~1e-5-1e-4 (measured 6e-5).
    for k in buffers:
        assert torch.allclose(a[k].double(), b[k].double(), rtol=1e-4, atol=1e-4), k
    # And the model files agree on what was trained.
    ma = torch.load(tmp_path / "ddp" / "model.pt", weights_only=True)
    assert ma["run_config"]["world_size"] == 2 and ma["data"]["env"] == "tworoom"
