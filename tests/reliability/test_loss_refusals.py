"""The loss refuses a lambda that rewards collapse when it is assigned (not only at construction), and names
the learned target when its logits are the NaN, not the embeddings."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.objectives import LambdaRegLoss, LeWMLoss


@pytest.mark.parametrize("value", [-1, -0.01, float("nan"), float("inf"), "0.1", True])
def test_assigning_a_bad_coeff_is_refused_and_keeps_the_old_one(value):
    loss = LambdaRegLoss(dim=8, num_directions=16, coeff=0.09)
    with pytest.raises((ValueError, TypeError), match="coeff"):
        loss.coeff = value
    assert float(loss.coeff) == pytest.approx(0.09)
    for lewm in (LeWMLoss(LeWorldModel(world_model_config("smoke"))),
                 LeWMLoss(LeWorldModel(world_model_config("smoke")), regularizer=None)):
        with pytest.raises((ValueError, TypeError), match="coeff"):
            lewm.coeff = value
        assert float(lewm.coeff) == pytest.approx(0.09)


def test_a_valid_coeff_assignment_still_schedules_in_place():
    loss = LambdaRegLoss(dim=8, num_directions=16)
    buffer = loss.coeff
    loss.coeff = 0.05
    assert loss.coeff is buffer and float(buffer) == pytest.approx(0.05)
    loss.coeff = torch.tensor(0.5)
    assert float(loss.coeff) == pytest.approx(0.5)


def test_nan_target_logits_are_named_not_blamed_on_the_embeddings():
    loss = LambdaRegLoss(dim=8, kappa=2.0, num_directions=16)
    with torch.no_grad():
        loss.target.alpha[3] = float("nan")
    td = TensorDict({"embedding": torch.randn(16, 4, 8)}, [16, 4])
    with pytest.raises(ValueError, match=r"target's logits \(target.alpha\) hold NaN"):
        loss(td)
