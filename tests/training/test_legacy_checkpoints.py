"""Checkpoints of the former LeWMLoss layout (``coeff`` and ``regularizer.*`` on the loss itself, before the
regulariser moved into a composed LambdaRegLoss) load, resume bit for bit, and give their target spectrum."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from aniso_rl.eval import target_spectrum
from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.objectives import LambdaReg, LeWMLoss, SIGReg
from aniso_rl.training import (
    Trainer,
    load_checkpoint,
    load_world_model,
    make_optimizer,
    save_checkpoint,
    save_world_model,
    warmup_cosine_schedule,
)

# What the former LeWMLoss.state_dict() held besides world_model.* (read from that code).
OLD_KEYS = {
    "lambdareg": {"coeff", "regularizer.knots", "regularizer.weights", "regularizer.step", "regularizer.target.alpha"},
    "sigreg": {"coeff", "regularizer.knots", "regularizer.weights", "regularizer.step"},
    None: {"coeff"},
}


def _regularizer(kind):
    return {"lambdareg": lambda: LambdaReg(32, kappa=2.0, num_directions=32), "sigreg": lambda: SIGReg(num_directions=32),
            None: lambda: None}[kind]()


def _old_layout(loss: LeWMLoss) -> dict[str, torch.Tensor]:
    """The state_dict the former LeWMLoss wrote for ``loss``'s values, built entry by entry."""
    state = dict(loss.world_model.state_dict(prefix="world_model."))
    state["coeff"] = loss.coeff.detach().clone()
    reg = loss.regularizer
    if reg is not None:
        state["regularizer.knots"], state["regularizer.weights"] = reg.knots.clone(), reg.weights.clone()
        state["regularizer.step"] = reg.step.clone()
        if isinstance(reg, LambdaReg):
            state["regularizer.target.alpha"] = reg.target.alpha.detach().clone()
    return state


