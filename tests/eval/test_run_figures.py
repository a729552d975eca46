"""curves.png from metrics.csv, and the labelled episodes.png of an evaluation (headless, Agg only)."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest
import torch
from matplotlib.image import imread

from aniso_rl.eval import plots
from aniso_rl.eval.planning import write_episode_media
from aniso_rl.eval.protocol import EvalPairs
from aniso_rl.training.loggers import MetricsCSV

BACKEND = matplotlib.get_backend()


def _png(path):
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100 and img[..., :3].std() > 0.01
    return img


def _metrics_csv(path, *, kappa=True):
    m = MetricsCSV(path)
    for step in range(10, 110, 10):
        m.log("loss_prediction", 1.0 / step, step)
        m.log("loss_lambdareg", 0.1, step)
        if kappa:
            m.log("target_condition_number", min(2.0, 1 + step / 50), step)
        m.log("loss_total", 1.0 / step + 0.1, step)
        m.log("lr", 5e-5, step)
    return path


def _texts(fig):
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out += [ax.get_title(), ax.get_ylabel(), ax.get_xlabel()] + [t.get_text() for t in ax.texts]
    return [t for t in out if t]


def test_training_curves_from_metrics_csv(tmp_path):
    p = plots.plot_training_curves(_metrics_csv(tmp_path / "metrics.csv"), tmp_path / "curves.png", kappa=2.0,
                                   title="tworoom, kappa 2")
    _png(p)
    sig = plots.plot_training_curves(_metrics_csv(tmp_path / "sig.csv", kappa=False), tmp_path / "sig.png")
    _png(sig)
    assert matplotlib.get_backend() == BACKEND  # Agg Figure, no pyplot
    with pytest.raises(ValueError, match="no logged steps"):
        plots.plot_training_curves({"step": np.zeros(0, np.int64)}, tmp_path / "empty.png")


def test_episode_strips_are_labelled():
    frames = np.zeros((3, 11, 8, 8, 3), np.uint8)
    frames[..., 2:6, 2:6, 0] = np.arange(11, dtype=np.uint8)[None, :, None, None] * 20
    fig = plots.episode_strips_figure(frames, frames[:, -1], success=[True, False, True], first_success_step=[7, -1, 3],
                                      pair_ids=[0, 1, 2], episode_ids=[12, 40, 7])
    texts = _texts(fig)
    assert "pair 0 (episode 12)\nsuccess at step 7" in texts
    assert "pair 1 (episode 40)\nfailure" in texts
    assert "pair 2 (episode 7)\nsuccess at step 3" in texts
    assert "goal" in texts and "t = 0" in texts and "t = 10" in texts
    # rows x (frames 0, 5, 10 + the goal)
    assert len(fig.axes) == 3 * 4
    colors = [ax.yaxis.label.get_color() for ax in fig.axes if ax.get_ylabel()]
    assert colors == ["tab:green", "tab:red", "tab:green"]


def test_write_episode_media_labels_each_row(tmp_path, monkeypatch):
    p, budget, h = 4, 10, 16
    rng = np.random.default_rng(0)
    frames = torch.from_numpy(rng.integers(0, 255, (p, budget + 1, h, h, 3), dtype=np.uint8))
    pairs = EvalPairs(start_rows=torch.arange(p), goal_rows=torch.arange(p) + 5, start_state=torch.zeros(p, 2),
                      goal_full_state=torch.zeros(p, 2), goal_pixels=frames[:, -1].clone(),
                      start_pixels=frames[:, 0].clone(),
                      episodes=torch.tensor([9, 3, 5, 1]))
    result = {"frames": frames, "success": torch.tensor([True, False, True, False]),
              "first_success_step": torch.tensor([4, -1, 10, -1])}
    seen = {}
    original = plots.plot_episode_strips

    def spy(*args, **kwargs):
        seen.update(kwargs)
        return original(*args, **kwargs)

    monkeypatch.setattr(plots, "plot_episode_strips", spy)
    written = write_episode_media(result, pairs, tmp_path, num_episodes=3)
    assert [w.name for w in written] == ["episodes.png", "episodes.mp4"]
    _png(written[0])
    assert written[1].stat().st_size > 0
    assert seen["success"].tolist() == [True, False, True] and seen["first_success_step"].tolist() == [4, -1, 10]
    assert seen["pair_ids"].tolist() == [0, 1, 2] and seen["episode_ids"].tolist() == [9, 3, 5]
