"""metrics.csv: one file with a header (step + every scalar), resumable; TensorBoard / W&B via get_logger."""

from __future__ import annotations

import csv
import math

import pytest
import torch
from tensordict import TensorDict

from aniso_rl.training import Trainer, loggers
from aniso_rl.training.loggers import (
    MetricsCSV,
    MetricsLogger,
    make_logger,
    read_metrics,
)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def test_one_file_with_a_header_and_one_row_per_step(tmp_path):
    logger = make_logger("csv", tmp_path, "run")
    assert isinstance(logger, MetricsLogger) and logger.path == tmp_path / "metrics.csv"
    for step in (10, 20):
        logger.log_scalar("loss_prediction", 1.0 / step, step=step)
        logger.log_scalar("lr", 5e-5, step=step)
    assert _rows(logger.path) == [["step", "loss_prediction", "lr"], ["10", "0.1", "5e-05"], ["20", "0.05", "5e-05"]]
    assert sorted(p.name for p in tmp_path.rglob("*.csv")) == ["metrics.csv"]  # no per-metric files


def test_a_new_metric_extends_the_header_and_values_read_back_exactly(tmp_path):
    m = MetricsCSV(tmp_path / "metrics.csv")
    m.log("a", 0.1 + 0.2, 1)  # 0.30000000000000004: repr keeps every bit
    m.log("a", 1.0, 2)
    m.log("b", 3.0, 2)
    assert _rows(m.path) == [["step", "a", "b"], ["1", "0.30000000000000004", ""], ["2", "1.0", "3.0"]]
    got = read_metrics(m.path)
    assert got["step"].tolist() == [1, 2] and got["a"][0] == 0.1 + 0.2 and math.isnan(got["b"][0])


def test_truncate_after_and_continue_an_existing_file(tmp_path):
    path = tmp_path / "metrics.csv"
    m = MetricsCSV(path)
    for step in range(1, 6):
        m.log("loss", float(step), step)
    # a resumed run: a new writer on the same file, truncated to the checkpoint's step, then logging on
    again = MetricsCSV(path)
    again.truncate_after(3)
    for step in (4, 5):
        again.log("loss", 10.0 * step, step)
    assert _rows(path) == [["step", "loss"], ["1", "1.0"], ["2", "2.0"], ["3", "3.0"], ["4", "40.0"], ["5", "50.0"]]
    MetricsCSV(path).truncate_after(0)  # no checkpoint: the run starts over
    assert _rows(path) == [["step", "loss"]]


