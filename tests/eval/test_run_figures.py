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


def _media_inputs(p=4, budget=10, h=16):
    """Solid frames: episode i at raw step t is (10 + 20 t, 40 + 60 i, 200), its goal (200 - 50 i, 120, 40)."""
    frames = torch.zeros(p, budget + 1, h, h, 3, dtype=torch.uint8)
    for i in range(p):
        for t in range(budget + 1):
            frames[i, t] = torch.tensor([10 + 20 * t, 40 + 60 * i, 200], dtype=torch.uint8)
    goals = torch.stack([torch.tensor([200 - 50 * i, 120, 40], dtype=torch.uint8).expand(h, h, 3) for i in range(p)])
    pairs = EvalPairs(start_rows=torch.arange(p), goal_rows=torch.arange(p) + 5, start_state=torch.zeros(p, 2),
                      goal_full_state=torch.zeros(p, 2), goal_pixels=goals.clone(), start_pixels=frames[:, 0].clone(),
                      episodes=torch.tensor([9, 3, 5, 1]))
    result = {"frames": frames, "success": torch.tensor([True, False, True, False]),
              "first_success_step": torch.tensor([4, -1, 10, -1])}
    return result, pairs


def _mp4_boxes(path):
    """The top-level MP4 box types in file order."""
    data, out, i = path.read_bytes(), [], 0
    while i + 8 <= len(data):
        size, kind = int.from_bytes(data[i:i + 4], "big"), data[i + 4:i + 8].decode("latin-1")
        size = int.from_bytes(data[i + 8:i + 16], "big") if size == 1 else size
        out.append(kind)
        if size < 8:
            break
        i += size
    return out


def test_episodes_mp4_is_labelled_h264(tmp_path, monkeypatch):
    import subprocess

    import cv2
    import imageio_ffmpeg  # core dependency: H.264 through its bundled ffmpeg (libx264)

    texts = []
    put_text = cv2.putText
    monkeypatch.setattr(cv2, "putText", lambda img, text, *a, **k: texts.append(text) or put_text(img, text, *a, **k))
    result, pairs = _media_inputs()
    written = write_episode_media(result, pairs, tmp_path, num_episodes=3, fps=10, env_name="tworoom")
    path = written[1]
    assert path.name == "episodes.mp4"
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True,
                           text=True).stderr
    assert "Video: h264" in probe and "yuv420p" in probe, probe
    boxes = _mp4_boxes(path)
    assert boxes.index("moov") < boxes.index("mdat"), boxes  # faststart: playable while it downloads
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    # 16 px frames x12 (192 px), the goal beside with a 2 px line, under a 54 px label bar: even dimensions
    assert meta["codec"] == "h264" and meta["size"] == (2 * 16 * 12 + 2, 54 + 192) and meta["fps"] == 10
    video = np.stack([np.frombuffer(f, np.uint8).reshape(246, 386, 3) for f in reader]).astype(int)
    assert len(video) == 3 * (11 + 10)  # 3 episodes x (start + 10 raw steps, then the last frame held 1 s)
    for k, frame in enumerate(video):
        i, t = divmod(k, 21)
        t = min(t, 10)
        # the frame (left) and the goal (right), nearest-neighbour upscaled, below the bar
        assert np.abs(frame[64:236, 10:182].mean((0, 1)) - [10 + 20 * t, 40 + 60 * i, 200]).max() < 4, (k, i, t)
        assert np.abs(frame[64:236, 204:376].mean((0, 1)) - [200 - 50 * i, 120, 40]).max() < 4, (k, i)
        bar = frame[:54]
        assert (bar.min(-1) > 180).sum() > 100  # white text in every frame: title, step, captions
        status = bar[16:32, 193:]  # the right end of the second line: the outcome
        green = ((status[..., 1] > 150) & (status[..., 0] < 150) & (status[..., 2] < 150)).sum()
        red = ((status[..., 0] > 150) & (status[..., 1] < 130) & (status[..., 2] < 130)).sum()
        succeeded = (i == 0 and (t >= 4)) or (i == 2 and k % 21 >= 10)
        assert (green > 20) == succeeded and (red > 20) == (i == 1 and k % 21 > 10), (k, green, red)
    assert {"tworoom | pair 0 (episode 9)", "tworoom | pair 1 (episode 3)", "tworoom | pair 2 (episode 5)",
            "step 0 / 10", "step 10 / 10", "success at step 4", "success at step 10", "failure", "current",
            "goal"} <= set(texts)
    assert "step 3 / 10" in texts and "success at step 4" not in texts[:texts.index("step 4 / 10")]
    with pytest.raises(ValueError, match="upscale must be an integer >= 1"):
        write_episode_media(result, pairs, tmp_path, upscale=0)


def test_episodes_mp4_without_imageio_ffmpeg_is_mp4v_with_a_warning(tmp_path, monkeypatch, caplog):
    import sys

    import cv2

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import imageio_ffmpeg raises ImportError
    result, pairs = _media_inputs()
    with caplog.at_level("WARNING", logger="aniso_rl.eval.planning"):
        path = write_episode_media(result, pairs, tmp_path, num_episodes=2, upscale=2)[1]
    assert "imageio-ffmpeg is not installed" in caplog.text and "pip install imageio-ffmpeg" in caplog.text
    cap = cv2.VideoCapture(str(path))
    fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode()
    assert fourcc.lower() in ("mp4v", "fmp4") and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 2 * (11 + 10)
    # upscale 2: 2 x 32 + 2 px wide, 54 + 32 px high (the same labelled frames)
    assert (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))) == (66, 86)
    cap.release()
