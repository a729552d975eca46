"""Exact resume: a train_lewm.py run killed with SIGKILL at a random step and rerun ends bit-identical to
an uninterrupted run (every tensor of model.pt and of the training checkpoint), with no stale files."""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time

import pytest
import torch

from aniso_rl.training import Trainer, make_lewm_loss, make_optimization, make_world_model

from .conftest import RECIPE, ROOT, SUBPROCESS_ENV, model_tensors, run_recipe, smoke_overrides

STEPS, EVERY = 60, 5


def _args(data, out):
    return smoke_overrides(data, out, "kappa=2.0", f"preset.train.steps={STEPS}",
                           f"preset.train.checkpoint_every={EVERY}", "preset.train.log_every=5")


def _checkpoint_step(path) -> int:
    try:
        return int(torch.load(path, weights_only=True)["step"])
    except Exception:  # being replaced right now
        return -1


def test_killed_run_resumes_bit_identical(smoke_data, tmp_path):
    ref = run_recipe(_args(smoke_data, tmp_path / "ref"))
    assert ref.returncode == 0, ref.stderr[-3000:]

    out = tmp_path / "killed"
    rng = random.Random()  # a random kill point on every run of the suite; printed on failure
    for attempt in range(3):
        proc = subprocess.Popen([sys.executable, str(RECIPE), *_args(smoke_data, out)], env=SUBPROCESS_ENV,
                                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.time() + 180
        while not (out / "checkpoint.pt").exists() and proc.poll() is None and time.time() < deadline:
            time.sleep(0.01)
        delay = rng.uniform(0.0, 0.4)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        killed_at = _checkpoint_step(out / "checkpoint.pt")
        if 0 < killed_at < STEPS:
            break
        # it finished before the kill (or had not saved yet): start from scratch and kill earlier
        for f in out.glob("*"):
            if f.is_file():
                f.unlink()
    else:
        pytest.fail("could not kill the run between its first checkpoint and its end")
    assert not (out / "model.pt").exists()

    resumed = run_recipe(_args(smoke_data, out))
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"resumed at step {killed_at}" in resumed.stdout + resumed.stderr

    a, b = model_tensors(tmp_path / "ref" / "model.pt"), model_tensors(out / "model.pt")
    assert a.keys() == b.keys()
    differ = [k for k in a if not torch.equal(a[k], b[k])]
    assert not differ, f"killed after {delay:.2f} s at step {killed_at}: {len(differ)} tensors differ: {differ[:5]}"
    ca = torch.load(tmp_path / "ref" / "checkpoint.pt", weights_only=True)
    cb = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ca["step"] == cb["step"] == STEPS
    for sa, sb in zip(ca["optimizer"]["state"].values(), cb["optimizer"]["state"].values()):
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
    # The learned-spectrum log has each logging step once, with the uninterrupted run's values.
    assert (out / "target_spectrum.jsonl").read_text() == (tmp_path / "ref" / "target_spectrum.jsonl").read_text()
    steps = [json.loads(line)["step"] for line in (out / "target_spectrum.jsonl").read_text().splitlines()]
    assert steps == sorted(set(steps))
    assert not list(out.glob("*.tmp"))


def _tiny_trainer(tmp_path):
    from tensordict import TensorDict

    torch.manual_seed(0)
    model = make_world_model("smoke", action_dim=2, frameskip=5)
    loss = make_lewm_loss(model, kappa=2.0, num_directions=8)
    opt, sched = make_optimization(loss, total_steps=4, lr=1e-3)
    batch = TensorDict({"pixels": torch.randn(4, 4, 3, 32, 32), "action": torch.randn(4, 4, 10)}, [4, 4])
    return Trainer(loss, opt, lambda: batch, 4, scheduler=sched, progress=False,
                   checkpoint_path=tmp_path / "checkpoint.pt", checkpoint_every=2, config={"lr": 1e-3})


def test_stale_temporaries_of_a_killed_save_are_removed_on_start(tmp_path):
    trainer = _tiny_trainer(tmp_path)
    trainer.train(num_steps=2)
    stale = [tmp_path / "checkpoint.pt.abc123.tmp", tmp_path / "checkpoint.pt.x_9.tmp"]
    for s in stale:
        s.write_bytes(b"half a checkpoint")
    other = tmp_path / "notes.tmp"
    other.write_text("not ours")
    again = _tiny_trainer(tmp_path)
    assert again.maybe_resume() and again.step == 2
    assert not any(s.exists() for s in stale) and other.exists()


def test_stale_temporaries_removed_even_without_a_checkpoint(tmp_path):
    (tmp_path / "checkpoint.pt.zz.tmp").write_bytes(b"\x00")
    assert not _tiny_trainer(tmp_path).maybe_resume()
    assert not (tmp_path / "checkpoint.pt.zz.tmp").exists()