def test_a_killed_writers_unterminated_line_is_not_glued_onto(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_text("step,loss\n1,1.0\n2,2.0")  # killed before the newline
    m = MetricsCSV(path)
    m.log("loss", 3.0, 3)
    assert _rows(path)[-2:] == [["2", "2.0"], ["3", "3.0"]]
    with pytest.raises(ValueError, match="not a metrics CSV"):
        (tmp_path / "other.csv").write_text("1,2\n")
        MetricsCSV(tmp_path / "other.csv")


def test_logger_kinds(tmp_path, monkeypatch):
    assert make_logger("none", tmp_path, "run") is None
    assert make_logger("csv", tmp_path, "run", create=False) is None  # DDP rank > 0: validated only
    with pytest.raises(ValueError, match="unknown logger"):
        make_logger("tensorbord", tmp_path, "run", create=False)
    calls = []

    class Fake:  # stands for TensorboardLogger / WandbLogger (optional extras, not installed here)
        def log_scalar(self, name, value, step=None):
            calls.append((name, value, step))

        def flush(self):
            calls.append("flush")

        def shutdown(self):
            calls.append("shutdown")

    import torchrl.record.loggers as trl

    got = []
    monkeypatch.setattr(trl, "get_logger", lambda kind, log_dir, exp: got.append((kind, log_dir, exp)) or Fake())
    for kind in ("tensorboard", "wandb"):
        logger = make_logger(kind, tmp_path / kind, "run")
        logger.log_scalar("loss", 0.5, step=3)
        logger.shutdown()
        assert read_metrics(logger.path)["loss"].tolist() == [0.5]  # metrics.csv whatever the backend
    assert got == [("tensorboard", str(tmp_path / "tensorboard"), "run"), ("wandb", str(tmp_path / "wandb"), "run")]
    assert calls == [("loss", 0.5, 3), "flush", "shutdown"] * 2
    with pytest.raises(NotImplementedError, match="scalars only"):
        MetricsLogger(tmp_path / "csv").log_histogram("h", [1.0])


def test_trainer_writes_every_metric_and_the_lr_per_logging_step(tmp_path):
    class Loss(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.ones(3))

        def forward(self, td):
            return TensorDict({"loss_prediction": (self.w * td["x"]).pow(2).mean(), "loss_reg": self.w.abs().mean(),
                               "embedding_std": self.w.std().detach()}, [])

    loss = Loss()
    opt = torch.optim.SGD(loss.parameters(), lr=0.1)
    logger = make_logger("csv", tmp_path, "run")
    Trainer(loss, opt, lambda: TensorDict({"x": torch.randn(4, 3)}, [4]), total_steps=7, logger=logger, log_every=3,
            progress=False).train()
    m = read_metrics(logger.path)
    assert m["step"].tolist() == [3, 6, 7]  # every log_every steps and the last one
    assert set(m) == {"step", "loss_prediction", "loss_reg", "embedding_std", "grad_norm", "loss_total", "lr"}
    assert all(not torch.isnan(torch.from_numpy(v)).any() for v in m.values())


def test_read_metrics_refuses_other_files(tmp_path):
    (tmp_path / "x.csv").write_text("10,0.5\n")
    with pytest.raises(ValueError, match="not a metrics CSV"):
        read_metrics(tmp_path / "x.csv")
    assert loggers.METRICS_FILE == "metrics.csv"


def _config():
    from omegaconf import OmegaConf

    return OmegaConf.create({"kappa": 2.0, "seed": 3, "out_dir": "runs/k${kappa}", "tag": None,
                             "preset": {"name": "smoke", "train": {"lr": 1e-3, "steps": 6}, "dims": [1, 2]}})


def test_log_hparams_writes_the_resolved_config_next_to_metrics_csv(tmp_path):
    import json

    logger = make_logger("csv", tmp_path, "run")
    logger.log_hparams(_config())  # a DictConfig: interpolations resolved
    expected = {"kappa": 2.0, "seed": 3, "out_dir": "runs/k2.0", "tag": None,
                "preset": {"name": "smoke", "train": {"lr": 0.001, "steps": 6}, "dims": [1, 2]}}
    assert json.loads((tmp_path / loggers.HPARAMS_FILE).read_text()) == expected
    logger.log_hparams({"kappa": 4.0})  # a resumed invocation records its own configuration
    assert json.loads((tmp_path / "hparams.json").read_text()) == {"kappa": 4.0}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hparams.json"]  # atomic: no temporary left
    with pytest.raises(TypeError, match="dict or a DictConfig"):
        logger.log_hparams([("kappa", 2.0)])


def test_log_hparams_gives_tensorboard_flat_scalars_and_other_backends_the_nested_config(tmp_path):
    from torchrl.record.loggers import TensorboardLogger

    got = {}

    class FakeTensorboard(TensorboardLogger):  # TensorBoard itself is an optional extra
        def __init__(self):
            pass

        def log_hparams(self, cfg):
            got["tensorboard"] = cfg

    class FakeWandb:
        def log_hparams(self, cfg):
            got["wandb"] = cfg

    MetricsLogger(tmp_path / "tb", also=FakeTensorboard()).log_hparams(_config())
    MetricsLogger(tmp_path / "wandb", also=FakeWandb()).log_hparams(_config())
    # add_hparams takes int / float / str / bool values only (a dict, list or None raises or is dropped)
    assert got["tensorboard"] == {"kappa": 2.0, "seed": 3, "out_dir": "runs/k2.0", "tag": "None", "preset.name": "smoke",
                                  "preset.train.lr": 0.001, "preset.train.steps": 6, "preset.dims": "[1, 2]"}
    assert got["wandb"]["preset"] == {"name": "smoke", "train": {"lr": 0.001, "steps": 6}, "dims": [1, 2]}
    assert (tmp_path / "tb" / "hparams.json").is_file() and (tmp_path / "wandb" / "hparams.json").is_file()


def test_log_hparams_reaches_tensorboard_event_files(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader
    from tensorboard.plugins.hparams import plugin_data_pb2

    logger = make_logger("tensorboard", tmp_path, "run")
    logger.log_hparams(_config())
    logger.shutdown()
    hparams = {}
    for path in tmp_path.rglob("events.out.tfevents.*"):
        for event in EventFileLoader(str(path)).Load():
            for value in event.summary.value:
                if value.metadata.plugin_data.plugin_name == "hparams":
                    data = plugin_data_pb2.HParamsPluginData.FromString(value.metadata.plugin_data.content)
                    for key, v in data.session_start_info.hparams.items():
                        hparams[key] = v.WhichOneof("kind") and getattr(v, v.WhichOneof("kind"))
    assert hparams["preset.train.lr"] == 0.001 and hparams["preset.name"] == "smoke" and hparams["preset.dims"] == "[1, 2]"
