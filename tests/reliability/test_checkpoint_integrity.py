"""Corrupt checkpoints and model files are refused on load, never silently used."""

from __future__ import annotations

import pytest
import torch

from aniso_rl.training import CorruptCheckpointError, load_checkpoint, load_world_model, save_checkpoint
from aniso_rl.training.checkpoints import payload_digest


def _flip_bytes_inside(path, needle: bytes) -> None:
    """Overwrite 8 bytes in the middle of the first stored tensor whose data starts with ``needle``."""
    raw = bytearray(path.read_bytes())
    at = raw.find(needle)
    assert at > 0, "tensor bytes not found in the file"
    raw[at + 4: at + 12] = bytes(range(200, 208))
    path.write_bytes(bytes(raw))


def test_overwritten_tensor_bytes_are_detected(tmp_path):
    weights = torch.arange(64, dtype=torch.float32) + 0.5
    path = save_checkpoint({"state_dict": {"w": weights}, "step": 3}, tmp_path / "c.pt")
    assert torch.equal(load_checkpoint(path)["state_dict"]["w"], weights)
    # torch.load itself returns the damaged values without complaint:
    _flip_bytes_inside(path, weights[4:8].numpy().tobytes())
    damaged = torch.load(path, weights_only=True)["state_dict"]["w"]
    assert not torch.equal(damaged, weights)
    with pytest.raises(CorruptCheckpointError, match="does not match the digest"):
        load_checkpoint(path)


def test_truncated_or_garbage_file_is_a_clear_error(tmp_path):
    path = save_checkpoint({"x": torch.ones(3)}, tmp_path / "c.pt")
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(CorruptCheckpointError, match="cannot be read"):
        load_checkpoint(path)
    (tmp_path / "g.pt").write_bytes(b"\x00" * 1000)
    with pytest.raises(CorruptCheckpointError):
        load_checkpoint(tmp_path / "g.pt")


def test_digest_covers_numbers_and_strings():
    base = {"step": 3, "config": {"lr": 1e-3, "env": "tworoom"}, "t": torch.zeros(2)}
    d = payload_digest(base)
    assert d == payload_digest({**base})
    assert d != payload_digest({**base, "step": 4})
    assert d != payload_digest({**base, "config": {"lr": 1e-3, "env": "pusht"}})
    assert d != payload_digest({**base, "t": torch.zeros(2, dtype=torch.float64)})


def test_model_file_with_non_finite_parameters_is_refused(tmp_path):
    from aniso_rl.modules import LeWorldModel, world_model_config

    model = LeWorldModel(world_model_config("smoke"))
    ckpt = model.checkpoint()
    name = next(k for k, v in ckpt["state_dict"].items() if v.is_floating_point())
    ckpt["state_dict"][name] = torch.full_like(ckpt["state_dict"][name], float("nan"))
    save_checkpoint(ckpt, tmp_path / "model.pt")  # a valid digest over NaN weights: the digest alone passes
    with pytest.raises(CorruptCheckpointError, match=f"{name!r} has non-finite values"):
        load_world_model(tmp_path / "model.pt")


def test_corrupt_training_checkpoint_is_not_resumed(tmp_path):
    from tensordict import TensorDict

    from aniso_rl.training import Trainer, make_lewm_loss, make_optimization, make_world_model

    def trainer():
        torch.manual_seed(0)
        loss = make_lewm_loss(make_world_model("smoke", action_dim=2, frameskip=5), kappa=2.0, num_directions=8)
        opt, sched = make_optimization(loss, total_steps=2, lr=1e-3)
        batch = TensorDict({"pixels": torch.randn(4, 4, 3, 32, 32), "action": torch.randn(4, 4, 10)}, [4, 4])
        return Trainer(loss, opt, lambda: batch, 2, scheduler=sched, progress=False,
                       checkpoint_path=tmp_path / "checkpoint.pt"), loss

    t, loss = trainer()
    t.train()
    w = next(p for p in loss.parameters() if p.numel() >= 16).detach().reshape(-1)[4:8].numpy().tobytes()
    _flip_bytes_inside(tmp_path / "checkpoint.pt", w)
    with pytest.raises(CorruptCheckpointError):
        trainer()[0].maybe_resume()
