"""The open-loop prediction term (LeWMLoss open_loop_steps): what a plan computes, trained; off, LeWM exactly."""

import pytest
import torch
from tensordict import TensorDict

from aniso_rl import keys
from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.objectives import LeWMLoss, SIGReg, open_loop_loss


@pytest.fixture
def model():
    torch.manual_seed(0)
    return LeWorldModel(world_model_config("smoke", action_dim=2))


def _clip(t=6, b=8, seed=1):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({"pixels": torch.randn(b, t, 3, 32, 32, generator=g),
                       "action": torch.randn(b, t, 2, generator=g)}, [b, t])


def test_open_loop_loss_is_the_plans_rollout_against_the_next_latents(model):
    model.eval()
    z, a = torch.randn(4, 6, model.latent_dim), torch.randn(4, 6, 2)
    a[:, 4] = float("nan")  # an unused last block reads as 0, as in teacher forcing
    expected = ((model.rollout(z[:, :1], torch.nan_to_num(a[:, :5])) - z[:, 1:6]) ** 2).mean()
    torch.testing.assert_close(open_loop_loss(model, z, a, 5), expected)
    # the first step of the rollout is the teacher-forced prediction from one real frame
    first = model.rollout(z[:, :1], torch.nan_to_num(a[:, :1]))
    assert open_loop_loss(model, z, a, 1, reduction="none").shape == (4, 1, model.latent_dim)
    torch.testing.assert_close(open_loop_loss(model, z, a, 1), ((first - z[:, 1:2]) ** 2).mean())


def test_open_loop_loss_refuses_short_clips_and_bad_steps(model):
    z, a = torch.randn(2, 4, model.latent_dim), torch.randn(2, 4, 2)
    with pytest.raises(ValueError, match="at least 6 frames"):
        open_loop_loss(model, z, a, 5)
    with pytest.raises(ValueError, match="steps"):
        open_loop_loss(model, z, a, 0)
    with pytest.raises(ValueError, match="same B, T"):
        open_loop_loss(model, z, a[:, :3], 2)


def test_off_the_loss_is_lewms_bit_for_bit(model):
    td = _clip(t=4)
    torch.manual_seed(3)
    base = LeWMLoss(model, SIGReg(num_directions=64))(td)
    torch.manual_seed(3)
    off = LeWMLoss(model, SIGReg(num_directions=64), open_loop_steps=0, open_loop_coeff=7.0)(td)
    assert set(off.keys()) == set(base.keys()) and keys.LOSS_OPEN_LOOP not in off.keys()
    for k in base.keys():
        torch.testing.assert_close(off[k], base[k], rtol=0, atol=0)


def test_on_it_adds_the_rollout_term_and_keeps_lewms_window_for_the_others(model):
    model.eval()  # BatchNorm on running statistics: the 4-frame terms do not depend on the other frames
    td = _clip(t=6)
    on = LeWMLoss(model, SIGReg(num_directions=64), open_loop_steps=5, open_loop_coeff=0.5)
    assert keys.LOSS_OPEN_LOOP in on.out_keys
    out = on(td)
    lewm = LeWMLoss(model, SIGReg(num_directions=64))(td[:, :4])
    for k in (keys.LOSS_PREDICTION, keys.LOSS_LAMBDAREG):
        torch.testing.assert_close(out[k], lewm[k])
    z = model.encoder(td.clone())["embedding"]
    torch.testing.assert_close(out[keys.LOSS_OPEN_LOOP], 0.5 * open_loop_loss(model, z, td["action"], 5))


def test_the_rollout_term_trains_encoder_action_encoder_and_predictor(model):
    # AdaLN-zero: at initialisation the action tokens' modulation is 0, so no term reaches the action
    # encoder; any trained model has moved off it
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.02 * torch.randn_like(p))
    loss = LeWMLoss(model, SIGReg(num_directions=64), open_loop_steps=5)
    loss(_clip(t=6))[keys.LOSS_OPEN_LOOP].backward()
    for name in ("encoder", "action_encoder", "predictor"):
        grads = [p.grad for p in getattr(model, name).parameters() if p.requires_grad]
        assert any(g is not None and g.abs().sum() > 0 for g in grads), name


def test_bad_settings_are_refused(model):
    with pytest.raises(ValueError, match="open_loop_steps"):
        LeWMLoss(model, open_loop_steps=-1)
    with pytest.raises(ValueError, match="reduction='mean'"):
        LeWMLoss(model, open_loop_steps=3, reduction="none")
    with pytest.raises(ValueError, match="open_loop_coeff"):
        LeWMLoss(model, open_loop_steps=3, open_loop_coeff=-1.0)
    with pytest.raises(ValueError, match="at least 6 frames"):
        LeWMLoss(model, SIGReg(num_directions=64), open_loop_steps=5)(_clip(t=4))


def test_the_stop_gradient_keeps_the_value_and_cuts_the_targets_gradient(model):
    model.eval()
    z0 = torch.randn(4, 6, model.latent_dim)
    a = torch.randn(4, 6, 2)
    grads = {}
    for stop in (False, True):
        z = z0.clone().requires_grad_(True)
        value = open_loop_loss(model, z, a, 5, stop_gradient_targets=stop)
        value.backward()
        grads[stop] = (value.detach(), z.grad)
    torch.testing.assert_close(grads[True][0], grads[False][0], rtol=0, atol=0)
    start, targets = (grads[True][1][:, 0], grads[True][1][:, 1:])
    assert start.abs().sum() > 0 and targets.abs().sum() == 0  # only through the rollout's start
    assert grads[False][1][:, 1:].abs().sum() > 0
    # through LeWMLoss: the same value, the option recorded
    td = _clip(t=6)
    on = LeWMLoss(model, SIGReg(num_directions=64), open_loop_steps=5, open_loop_stop_gradient=True)
    off = LeWMLoss(model, SIGReg(num_directions=64), open_loop_steps=5)
    torch.testing.assert_close(on(td)[keys.LOSS_OPEN_LOOP], off(td)[keys.LOSS_OPEN_LOOP])
    with pytest.raises(TypeError, match="open_loop_stop_gradient must be a bool"):
        LeWMLoss(model, SIGReg(num_directions=64), open_loop_steps=5, open_loop_stop_gradient="yes")
