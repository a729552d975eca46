"""The world models by name (WORLD_MODELS): registration is checked, names and classes are one to one, and a
registered class is what make_world_model builds and model.pt stores and loads."""

from __future__ import annotations

import pytest
import torch

from aniso_rl.modules import (WORLD_MODELS, FrozenEncoderWorldModel, LeWorldModel, WorldModelConfig,
                              register_world_model, world_model_class, world_model_name)
from aniso_rl.modules import registry
from aniso_rl.training import load_world_model, make_world_model, save_world_model


class _TinyLeWM(LeWorldModel):
    """A LeWorldModel subclass (a stand-in for a new world model of LeWM's layout)."""


@pytest.fixture
def tiny_registered():
    register_world_model("tiny_lewm", _TinyLeWM)
    yield _TinyLeWM
    registry._REGISTRY.pop("tiny_lewm")


def test_the_registered_world_models():
    assert dict(WORLD_MODELS) == {"lewm": LeWorldModel, "frozen_encoder": FrozenEncoderWorldModel}
    assert world_model_class("lewm") is LeWorldModel and world_model_name(FrozenEncoderWorldModel(
        WorldModelConfig(image_size=32, encoder="cnn", cnn_width=8, cnn_depth=3, latent_dim=16, projector_hidden=16,
                         predictor_depth=1, predictor_heads=1, predictor_dim_head=8, predictor_mlp_dim=16,
                         action_hidden=8))) == "frozen_encoder"
    with pytest.raises(TypeError):
        WORLD_MODELS["x"] = LeWorldModel  # read-only


def test_registration_is_checked():
    with pytest.raises(ValueError, match="registered already"):
        register_world_model("lewm", _TinyLeWM)
    with pytest.raises(ValueError, match="LeWorldModel is registered already, as 'lewm'"):
        register_world_model("lewm2", LeWorldModel)
    with pytest.raises(ValueError, match="identifier"):
        register_world_model("my model", _TinyLeWM)
    with pytest.raises(TypeError, match="takes a class"):
        register_world_model("tiny", _TinyLeWM(WorldModelConfig()))

    class NoProtocol:
        config_class = WorldModelConfig

        def checkpoint(self): ...

        @classmethod
        def from_checkpoint(cls, ckpt): ...

    with pytest.raises(TypeError, match=r"NoProtocol lacks \['encode', 'rollout', 'latent_dim', 'history', "
                                        r"'action_dim', 'image_size'\]"):
        register_world_model("no_protocol", NoProtocol)

    class NotStorable(_TinyLeWM):
        config_class = dict

    with pytest.raises(TypeError, match="config_class must be a dataclass"):
        register_world_model("not_storable", NotStorable)
    assert "no_protocol" not in WORLD_MODELS and "not_storable" not in WORLD_MODELS


def test_an_unregistered_class_is_not_saved(tmp_path):
    model = _TinyLeWM(WorldModelConfig(image_size=32, encoder="cnn", cnn_width=8, cnn_depth=3, latent_dim=16,
                                       projector_hidden=16, predictor_depth=1, predictor_heads=1, predictor_dim_head=8,
                                       predictor_mlp_dim=16, action_hidden=8, action_dim=10))
    with pytest.raises(ValueError, match="_TinyLeWM is not a registered world model"):
        save_world_model(tmp_path / "model.pt", model, action_mean=torch.zeros(2), action_std=torch.ones(2),
                         env="tworoom", env_id="aniso_envs/TwoRoom-v0", resolution=32, action_dim=2, frameskip=5,
                         split_seed=0, val_fraction=0.2)
    assert not (tmp_path / "model.pt").exists()


def test_a_registered_model_is_built_saved_and_loaded_by_its_name(tmp_path, tiny_registered):
    model = make_world_model("smoke", action_dim=2, name="tiny_lewm")
    assert type(model) is _TinyLeWM
    path = save_world_model(tmp_path / "model.pt", model, action_mean=torch.zeros(2), action_std=torch.ones(2),
                            env="tworoom", env_id="aniso_envs/TwoRoom-v0", resolution=32, action_dim=2, frameskip=5,
                            split_seed=0, val_fraction=0.2)
    loaded, record = load_world_model(path)
    assert type(loaded) is _TinyLeWM and record.model_class == "tiny_lewm"
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in loaded.state_dict().items())
