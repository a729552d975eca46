"""teacher_forced_loss: LeWMLoss's prediction term in eval mode, averaged over batches; mode restored."""

import pytest
import torch
from tensordict import TensorDict

from aniso_rl.eval import teacher_forced_loss
from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.objectives import LeWMLoss


def _batches(n, seed=0, size=32, action_dim=2):
    g = torch.Generator().manual_seed(seed)
    out = [TensorDict({"pixels": torch.randn(6, 4, 3, size, size, generator=g),
                       "action": torch.randn(6, 4, action_dim, generator=g)}, [6, 4]) for _ in range(n)]
    out[0]["action"][:, -1] = float("nan")  # an episode's last row: its (unused) action is NaN
    return out


@pytest.fixture
def model():
    torch.manual_seed(0)
    m = LeWorldModel(world_model_config("smoke", action_dim=2))
    for _ in range(2):  # BatchNorm running statistics away from their init, dropout active in train mode
        m.encode(torch.randn(16, 3, 32, 32))
    return m


def test_equals_the_losss_prediction_term_in_eval_mode(model):
    batches = _batches(3)
    it = iter(batches)
    value = teacher_forced_loss(model, lambda: next(it), num_batches=3)
    loss = LeWMLoss(model, None)
    model.eval()
    with torch.no_grad():
        expected = sum(float(loss(b)["loss_prediction"]) for b in batches) / 3
    assert value == expected  # one implementation: the same numbers, not only close ones
    assert torch.isfinite(torch.tensor(value))


def test_the_shared_term_is_the_losss_under_renamed_keys(model):
    from aniso_rl.objectives import prediction_loss

    batch = _batches(1)[0]
    loss = LeWMLoss(model, None, reduction="none")
    loss.set_keys(pixels="obs", embedding="z")
    renamed = TensorDict({"obs": batch["pixels"], "action": batch["action"]}, [6, 4])
    model.eval()
    with torch.no_grad():
        expected = loss(renamed)["loss_prediction"]
        value, td = prediction_loss(model, batch["pixels"], batch["action"], reduction="none")
    assert torch.equal(value, expected) and value.shape == (6, 3, 32)
    assert "z" in td.keys() and "action" in batch.keys() and torch.isnan(batch["action"][:, -1]).all()


def test_restores_the_mode_and_is_deterministic(model):
    batches = _batches(1)
    model.train()
    a = teacher_forced_loss(model, lambda: batches[0], num_batches=1)
    b = teacher_forced_loss(model, lambda: batches[0], num_batches=1)
    assert model.training and a == b  # eval mode: no dropout, no BatchNorm update
    model.eval()
    teacher_forced_loss(model, lambda: batches[0], num_batches=1)
    assert not model.training


def test_bad_input_and_long_clips(model):
    batch = _batches(1)[0]
    with pytest.raises(ValueError, match="num_batches"):
        teacher_forced_loss(model, lambda: batch, num_batches=0)
    with pytest.raises(ValueError, match="same B, T"):
        teacher_forced_loss(model, lambda: {"pixels": batch["pixels"], "action": torch.randn(6, 3)}, num_batches=1)
    # a longer clip (a run with the open-loop term) is scored on LeWM's window: its first history + 1 frames
    long = TensorDict({"pixels": torch.randn(2, 6, 3, 32, 32), "action": torch.randn(2, 6, 2)}, [2, 6])
    window = long[:, :model.history + 1]
    assert teacher_forced_loss(model, lambda: long, num_batches=1) == teacher_forced_loss(model, lambda: window,
                                                                                          num_batches=1)
