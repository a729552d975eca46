"""LeWM's warmup + cosine schedule is torch's SequentialLR(LinearLR, CosineAnnealingLR) with today's rates."""

from __future__ import annotations

import io
import math

import pytest
import torch

from aniso_rl.training import (
    make_optimizer,
    warmup_cosine_factor,
    warmup_cosine_schedule,
)
from aniso_rl.training.optim import WarmupCosineLR

LR = 5e-5  # LeWM's


def _optimizer(lr=LR, target_lr=None):
    model, target = torch.nn.Linear(2, 2), torch.nn.Parameter(torch.zeros(3))
    opt = make_optimizer(model.parameters(), [target], lr=lr)
    if target_lr is not None:
        opt.param_groups[1]["lr"] = target_lr
    return opt


def _rates(opt, sched, steps):
    out = []
    for _ in range(steps):
        out.append([g["lr"] for g in opt.param_groups])
        opt.step()
        sched.step()
    out.append([g["lr"] for g in opt.param_groups])  # after the last step (the trainer's final state)
    return torch.tensor(out, dtype=torch.float64)


def _reference(total, warmup_fraction, steps=None, lr=LR):
    w = max(1, int(round(warmup_fraction * total)))
    return torch.tensor([lr * warmup_cosine_factor(s, total, w) for s in range((steps or total) + 1)], dtype=torch.float64)


@pytest.mark.parametrize("total,warmup_fraction", [(100, 0.3), (6, 0.01), (1000, 0.01), (20_000, 0.01), (10, 1.0),
                                                   (10, 0.0), (1, 0.01), (2, 0.5)])
def test_same_rates_step_by_step_as_the_factor_function(total, warmup_fraction):
    opt = _optimizer()
    sched = warmup_cosine_schedule(opt, total, warmup_fraction)
    assert isinstance(sched, torch.optim.lr_scheduler.SequentialLR)
    got = _rates(opt, sched, total)
    ref = _reference(total, warmup_fraction)
    for group in range(2):  # model and target groups follow the same schedule
        # CosineAnnealingLR is recursive: 2e-13 relative at 1k steps, 1e-9 at 200k (in the last
        # steps, where the rate is ~0); absolute: < 1e-18 at lr 5e-5
        torch.testing.assert_close(got[:, group], ref, rtol=1e-9, atol=1e-18)
    if total > max(1, round(warmup_fraction * total)):
        assert got[-1, 0] == pytest.approx(0.0, abs=1e-18)  # the cosine ends at 0


def test_resume_from_a_state_dict_continues_bit_for_bit():
    total, cut = 300, 120
    opt_a = _optimizer()
    sched_a = warmup_cosine_schedule(opt_a, total, 0.1)
    uninterrupted = _rates(opt_a, sched_a, total)

    opt_b = _optimizer()
    sched_b = warmup_cosine_schedule(opt_b, total, 0.1)
    _rates(opt_b, sched_b, cut)
    buf = io.BytesIO()
    torch.save({"opt": opt_b.state_dict(), "sched": sched_b.state_dict()}, buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)  # the trainer's checkpoints are weights_only
    opt_c = _optimizer()
    sched_c = warmup_cosine_schedule(opt_c, total, 0.1)
    opt_c.load_state_dict(state["opt"])
    sched_c.load_state_dict(state["sched"])
    resumed = _rates(opt_c, sched_c, total - cut)
    assert torch.equal(resumed, uninterrupted[cut:])


@pytest.mark.parametrize("cut", [3, 10, 11, 250])  # in the warmup, at its end, just after, in the cosine
def test_resumes_a_checkpoint_of_the_former_lambdalr(cut):
    """Checkpoints written before the switch hold a LambdaLR state; they resume onto the same rates."""
    total, frac = 300, 10 / 300
    w = max(1, int(round(frac * total)))
    opt_old = _optimizer()
    old = torch.optim.lr_scheduler.LambdaLR(opt_old, lambda s: warmup_cosine_factor(s, total, w))
    _rates(opt_old, old, cut)
    state = {"opt": opt_old.state_dict(), "sched": old.state_dict()}
    assert "lr_lambdas" in state["sched"]

    opt = _optimizer()
    sched = warmup_cosine_schedule(opt, total, frac)
    opt.load_state_dict(state["opt"])
    sched.load_state_dict(state["sched"])
    assert sched.last_epoch == cut
    resumed = _rates(opt, sched, total - cut)
    torch.testing.assert_close(resumed[:, 0], _reference(total, frac)[cut:], rtol=1e-9, atol=1e-18)


def test_min_factor_and_its_limits():
    opt = _optimizer()
    sched = warmup_cosine_schedule(opt, 50, 0.1, min_factor=0.1)
    got = _rates(opt, sched, 50)
    ref = torch.tensor([LR * warmup_cosine_factor(s, 50, 5, 0.1) for s in range(51)], dtype=torch.float64)
    torch.testing.assert_close(got[:, 0], ref, rtol=1e-9, atol=1e-18)
    # CosineAnnealingLR's eta_min is one absolute rate: a per-group fraction cannot be expressed
    with pytest.raises(ValueError, match="one learning rate"):
        warmup_cosine_schedule(_optimizer(target_lr=1e-3), 50, 0.1, min_factor=0.1)
    with pytest.raises(ValueError, match="total_steps"):
        WarmupCosineLR(_optimizer(), 0, 1)
    assert math.isclose(warmup_cosine_factor(0, 10, 1), 1.0)
