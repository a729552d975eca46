"""The world-model architecture is a hydra node (``preset.model.*``): every field can be overridden on the
command line, the presets' nodes are exactly the library's presets, and bad values fail before any work."""

from __future__ import annotations

from dataclasses import asdict

import pytest
from omegaconf import OmegaConf

from aniso_rl.modules import PRESETS, FrozenEncoderConfig, FrozenEncoderWorldModel, world_model_config
from aniso_rl.training import load_world_model, make_world_model

from .conftest import compose, smoke_overrides, train_recipe


def _build(cfg):
    """The recipe's call (recipes/train_lewm.py)."""
    return make_world_model(action_dim=cfg.env.action_dim, frameskip=cfg.env.frameskip, history=cfg.env.history,
                            **OmegaConf.to_container(cfg.preset.model, resolve=True))


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_preset_nodes_are_the_library_presets(preset):
    node = OmegaConf.to_container(compose([f"preset={preset}"]).preset.model, resolve=True)
    expected = asdict(PRESETS[preset])
    del expected["action_dim"], expected["history"]  # the env's
    assert node.pop("name") == "lewm"  # the world model (aniso_rl.modules.WORLD_MODELS), then its fields
    assert node == expected


def test_paper_preset_builds_lewms_exact_model():
    model = _build(compose(["preset=paper"]))  # TwoRoom: 2-D actions x frameskip 5
    assert model.config == world_model_config("paper")
    assert sum(p.numel() for p in model.parameters()) == 18_034_478  # LeWM's 18.03 M


def test_architecture_overrides_from_the_command_line():
    cfg = compose(["preset=cpu", "preset.model.latent_dim=48", "preset.model.predictor_depth=2"])
    model = _build(cfg)
    assert model.latent_dim == 48 and len(model.predictor.module.transformer.blocks) == 2
    assert model.config == world_model_config("cpu", latent_dim=48, predictor_depth=2)
    # the input size follows the data's resolution
    assert compose(["preset=cpu", "preset.resolution=128"]).preset.model.image_size == 128


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_one_override_selects_the_frozen_encoder_model(preset):
    model = _build(compose([f"preset={preset}", "preset.model.name=frozen_encoder"]))
    assert type(model) is FrozenEncoderWorldModel
    assert model.config == FrozenEncoderConfig(**asdict(world_model_config(preset)), encoder_seed=0)


def test_the_frozen_encoders_seed_is_one_more_override():
    model = _build(compose(["preset=cpu", "preset.model.name=frozen_encoder", "+preset.model.encoder_seed=2"]))
    assert model.config == FrozenEncoderConfig(**asdict(world_model_config("cpu")), encoder_seed=2)


def test_override_reaches_the_trained_model(smoke_data, tmp_path):
    out = tmp_path / "run"
    train_recipe().train(compose(smoke_overrides(smoke_data, out, "preset.train.steps=2", "preset.model.latent_dim=48")))
    model, _ = load_world_model(out / "model.pt")
    assert model.config.latent_dim == 48 and model.config == world_model_config("smoke", latent_dim=48)


@pytest.mark.parametrize("override, error, message", [
    ("preset.model.latent_dim=0", ValueError, "latent_dim must be >= 1"),
    ("preset.model.latent_dim=4.5", TypeError, "latent_dim must be an integer"),
    ("preset.model.encoder=resnet", ValueError, "encoder must be 'vit' or 'cnn'"),
    ("+preset.model.action_dim=3", TypeError, "multiple values for keyword argument 'action_dim'"),  # the env's
    ("+preset.model.width=3", ValueError, r"unknown world-model fields \['width'\]"),
    ("preset.model.name=dino", ValueError, r"unknown world model 'dino'; registered world models: \['lewm', "),
    ("+preset.model.encoder_seed=3", ValueError, r"unknown world-model fields \['encoder_seed'\] of 'lewm'"),
])
def test_bad_architecture_fails_before_any_data_is_collected(tmp_path, override, error, message):
    data = tmp_path / "never_collected"
    with pytest.raises(error, match=message):
        train_recipe().train(compose(smoke_overrides(data, tmp_path / "out", override)))
    assert not data.exists()


def test_make_world_model_keeps_its_positional_preset():
    assert make_world_model("smoke", action_dim=2).config == world_model_config("smoke")


def test_docstring_example():
    import doctest

    import aniso_rl.training.setup as module

    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0
