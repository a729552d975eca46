"""The model.pt schema lives in save_world_model / load_world_model: a typed ModelRecord comes back, older
or incomplete files are refused with a message saying what to do."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from aniso_rl.modules import LeWorldModel, WorldModelConfig, world_model_config
from aniso_rl.training import (ModelFormatError, ModelRecord, load_checkpoint, load_world_model, make_world_model,
                               save_checkpoint, save_world_model)
from aniso_rl.training.model_file import MODEL_FORMAT

ROOT = Path(__file__).resolve().parents[2]
META = {"env_id": "aniso_envs/TwoRoom-v0", "seed": 3072, "num_episodes": 12, "num_frames": 879, "resolution": 32}


def _save(path, **overrides):
    torch.manual_seed(0)
    model = make_world_model("smoke", action_dim=2)
    kwargs = dict(action_mean=torch.tensor([0.1, -0.2]), action_std=torch.tensor([0.5, 0.25]), env="tworoom",
                  env_id="aniso_envs/TwoRoom-v0", resolution=32, action_dim=2, frameskip=5, split_seed=3072,
                  val_fraction=0.2, dataset="data/tworoom_32px_12ep", dataset_meta=META, kappa=2.0,
                  run_config={"kappa": 2.0, "seed": 3072})
    kwargs.update(overrides)
    return model, save_world_model(path, model, **kwargs)


def test_record_round_trip(tmp_path):
    model, path = _save(tmp_path / "model.pt")
    loaded, record = load_world_model(path)
    assert isinstance(record, ModelRecord) and record.format == MODEL_FORMAT
    assert (record.env, record.env_id, record.resolution, record.action_dim, record.frameskip, record.history) == (
        "tworoom", "aniso_envs/TwoRoom-v0", 32, 2, 5, model.config.history)
    assert (record.split_seed, record.val_fraction, record.kappa) == (3072, 0.2, 2.0)
    assert record.dataset == "data/tworoom_32px_12ep" and record.dataset_fingerprint == META
    assert record.config == model.config == world_model_config("smoke") and record.run_config["seed"] == 3072
    assert torch.equal(record.action_mean, torch.tensor([0.1, -0.2]))
    assert record.action_std.dtype == torch.float32 and torch.equal(record.action_std, torch.tensor([0.5, 0.25]))
    for name, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[name], value), name
    assert not loaded.training
    # the file's "data" entry is the record's data() (what check_model_matches compares)
    assert load_checkpoint(path)["data"] == record.data()


def test_unrecorded_optional_fields_are_none(tmp_path):
    _, path = _save(tmp_path / "model.pt", dataset=None, dataset_meta=None, kappa=None, run_config=None)
    _, record = load_world_model(path)
    assert record.dataset is None and record.dataset_fingerprint is None and record.kappa is None
    assert record.run_config == {}


def test_format_1_files_are_refused_with_what_to_do(tmp_path):
    # what recipes/train_lewm.py wrote before the schema: weights, action statistics, frameskip, kappa
    model = make_world_model("smoke", action_dim=2)
    path = save_checkpoint({**model.checkpoint(), "action_mean": torch.zeros(2), "action_std": torch.ones(2),
                            "frameskip": 5, "kappa": 2.0, "run_config": {}}, tmp_path / "old.pt")
    with pytest.raises(ModelFormatError, match="format 1.*refused rather than guessed.*save_world_model"):
        load_world_model(path)
    with pytest.raises(ValueError):  # a ModelFormatError is a ValueError
        load_world_model(path, env="tworoom")


def test_newer_and_incomplete_files_are_refused(tmp_path):
    _, path = _save(tmp_path / "model.pt")
    ckpt = load_checkpoint(path)
    newer = save_checkpoint({**ckpt, "format": MODEL_FORMAT + 1}, tmp_path / "newer.pt")
    with pytest.raises(ModelFormatError, match="newer than this aniso-rl reads"):
        load_world_model(newer)
    data = {k: v for k, v in ckpt["data"].items() if k != "frameskip"}
    incomplete = save_checkpoint({**ckpt, "data": data}, tmp_path / "incomplete.pt")
    with pytest.raises(ModelFormatError, match=r"without \['data.frameskip'\]"):
        load_world_model(incomplete)
    not_a_model = save_checkpoint({"step": 3}, tmp_path / "checkpoint.pt")
    with pytest.raises(ModelFormatError, match="not a world-model file"):
        load_world_model(not_a_model)


def test_docstring_example():
    import doctest

    import aniso_rl.training.model_file as module

    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0


def test_format_3_records_the_model_class(tmp_path):
    _, path = _save(tmp_path / "model.pt")
    ckpt = load_checkpoint(path)
    assert ckpt["format"] == MODEL_FORMAT == 3 and ckpt["model_class"] == "lewm"
    assert load_world_model(path)[1].model_class == "lewm"


def test_format_2_files_load_as_lewm(tmp_path):
    # what save_world_model wrote before model_class: the same entries without it
    model, path = _save(tmp_path / "model.pt")
    ckpt = load_checkpoint(path)
    old = save_checkpoint({**{k: v for k, v in ckpt.items() if k != "model_class"}, "format": 2}, tmp_path / "v2.pt")
    loaded, record = load_world_model(old, env="tworoom", resolution=32)
    assert type(loaded) is LeWorldModel and record.model_class == "lewm" and record.format == 2
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in loaded.state_dict().items())


def test_an_unknown_model_class_is_refused_naming_the_registered_ones(tmp_path):
    _, path = _save(tmp_path / "model.pt")
    unknown = save_checkpoint({**load_checkpoint(path), "model_class": "dino_wm"}, tmp_path / "unknown.pt")
    with pytest.raises(ModelFormatError, match=r"class 'dino_wm'.*registered world models: \['lewm', "
                                               r"'frozen_encoder'\].*register_world_model"):
        load_world_model(unknown)
    ckpt = load_checkpoint(path)
    del ckpt["model_class"]
    with pytest.raises(ModelFormatError, match=r"format 3 without \['model_class'\]"):
        load_world_model(save_checkpoint(ckpt, tmp_path / "no_class.pt"))


@pytest.mark.parametrize("kappa", [1, 2])
def test_the_committed_format_2_checkpoints_load_unchanged(kappa):
    """results/planners/checkpoints/pusht_kappa{1,2}_seed3072.pt (format 2): the same weights and outputs as
    LeWorldModel.from_checkpoint of the file, the loader before model classes existed."""
    path = ROOT / "results" / "planners" / "checkpoints" / f"pusht_kappa{kappa}_seed3072.pt"
    raw = load_checkpoint(path)
    assert raw["format"] == 2 and "model_class" not in raw
    model, record = load_world_model(path, env="pusht")
    assert type(model) is LeWorldModel and record.model_class == "lewm" and record.format == 2
    assert record.config == WorldModelConfig(**raw["config"])
    state = model.state_dict()
    assert state.keys() == raw["state_dict"].keys()
    assert all(torch.equal(state[k], v) for k, v in raw["state_dict"].items())
    reference = LeWorldModel.from_checkpoint(raw).eval()
    gen = torch.Generator().manual_seed(0)
    pixels = torch.randn(2, 3, model.image_size, model.image_size, generator=gen)
    actions = torch.randn(2, 4, 3, model.action_dim, generator=gen)
    with torch.inference_mode():
        z, z_ref = model.encode(pixels), reference.encode(pixels)
        assert torch.equal(z, z_ref)
        assert torch.equal(model.rollout(z[:, None], actions), reference.rollout(z_ref[:, None], actions))
