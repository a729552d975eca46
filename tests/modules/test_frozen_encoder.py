"""The frozen-encoder baseline: its backbone is a function of the seed alone, never changes in training (the
real loss, optimiser and Trainer), stays out of the optimiser, and round-trips through model.pt."""

from __future__ import annotations

from dataclasses import asdict

import pytest
import torch
from tensordict import TensorDict

from aniso_rl.modules import (FrozenEncoderConfig, FrozenEncoderWorldModel, LatentWorldModel, LeWorldModel,
                              world_model_config)
from aniso_rl.training import (Trainer, load_world_model, make_lewm_loss, make_optimization, make_world_model,
                               save_world_model)


def _config(seed: int = 0, **overrides) -> FrozenEncoderConfig:
    return FrozenEncoderConfig(**asdict(world_model_config("smoke", **overrides)), encoder_seed=seed)


def _backbone(model) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.backbone.state_dict().items()}


def _equal(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_the_backbone_is_a_function_of_the_seed_alone():
    torch.manual_seed(1)
    first = FrozenEncoderWorldModel(_config(seed=5))
    torch.manual_seed(2)  # another global RNG state: the same backbone
    second = FrozenEncoderWorldModel(_config(seed=5))
    assert _equal(_backbone(first), _backbone(second))
    assert not _equal(_backbone(first), _backbone(FrozenEncoderWorldModel(_config(seed=6))))


def test_the_trainable_parts_start_as_lewms_from_the_same_global_seed():
    torch.manual_seed(0)
    lewm = LeWorldModel(world_model_config("smoke"))
    after_lewm = torch.get_rng_state()
    torch.manual_seed(0)
    frozen = FrozenEncoderWorldModel(_config(seed=9))
    assert torch.equal(torch.get_rng_state(), after_lewm)  # the backbone's draw leaves the global stream alone
    ref = lewm.state_dict()
    trainable = {k: v for k, v in frozen.state_dict().items() if not k.startswith("encoder.module.backbone.")}
    assert trainable and all(torch.equal(v, ref[k]) for k, v in trainable.items())


def test_frozen_parameters_and_mode():
    model = FrozenEncoderWorldModel(_config())
    assert isinstance(model, LatentWorldModel)
    assert not any(p.requires_grad for p in model.backbone.parameters())
    assert all(p.requires_grad for n, p in model.named_parameters() if not n.startswith("encoder.module.backbone."))
    model.train()
    assert model.training and model.encoder.module.projector.training and not model.backbone.training
    counts = model.parameter_counts()
    assert counts["trainable"] == counts["total"] - counts["encoder"]
    # a plain WorldModelConfig is taken with encoder_seed 0; another config type is refused
    assert FrozenEncoderWorldModel(world_model_config("smoke")).config == _config(seed=0)
    with pytest.raises(TypeError, match="takes a FrozenEncoderConfig"):
        FrozenEncoderWorldModel({"latent_dim": 32})


@pytest.mark.parametrize("kappa", [1.0, 2.0])
def test_training_never_changes_the_backbone(kappa):
    """Real Trainer steps of LeWM's loss (SIGReg / Lambda-Reg), AdamW with weight decay and a high rate."""
    torch.manual_seed(0)
    model = make_world_model("smoke", action_dim=2, name="frozen_encoder", encoder_seed=4)
    initial, others = _backbone(model), {k: v.clone() for k, v in model.state_dict().items()}
    loss = make_lewm_loss(model, kappa=kappa, num_directions=32)
    frozen_ids = {id(p) for p in model.backbone.parameters()}
    assert not frozen_ids & {id(p) for p in loss.model_parameters()}
    opt, sched = make_optimization(loss, total_steps=5, lr=1e-2, weight_decay=0.1, warmup_fraction=0.2)
    assert not frozen_ids & {id(p) for g in opt.param_groups for p in g["params"]}

    def sample():
        return TensorDict({"pixels": torch.randn(8, 4, 3, 32, 32), "action": torch.randn(8, 4, 10)}, [8, 4])

    Trainer(loss, opt, sample, 5, scheduler=sched, grad_clip=1.0, progress=False).train()
    assert _equal(_backbone(model), initial)  # bit for bit after 5 steps
    assert _equal(_backbone(model), _backbone(FrozenEncoderWorldModel(model.config)))  # = a fresh draw of the seed
    changed = [k for k, v in model.state_dict().items()
               if not k.startswith("encoder.module.backbone.") and not torch.equal(v, others[k])]
    assert any(k.startswith("encoder.module.projector.") for k in changed)  # the rest trains
    assert any(k.startswith("predictor.") for k in changed) and any(k.startswith("action_encoder.") for k in changed)


def test_make_world_model_validates_the_seed():
    assert make_world_model("smoke", action_dim=2, name="frozen_encoder").config.encoder_seed == 0
    assert make_world_model("smoke", action_dim=2, name="frozen_encoder", encoder_seed=3).config.encoder_seed == 3
    with pytest.raises(ValueError, match="encoder_seed must be >= 0"):
        make_world_model("smoke", action_dim=2, name="frozen_encoder", encoder_seed=-1)
    for bad in (1.5, "3"):
        with pytest.raises(TypeError, match="encoder_seed must be an integer"):
            make_world_model("smoke", action_dim=2, name="frozen_encoder", encoder_seed=bad)
    with pytest.raises(ValueError, match="encoder_seed must be >= 0"):
        _config(seed=-1)
    with pytest.raises(ValueError, match=r"unknown world model 'dino'; registered world models: \['lewm', "
                                         r"'frozen_encoder'"):
        make_world_model("smoke", action_dim=2, name="dino")


def test_model_file_round_trip(tmp_path):
    torch.manual_seed(0)
    model = make_world_model("smoke", action_dim=2, name="frozen_encoder", encoder_seed=11)
    path = save_world_model(tmp_path / "model.pt", model, action_mean=torch.zeros(2), action_std=torch.ones(2),
                            env="tworoom", env_id="aniso_envs/TwoRoom-v0", resolution=32, action_dim=2, frameskip=5,
                            split_seed=3072, val_fraction=0.2)
    loaded, record = load_world_model(path, env="tworoom", resolution=32)
    assert type(loaded) is FrozenEncoderWorldModel and record.model_class == "frozen_encoder"
    assert record.config == model.config and record.config.encoder_seed == 11
    assert _equal(loaded.state_dict(), model.state_dict())
    assert not any(p.requires_grad for p in loaded.backbone.parameters()) and not loaded.training
    x = torch.randn(2, 3, 32, 32)
    with torch.no_grad():
        assert torch.equal(loaded.encode(x), model.eval().encode(x))
