"""A state_dict records what defines its regulariser (kappa, num_directions, D, quadrature): loading it into
another regulariser raises, with or without ``strict``; matching and older state dicts load."""

from __future__ import annotations

import io

import pytest
import torch

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.objectives import LambdaReg, LambdaRegLoss, LeWMLoss, SIGReg


def _trained(**kwargs):
    loss = LambdaRegLoss(16, **{"kappa": 2.0, "num_directions": 64, **kwargs})
    with torch.no_grad():
        loss.target.alpha.copy_(torch.linspace(-0.3, 0.3, 16))
        loss.regularizer.step.fill_(7)
    return loss


def test_the_entries_are_tensors_that_survive_a_weights_only_round_trip():
    state = _trained().state_dict()
    assert state["regularizer.num_directions"].dtype == torch.int64 and int(state["regularizer.num_directions"]) == 64
    assert state["regularizer.target.kappa"].dtype == torch.float64 and float(state["regularizer.target.kappa"]) == 2.0
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    loaded = torch.load(buf, weights_only=True)
    fresh = LambdaRegLoss(16, kappa=2.0, num_directions=64)
    fresh.load_state_dict(loaded)  # strict: nothing missing, nothing unexpected
    assert torch.equal(fresh.target.alpha, _trained().target.alpha) and fresh.regularizer.host_step() == 7


@pytest.mark.parametrize("strict", [True, False])
@pytest.mark.parametrize("other, message", [
    (dict(kappa=4.0), r"target\.kappa: the state_dict's target has kappa = 2, this one kappa = 4"),
    (dict(num_directions=128), r"num_directions: the state_dict's regulariser has num_directions = 64, this one 128"),
    (dict(num_knots=9), r"knots: the state_dict's regulariser has 17 knots on \[0, 3\], this one 9 on \[0, 3\]"),
])
def test_lambdareg_loss_refuses_another_regulariser(other, message, strict):
    state = _trained().state_dict()
    fresh = LambdaRegLoss(16, **{"kappa": 2.0, "num_directions": 64, **other})
    knots = fresh.regularizer.knots.clone()
    with pytest.raises(RuntimeError, match=message) as err:
        fresh.load_state_dict(state, strict=strict)
    assert "size mismatch" not in str(err.value) and "Missing" not in str(err.value)  # said once, clearly
    assert torch.equal(fresh.regularizer.knots, knots)  # the quadrature is not overwritten


def test_another_t_max_or_dim_is_refused():
    state = _trained().state_dict()
    wider = LambdaReg(16, kappa=2.0, num_directions=64, t_max=4.0)
    with pytest.raises(RuntimeError, match=r"17 knots on \[0, 3\], this one 17 on \[0, 4\]"):
        LambdaRegLoss.from_regularizer(wider).load_state_dict(state)
    with pytest.raises(RuntimeError, match="size mismatch for regularizer.target.alpha"):
        LambdaRegLoss(32, kappa=2.0, num_directions=64).load_state_dict(state)


def test_state_dicts_without_the_entries_still_load_and_are_still_checked_for_the_quadrature():
    state = _trained().state_dict()
    older = {k: v for k, v in state.items() if not k.endswith(("num_directions", "target.kappa"))}
    fresh = LambdaRegLoss(16, kappa=2.0, num_directions=64)
    fresh.load_state_dict(older)  # strict
    assert torch.equal(fresh.target.alpha, _trained().target.alpha)
    with pytest.raises(RuntimeError, match="9 on"):
        LambdaRegLoss(16, kappa=2.0, num_directions=64, num_knots=9).load_state_dict(older)
    # a float64 copy of the loss reads the float32 state (the same values in its dtype)
    LambdaRegLoss(16, kappa=2.0, num_directions=64).double().load_state_dict(state)


def _lewm(regularizer):
    torch.manual_seed(0)
    return LeWMLoss(LeWorldModel(world_model_config("smoke")), regularizer)


def test_lewm_loss_refuses_another_kappa_or_num_directions():
    state = _lewm(LambdaReg(32, kappa=2.0, num_directions=64)).state_dict()
    assert float(state["lambdareg.regularizer.target.kappa"]) == 2.0
    with pytest.raises(RuntimeError, match=r"lambdareg\.regularizer\.target\.kappa: .* kappa = 2, this one kappa = 4"):
        _lewm(LambdaReg(32, kappa=4.0, num_directions=64)).load_state_dict(state)
    _lewm(LambdaReg(32, kappa=2.0, num_directions=64)).load_state_dict(state)  # the same regulariser: loads
    sig = _lewm(SIGReg()).state_dict()  # LeWM's 1024 directions
    with pytest.raises(RuntimeError, match="num_directions = 1024, this one 128"):
        _lewm(SIGReg(num_directions=128)).load_state_dict(sig)
    # the former layout (regularizer.* on the loss) is renamed first, then checked the same way
    former = {("coeff" if k == "lambdareg.coeff" else k.removeprefix("lambdareg.")): v for k, v in state.items()}
    assert "regularizer.target.kappa" in former
    with pytest.raises(RuntimeError, match="kappa = 2, this one kappa = 4"):
        _lewm(LambdaReg(32, kappa=4.0, num_directions=64)).load_state_dict(former)
    _lewm(LambdaReg(32, kappa=2.0, num_directions=64)).load_state_dict(former)