def _to_old_names(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A saved state_dict renamed to the former layout (for checkpoint files written by the trainer)."""
    out = {}
    for key, value in state.items():
        if key.endswith(("regularizer.num_directions", "target.kappa")):
            continue  # what defines the regulariser: entries the former layout did not write
        if key == "lambdareg.coeff":
            key = "coeff"
        elif key.startswith("lambdareg.regularizer."):
            key = key[len("lambdareg."):]
        out[key] = value
    return out


@pytest.mark.parametrize("kind", ["lambdareg", "sigreg", None])
def test_a_state_dict_of_the_former_layout_loads(kind):
    torch.manual_seed(0)
    trained = LeWMLoss(LeWorldModel(world_model_config("smoke")), _regularizer(kind), coeff=0.2)
    with torch.no_grad():  # values that differ from a fresh loss's, so that loading is visible
        for p in trained.parameters():
            p.add_(torch.randn_like(p) * 0.01)
        if trained.regularizer is not None:
            trained.regularizer.step.fill_(7)
    old = _old_layout(trained)
    assert {k for k in old if not k.startswith("world_model.")} == OLD_KEYS[kind]
    # the new layout of the ablation has no coeff entry (it weighs nothing without a regulariser)
    assert _to_old_names(trained.state_dict()).keys() == old.keys() - ({"coeff"} if kind is None else set())

    fresh = LeWMLoss(LeWorldModel(world_model_config("smoke")), _regularizer(kind), coeff=0.09)
    fresh.load_state_dict(old)  # strict: nothing missing, nothing unexpected
    new, loaded = trained.state_dict(), fresh.state_dict()
    assert new.keys() == loaded.keys()
    assert all(torch.equal(new[k], loaded[k]) for k in new)
    assert float(fresh.coeff) == pytest.approx(0.2)
    if kind is not None:
        assert fresh.regularizer.host_step() == 7  # the directions continue where the run stopped
    fresh.load_state_dict(trained.state_dict())  # and the new layout, of course


def _sampler(b=8):
    def sample():  # draws from the global RNG, whose state the trainer checkpoints
        return TensorDict({"pixels": torch.randn(b, 4, 3, 32, 32), "action": torch.randn(b, 4, 10)}, [b, 4])
    return sample


def _trainer(path, kind, total=6):
    torch.manual_seed(0)
    loss = LeWMLoss(LeWorldModel(world_model_config("smoke", dropout=0.1)), _regularizer(kind))
    opt = make_optimizer(loss.model_parameters(), loss.target_parameters(), lr=3e-3)
    loss.attach(opt)
    sched = warmup_cosine_schedule(opt, total, warmup_fraction=0.3)
    return Trainer(loss, opt, _sampler(), total, scheduler=sched, checkpoint_path=path, checkpoint_every=2,
                   progress=False)


@pytest.mark.parametrize("kind", ["lambdareg", "sigreg"])
def test_a_trainer_checkpoint_of_the_former_layout_resumes_bit_for_bit(tmp_path, kind):
    full = _trainer(tmp_path / "full.pt", kind)
    full.train()
    part = _trainer(tmp_path / "part.pt", kind)
    part.train(stop_at=3)
    # The checkpoint as the former code wrote it: the same payload with the loss's old key names.
    ckpt = load_checkpoint(tmp_path / "part.pt")
    ckpt["loss_module"] = _to_old_names(ckpt["loss_module"])
    assert {k for k in ckpt["loss_module"] if not k.startswith("world_model.")} == OLD_KEYS[kind]
    save_checkpoint(ckpt, tmp_path / "part.pt")

    resumed = _trainer(tmp_path / "part.pt", kind)
    torch.manual_seed(1234)  # resume must restore the saved RNG state
    assert resumed.maybe_resume() and resumed.step == 3
    resumed.train()
    a, b = full.loss_module.state_dict(), resumed.loss_module.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    if kind == "lambdareg":
        cond = float(resumed.loss_module.regularizer.target.condition_number().detach())
        assert cond <= 2.0 * (1 + 1e-5)  # still attached after the resume


def test_target_spectrum_reads_both_layouts(tmp_path):
    trainer = _trainer(tmp_path / "ckpt.pt", "lambdareg", total=2)
    trainer.train()
    new = load_checkpoint(tmp_path / "ckpt.pt")
    assert "lambdareg.regularizer.target.alpha" in new["loss_module"]
    old = {**new, "loss_module": _to_old_names(new["loss_module"])}
    assert "regularizer.target.alpha" in old["loss_module"]
    save_checkpoint(old, tmp_path / "old.pt")
    expected = trainer.loss_module.regularizer.target.variances().detach().double().sort(descending=True).values
    for source in (tmp_path / "ckpt.pt", tmp_path / "old.pt", new, old, new["loss_module"], old["loss_module"]):
        spec = target_spectrum(source)
        # the same float64 softmax of the same logits as the float32 module: 1e-7 relative
        torch.testing.assert_close(torch.from_numpy(spec.variances), expected, rtol=1e-6, atol=0)
        assert spec.condition_number <= 2.0 * (1 + 1e-5)
    assert target_spectrum(tmp_path / "old.pt").step == target_spectrum(tmp_path / "ckpt.pt").step == 2


def test_the_world_model_layout_and_model_pt_do_not_depend_on_the_loss(tmp_path):
    torch.manual_seed(0)
    model = LeWorldModel(world_model_config("smoke"))
    before = list(model.state_dict())
    # model.pt files hold the three TensorDictModules' weights under these names
    assert {k.split(".")[0] + "." + k.split(".")[1] for k in before} == {
        "encoder.module", "action_encoder.module", "predictor.module"}
    loss = LeWMLoss(model, LambdaReg(32, kappa=2.0, num_directions=16))
    loss.set_keys(pixels="rgb", embedding="z")  # renames keys of the modules, not their weights
    assert list(model.state_dict()) == before
    assert [k[len("world_model."):] for k in loss.state_dict() if k.startswith("world_model.")] == before
    path = save_world_model(tmp_path / "model.pt", model, action_mean=torch.zeros(2), action_std=torch.ones(2),
                            env="tworoom", env_id=None, resolution=32, action_dim=2, frameskip=5, split_seed=0,
                            val_fraction=0.1, kappa=2.0)
    loaded, _ = load_world_model(path)
    x = torch.randn(2, 3, 32, 32)
    assert torch.equal(loaded.encode(x), model.eval().encode(x))
    assert loaded.tensordict_keys()["pixels"] == "pixels"  # keys are not part of model.pt: the defaults
