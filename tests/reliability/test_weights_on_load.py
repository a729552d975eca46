"""Every loader of world-model weights refuses NaN / inf parameters and buffers, naming each tensor: model.pt
(load_world_model), a checkpoint dict (LeWorldModel.from_checkpoint) and LeWM's own files
(LeWorldModel.from_lewm_state_dict: tests/modules/test_lewm_checkpoint.py). A NaN weight used to load and
plan: every latent NaN, every candidate's cost NaN, and finite actions returned as if planned."""

from __future__ import annotations

import pytest
import torch

from aniso_rl.modules import LeWorldModel
from aniso_rl.training import (CorruptCheckpointError, load_checkpoint, load_world_model, make_world_model,
                               save_world_model)

POS = "predictor.module.transformer.pos_embedding"  # [1, 3, 32] at the smoke preset
VAR = "encoder.module.projector.net.1.running_var"  # a BatchNorm buffer, [64]


def _save(path, *, action_std=(0.5, 0.25), corrupt=True):
    torch.manual_seed(0)
    model = make_world_model("smoke", action_dim=2)
    if corrupt:
        with torch.no_grad():
            model.predictor.module.transformer.pos_embedding[0, 1, :2] = float("nan")
            model.encoder.module.projector.net[1].running_var[3] = float("-inf")
    return save_world_model(path, model, action_mean=torch.zeros(2), action_std=torch.tensor(action_std),
                            env="tworoom", env_id="aniso_envs/TwoRoom-v0", resolution=32, action_dim=2, frameskip=5,
                            split_seed=3072, val_fraction=0.2)


def test_model_file_names_every_non_finite_parameter_and_buffer(tmp_path):
    path = _save(tmp_path / "model.pt")  # its digest is valid: only the finiteness check can refuse it
    message = (rf"model.pt: 2 tensors hold non-finite values: '{VAR}' has non-finite values \(0 NaN, 1 inf of 64\); "
               rf"'{POS}' has non-finite values \(2 NaN, 0 inf of 96\)")
    with pytest.raises(CorruptCheckpointError, match=message):
        load_world_model(path)


def test_model_file_with_non_finite_action_statistics_is_refused(tmp_path):
    path = _save(tmp_path / "model.pt", action_std=(float("nan"), 0.25), corrupt=False)
    with pytest.raises(CorruptCheckpointError, match=r"1 tensor holds non-finite values: 'action_std' has non-finite "
                                                     r"values \(1 NaN, 0 inf of 2\)"):
        load_world_model(path)


def test_from_checkpoint_refuses_non_finite_weights(tmp_path):
    ckpt = load_checkpoint(_save(tmp_path / "model.pt"))
    with pytest.raises(ValueError, match=rf"LeWorldModel.from_checkpoint: 2 tensors hold non-finite values: '{VAR}'"):
        LeWorldModel.from_checkpoint(ckpt)
    ckpt = load_checkpoint(_save(tmp_path / "good.pt", corrupt=False))
    assert torch.equal(LeWorldModel.from_checkpoint(ckpt).state_dict()[POS], ckpt["state_dict"][POS])


def test_a_cuda_device_without_cuda_is_a_clear_error(tmp_path, monkeypatch):
    path = _save(tmp_path / "model.pt", corrupt=False)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match=r"device='cuda' was asked for, but this machine has no usable CUDA GPU"):
        load_world_model(path, device="cuda")
    with pytest.raises(ValueError, match=r"device 'gpu' is not a torch device"):
        load_world_model(path, device="gpu")
