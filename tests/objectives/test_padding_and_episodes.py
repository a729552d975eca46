"""Padding masks and episode boundaries of flat replay batches (TorchRL SliceSampler).

``pad_output=True`` rows (mask False) must not enter the statistic: each time slice has its own count
N_t of valid rows, and the value is the statistic of those rows alone, bit for bit. With ``slice_len``
a slice that spans episodes (``strict_length=False``) is refused.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SliceSampler

from aniso_rl.objectives import (LambdaReg, LambdaRegLoss, Quadrature, check_one_trajectory_per_slice,
                                 epps_pulley_statistic, lewm_quadrature, sample_directions)

D = 8
MASK = ("collector", "mask")


# ---- the functional: a per-sample mask, exactly ------------------------------------------------------
def _masked_slices(seed=0, t=3, n=40):
    gen = torch.Generator().manual_seed(seed)
    z = torch.randn(t, n, D, generator=gen)
    mask = torch.rand(t, n, generator=gen) > 0.3
    mask[1] = torch.arange(n) < 5  # unequal counts: slice 1 keeps 5 rows
    return z, mask


def test_masked_statistic_is_each_slice_of_its_valid_rows_bit_for_bit():
    z, mask = _masked_slices()
    counts = mask.sum(1).tolist()
    assert len(set(counts)) == 3 and counts[1] == 5
    a, q = sample_directions(D, 32, seed=0), lewm_quadrature()
    garbage = z.clone()
    garbage[~mask] = float("nan")
    stat = epps_pulley_statistic(garbage, a, q, mask=mask, reduction="none")
    for i in range(3):
        # slice i alone, without its padding: N_i sum_k w_k |ecf_i - cf|^2 over its N_i valid rows
        alone = epps_pulley_statistic(z[i][mask[i]], a, q, reduction="none")[0]
        assert torch.equal(stat[i], alone), i
    assert torch.equal(epps_pulley_statistic(garbage, a, q, mask=mask), stat.mean())
    # other padding values: the same bits
    other = z.clone()
    other[~mask] = 1e6
    assert torch.equal(epps_pulley_statistic(other, a, q, mask=mask, reduction="none"), stat)


def test_full_mask_is_bit_identical_to_no_mask():
    z, _ = _masked_slices()
    a, q = sample_directions(D, 32, seed=0), lewm_quadrature()
    full = torch.ones(z.shape[:2], dtype=torch.bool)
    assert torch.equal(epps_pulley_statistic(z, a, q, mask=full, reduction="none"),
                       epps_pulley_statistic(z, a, q, reduction="none"))
    assert torch.equal(epps_pulley_statistic(z[0], a, q, mask=full[0]), epps_pulley_statistic(z[0], a, q))


def test_mask_closed_form_point_mass_uses_the_valid_count():
    # A point mass at 0 among NaN padding: exactly N_t r_1(0) per slice, with N_t the valid count.
    q64 = lewm_quadrature(dtype=torch.float64)
    z = torch.zeros(2, 10, D, dtype=torch.float64)
    mask = torch.zeros(2, 10, dtype=torch.bool)
    mask[0, :7], mask[1, :3] = True, True
    z[~mask] = float("nan")
    per_sample = float((q64.weights * (1 - torch.exp(-0.5 * q64.knots**2)) ** 2).sum())
    stat = epps_pulley_statistic(z, sample_directions(D, 16, seed=0, dtype=torch.float64), q64, mask=mask,
                                 reduction="slice")
    # float64 sums of 7 and 3 ones: exact counts, 1e-15 relative
    torch.testing.assert_close(stat, torch.tensor([7 * per_sample, 3 * per_sample], dtype=torch.float64),
                               rtol=1e-12, atol=0)


def test_mask_errors():
    z, mask = _masked_slices()
    a, q = sample_directions(D, 16, seed=0), lewm_quadrature()
    few = mask.clone()
    few[2] = False
    few[2, 0] = True
    with pytest.raises(ValueError, match="N = 1 valid \\(mask\\) in slice 2"):
        epps_pulley_statistic(z, a, q, mask=few)
    with pytest.raises(TypeError, match="bool"):
        epps_pulley_statistic(z, a, q, mask=mask.float())
    with pytest.raises(ValueError, match="batch shape"):
        epps_pulley_statistic(z, a, q, mask=mask[:, :-1])


def test_masked_gradients_are_those_of_the_valid_rows_and_zero_on_padding():
    z, mask = _masked_slices()
    reg = LambdaReg(D, kappa=2.0, num_directions=32)
    with torch.no_grad():
        reg.target.alpha.copy_(torch.linspace(-0.3, 0.3, D))
    padded = z.clone()
    padded[~mask] = float("nan")
    padded.requires_grad_(True)
    reg(padded, step=0, mask=mask).backward()
    assert torch.isfinite(padded.grad).all() and torch.isfinite(reg.target.alpha.grad).all()
    assert torch.count_nonzero(padded.grad[~mask]) == 0
    g_alpha = reg.target.alpha.grad.clone()
    # the same objective written on the gathered rows: the same gradients (float sums in another order: 1e-6)
    reg.target.alpha.grad = None
    rows = [z[i][mask[i]].clone().requires_grad_(True) for i in range(3)]
    v = reg.target.variances()
    q = Quadrature(reg.knots, reg.weights, reg.spacing)
    a = reg.directions(D, 0)
    stats = torch.cat([epps_pulley_statistic(r * v.rsqrt(), a, q, reduction="none") for r in rows])
    stats.mean().backward()
    torch.testing.assert_close(reg.target.alpha.grad, g_alpha, rtol=1e-5, atol=1e-7)
    for i in range(3):
        torch.testing.assert_close(padded.grad[i][mask[i]], rows[i].grad, rtol=1e-5, atol=1e-7)


# ---- the loss: SliceSampler(pad_output=True) ---------------------------------------------------------
def _episodes(lengths, seed=0):
    ep = torch.cat([torch.full((n,), i) for i, n in enumerate(lengths)])
    step = torch.cat([torch.arange(n) for n in lengths])
    z = torch.randn(len(ep), D, generator=torch.Generator().manual_seed(seed))
    return TensorDict({"episode": ep, "step": step, "embedding": z}, [len(ep)])


def _sample(data, batch=64, **sampler_kwargs):
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(data.shape[0]), batch_size=batch,
                                sampler=SliceSampler(slice_len=4, traj_key="episode", **sampler_kwargs))
    rb.extend(data)
    torch.manual_seed(0)
    return rb.sample()


def _padded_batch():
    batch = _sample(_episodes([3, 10, 2, 8, 3, 12, 2, 9, 5, 11]), strict_length=False, pad_output=True)
    mask = batch[MASK]
    assert batch.batch_size == (64,) and mask.shape == (64,)  # 16 slices of 4, flat
    assert 0 < int((~mask).sum()) and (mask.reshape(16, 4).sum(0) >= 2).all()  # padding, >= 2 valid per step
    return batch


def _loss(**kwargs):
    loss = LambdaRegLoss(D, kappa=2.0, coeff=0.5, num_directions=32, slice_len=4, **kwargs)
    with torch.no_grad():
        loss.target.alpha.copy_(torch.linspace(-0.3, 0.3, D))
    return loss.eval()  # eval: the step buffer stays at 0, every call draws the same directions


def test_padded_rows_with_garbage_give_the_loss_of_the_unpadded_slices_exactly():
    batch = _padded_batch()
    loss = _loss()
    mask = batch[MASK].reshape(16, 4)
    z = batch["embedding"].reshape(16, 4, D)
    # the unpadded batch: time slice t holds the valid rows of step t of each slice, N_t of them
    reg = loss.regularizer
    v, a = reg.target.variances(), reg.directions(D, 0)
    q = Quadrature(reg.knots, reg.weights, reg.spacing)
    stats = torch.cat([epps_pulley_statistic(z[:, t][mask[:, t]] * v.rsqrt(), a, q, reduction="none")
                       for t in range(4)])
    expected = loss.coeff * stats.mean()
    sampled = loss(batch)  # the sampler's padding: repeats of each short slice's last step
    assert torch.equal(sampled["loss_lambdareg"], expected)
    for value in (float("nan"), float("inf"), 1e6):
        garbage = batch.clone()
        garbage["embedding"][~batch[MASK]] = value
        out = loss(garbage)
        assert torch.equal(out["loss_lambdareg"], expected), value
        assert torch.equal(out["lambdareg_statistic"], sampled["lambdareg_statistic"])


def test_a_full_mask_gives_the_unmasked_loss_bit_for_bit():
    batch = _sample(_episodes([20] * 6))  # strict slices: no padding
    loss = _loss()
    plain = loss(batch)["loss_lambdareg"]
    batch[MASK] = torch.ones(64, dtype=torch.bool)
    assert torch.equal(loss(batch)["loss_lambdareg"], plain)
    batch[MASK] = torch.ones(64, 1, dtype=torch.bool)  # TorchRL masks may carry a trailing singleton
    assert torch.equal(loss(batch)["loss_lambdareg"], plain)


def test_loss_mask_key_follows_torchrl():
    batch = _padded_batch()
    batch["embedding"][~batch[MASK]] = float("nan")
    loss = _loss()
    assert loss.loss_mask_key == MASK  # the sampler's padding mask (not "auto"'s "shifted_valid")
    reference = loss(batch)["loss_lambdareg"]
    loss.loss_mask_key = None  # no masking: the padding enters, and its NaN is refused
    with pytest.raises(ValueError, match="NaN"):
        loss(batch)
    renamed = batch.clone()
    renamed["valid"] = renamed.pop(MASK)
    loss.loss_mask_key = "valid"
    assert torch.equal(loss(renamed)["loss_lambdareg"], reference)
    loss.loss_mask_key = "auto"  # ("collector", "mask") and "shifted_valid", ANDed where present
    assert torch.equal(loss(batch)["loss_lambdareg"], reference)
    bad = batch.clone()
    bad[MASK] = batch[MASK].float()
    with pytest.raises(TypeError, match="must be bool"):
        loss(bad)
    # a [B, T] batch (time_dim=-2, no slice_len) with its [B, T] mask: the same slices
    shaped = LambdaRegLoss(D, kappa=2.0, coeff=0.5, num_directions=32).eval()
    shaped.load_state_dict(_loss().state_dict())
    assert torch.equal(shaped(batch.reshape(16, 4))["loss_lambdareg"], reference)
    with pytest.raises(ValueError, match="batch shape"):
        wrong = batch.reshape(16, 4)
        wrong[MASK] = torch.ones(16, 4, 2, dtype=torch.bool)
        shaped(wrong)


# ---- episodes: slice_len must not join slices across them ---------------------------------------------
def test_slices_across_episodes_are_refused_on_a_real_slice_sampler_batch():
    # every episode is 3 steps long: strict_length=False returns slices of 3, which slice_len=4 would join
    batch = _sample(_episodes([3] * 12), batch=16, strict_length=False)
    assert batch.batch_size == (12,)  # 4 slices of 3
    with pytest.raises(ValueError, match=r"slice \d \(rows \d+-\d+ of the flat batch\) spans trajectories "
                                         r"\[\d+, \d+, \d+, \d+\] \(key 'episode'\)"):
        _loss()(batch)
    # the same rows without their ids: nothing to check
    assert torch.isfinite(_loss()(batch.exclude("episode"))["loss_lambdareg"])
    # padded slices stay within their episode (the padding repeats the last step): accepted
    assert torch.isfinite(_loss()(_padded_batch())["loss_lambdareg"])
    # strict slices (the sampler's default): accepted
    assert torch.isfinite(_loss()(_sample(_episodes([20] * 6)))["loss_lambdareg"])


def test_the_trajectory_key_is_configurable_and_the_message_names_the_slice():
    z = torch.randn(16, D)
    ids = torch.tensor([1, 1, 1, 1, 6, 6, 6, 7, 2, 2, 2, 2, 3, 3, 3, 3])  # the report's slice: [6, 6, 6, 7]
    loss = _loss()
    loss.set_keys(trajectory=("collector", "traj_ids"))
    td = TensorDict({"embedding": z, "collector": {"traj_ids": ids}, "episode": torch.zeros(16)}, [16])
    with pytest.raises(ValueError, match=r"slice 1 \(rows 4-7 of the flat batch\) spans trajectories "
                                         r"\[6, 6, 6, 7\] \(key \('collector', 'traj_ids'\)\)"):
        loss(td)
    # masked rows are not compared: the 7 is padding
    valid = torch.ones(16, dtype=torch.bool)
    valid[7] = False
    td[MASK] = valid
    assert torch.isfinite(loss(td)["loss_lambdareg"])
    check_one_trajectory_per_slice(ids[:, None], 4, valid)  # [B * T, 1] ids
    with pytest.raises(ValueError, match="must be \\[B \\* T\\]"):
        check_one_trajectory_per_slice(ids[:6], 4)
