"""Trainer: schedule shape, logit clipping in the loop, checkpoint/resume equality, clear failures."""

import math

import pytest
import torch
from tensordict import TensorDict

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.objectives import LambdaReg, LeWMLoss
from aniso_rl.training import Trainer, load_checkpoint, make_optimizer, warmup_cosine_factor, warmup_cosine_schedule


def _sampler(b=8):
    def sample():  # draws from the global RNG, whose state the trainer checkpoints
        return TensorDict({"pixels": torch.randn(b, 4, 3, 32, 32), "action": torch.randn(b, 4, 10)}, [b, 4])
    return sample


def _setup(tmp_path, total=6, kappa=2.0, name="ckpt.pt"):
    torch.manual_seed(0)
    model = LeWorldModel(world_model_config("smoke", dropout=0.1))
    loss = LeWMLoss(model, LambdaReg(32, kappa=kappa, num_directions=32))
    opt = make_optimizer(loss.model_parameters(), loss.target_parameters(), lr=3e-3)
    loss.attach(opt)
    sched = warmup_cosine_schedule(opt, total, warmup_fraction=0.3)
    return Trainer(loss, opt, _sampler(), total, scheduler=sched, checkpoint_path=tmp_path / name,
                   checkpoint_every=2, progress=False, config={"preset": "smoke"})


def test_warmup_cosine_shape():
    f = [warmup_cosine_factor(s, 100, 10) for s in range(100)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(f[10:], f[11:]))  # cosine decays monotonically
    assert f[55] == pytest.approx(0.5 * (1 + math.cos(math.pi * 45 / 90)))
    with pytest.raises(ValueError):
        warmup_cosine_factor(0, 0, 1)


def test_optimizer_groups_and_clipping_during_training(tmp_path):
    trainer = _setup(tmp_path, kappa=1.5)
    groups = {g["name"]: g for g in trainer.optimizer.param_groups}
    assert groups["model"]["weight_decay"] == 1e-3 and groups["target"]["weight_decay"] == 0.0
    target = trainer.loss_module.regularizer.target
    trainer.train()
    assert float(target.alpha.abs().max()) <= 0.5 * math.log(1.5) + 1e-7  # clamped to the float32 bound: <= 1e-8
    assert float(target.condition_number()) <= 1.5 + 1e-5  # exp(2 b) in float32: a few eps32 = 5e-7
    assert float(target.alpha.abs().max()) > 0  # the logits did train


def test_resume_gives_the_same_parameters_as_an_uninterrupted_run(tmp_path):
    full = _setup(tmp_path, name="full.pt")
    full.train()
    interrupted = _setup(tmp_path, name="part.pt")
    interrupted.train(stop_at=3)  # "killed" after step 3: the checkpoint at step 2... and 3 at exit
    resumed = _setup(tmp_path, name="part.pt")  # fresh objects, as after a restart
    torch.manual_seed(1234)  # a different RNG state: resume must restore the saved one
    assert resumed.maybe_resume() and resumed.step == 3
    resumed.train()
    a, b = full.loss_module.state_dict(), resumed.loss_module.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k  # resume = the same computation in the same process: bit-equal
    ckpt = load_checkpoint(tmp_path / "full.pt")  # weights_only=True
    assert ckpt["step"] == 6 and ckpt["config"] == {"preset": "smoke"}


def test_non_finite_loss_is_a_clear_error(tmp_path):
    trainer = _setup(tmp_path)
    trainer.sample = lambda: TensorDict(
        {"pixels": torch.full((8, 4, 3, 32, 32), float("inf")), "action": torch.randn(8, 4, 10)}, [8, 4]
    )
    with pytest.raises((FloatingPointError, ValueError)):
        trainer.train_step()


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_checkpoint(tmp_path / "nope.pt")
