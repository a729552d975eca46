"""The ``model.pt`` schema: a trained world model plus everything needed to plan with it correctly.

``model.pt`` (written by ``recipes/train_lewm.py``, read by evaluation and the diagnostics) holds::

    format                      MODEL_FORMAT (3)
    model_class                 the world model's registered name (aniso_rl.modules.WORLD_MODELS: "lewm",
                                "frozen_encoder"), whose class builds it
    config, state_dict          its configuration (the class's config_class) and weights
    action_mean, action_std     [A] raw-action statistics of the training data (the planner's z-scoring)
    data                        what the model was trained on: env (recipe name), env_id, resolution,
                                action_dim (raw), frameskip, history, split_seed, val_fraction,
                                dataset (path) and dataset_fingerprint (env id, seed, episodes, frames)
    kappa, run_config           the regulariser's bound and the whole recipe configuration
    target_variances            [D] the learned Lambda-Reg target's variances v at the end of training, in
                                latent-coordinate order (sum D); None for SIGReg (LeWM's fixed N(0, I)) and
                                in files written before it was recorded. Optional: its absence is no error

:func:`save_world_model` and :func:`load_world_model` are the only code that knows this layout: the
loader returns a :class:`ModelRecord` (typed fields, no dict look-ups with defaults elsewhere). It
verifies the file (digest, finite parameters, every field present) and, when told what the model is
about to be used with, refuses a mismatch (``ModelMismatchError`` listing every differing field): a
TwoRoom model evaluated on PushT, a model trained at 64 px fed 32 px frames, or evaluation pairs drawn
with a split seed other than the training one (they would come from training episodes).

Format 2 files (written before other world models existed: no ``model_class``) hold a
:class:`~aniso_rl.modules.LeWorldModel` and load as one, unchanged. A ``model_class`` that is not
registered is refused with :class:`ModelFormatError` listing the registered names. Older files (format 1:
weights, action statistics and ``frameskip`` only, no env / resolution / split record) are refused with
:class:`ModelFormatError`: what they lack cannot be recovered reliably. Re-save such weights with
:func:`save_world_model`, giving what the model was trained with (see the error message).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from ..modules import LatentWorldModel, WORLD_MODELS, world_model_name
from ..modules.world_model import WorldModelConfig
from ..validation import check_device, check_finite_tensors
from .checkpoints import CorruptCheckpointError, load_checkpoint, save_checkpoint

__all__ = ["MODEL_FORMAT", "ModelRecord", "ModelMismatchError", "ModelFormatError", "save_world_model",
           "load_world_model", "dataset_fingerprint", "dataset_identity", "check_model_matches"]

MODEL_FORMAT = 3
# Format 2 files are read too: every one holds a LeWorldModel (they predate model_class).
_READ_FORMATS = (2, 3)
_FORMAT_2_CLASS = "lewm"

# The entries of model.pt's "data" record, in the order ModelRecord lists them.
_DATA_FIELDS = ("env", "env_id", "resolution", "action_dim", "frameskip", "history", "split_seed", "val_fraction",
                "dataset", "dataset_fingerprint")
_TOP_FIELDS = ("format", "model_class", "config", "state_dict", "action_mean", "action_std", "data", "kappa",
               "run_config")


class ModelMismatchError(ValueError):
    """A model file used with an env, dataset or split it was not trained for."""


class ModelFormatError(ValueError):
    """A file that is not a ``model.pt`` of this version's schema (an older format, or missing fields)."""


@dataclass(frozen=True, eq=False)  # eq=False: tensor fields have no boolean ==
class ModelRecord:
    """Everything ``model.pt`` records about its model except the weights (see the module docstring).

    Attributes:
        env: the recipe's env name (``"tworoom"``). env_id: its gymnasium id (``"aniso_envs/TwoRoom-v0"``).
        resolution: the training frames' side in px. action_dim: the raw action size A.
        frameskip: raw env steps per action block F. history: the predictor's context length.
        split_seed, val_fraction: the episode-level train / validation split of the training data.
        action_mean, action_std: float32 [A] raw-action statistics of the training data.
        config: the world model's architecture (an instance of its class's ``config_class``).
        model_class: the world model's registered name (:data:`~aniso_rl.modules.WORLD_MODELS`; ``"lewm"``
            for a format-2 file).
        dataset: the training dataset's path. dataset_fingerprint: what identifies it (its ``meta.json``'s
            env id, seed, episodes, frames, resolution); ``None`` if the run did not record it.
        kappa: the regulariser's bound (``None`` if not recorded). run_config: the recipe's whole config.
        target_variances: float32 [D] the learned target's variances (coordinate order), ``None`` when the
            regulariser had no learned target (SIGReg, kappa 1) or the file predates the field.
        format: the file's schema version.

    Example:
        >>> import tempfile
        >>> from aniso_rl.training import make_world_model
        >>> model = make_world_model("smoke", action_dim=2)
        >>> path = Path(tempfile.mkdtemp()) / "model.pt"
        >>> _ = save_world_model(path, model, action_mean=torch.zeros(2), action_std=torch.ones(2), env="tworoom",
        ...                      env_id="aniso_envs/TwoRoom-v0", resolution=32, action_dim=2, frameskip=5,
        ...                      split_seed=3072, val_fraction=0.2, kappa=2.0)
        >>> model, record = load_world_model(path, env="tworoom", resolution=32)
        >>> record.frameskip, record.split_seed, record.kappa, record.config.image_size, record.model_class
        (5, 3072, 2.0, 32, 'lewm')
    """

    env: str
    env_id: str | None
    resolution: int
    action_dim: int
    frameskip: int
    history: int
    split_seed: int
    val_fraction: float
    action_mean: torch.Tensor
    action_std: torch.Tensor
    config: WorldModelConfig
    dataset: str | None = None
    dataset_fingerprint: dict[str, Any] | None = None
    kappa: float | None = None
    run_config: dict[str, Any] = field(default_factory=dict)
    model_class: str = _FORMAT_2_CLASS
    format: int = MODEL_FORMAT
    target_variances: torch.Tensor | None = None

    def data(self) -> dict[str, Any]:
        """The ``"data"`` record as stored in the file (JSON-able)."""
        return {k: getattr(self, k) for k in _DATA_FIELDS}


def dataset_fingerprint(meta: dict[str, Any]) -> dict[str, Any]:
    """What identifies a dataset without reading its rows (from its ``meta.json``)."""
    return {k: meta.get(k) for k in ("env_id", "seed", "num_episodes", "num_frames", "resolution")}


def dataset_identity(meta: dict[str, Any]) -> dict[str, Any]:
    """:func:`dataset_fingerprint` plus ``content``: a SHA-256 of the column checksums ``meta.json`` records
    (``None`` for a dataset written before checksums existed), so two datasets of the same counts and seed
    but other rows (another collection into the same folder) differ. Reads no rows."""
    import hashlib
    import json

    columns = (meta.get("checksums") or {}).get("columns")
    content = None if not columns else hashlib.sha256(json.dumps(columns, sort_keys=True).encode()).hexdigest()
    return {**dataset_fingerprint(meta), "content": content}


def save_world_model(
    path: str | os.PathLike,
    model: LatentWorldModel,
    *,
    action_mean: torch.Tensor,
    action_std: torch.Tensor,
    env: str,
    env_id: str | None,
    resolution: int,
    action_dim: int,
    frameskip: int,
    split_seed: int,
    val_fraction: float,
    dataset: str | os.PathLike | None = None,
    dataset_meta: dict[str, Any] | None = None,
    kappa: float | None = None,
    run_config: dict[str, Any] | None = None,
    target_variances: torch.Tensor | None = None,
) -> Path:
    """Atomically write ``model.pt`` (see the module docstring for the schema); returns the path.

    ``model``: an instance of a class registered in :data:`~aniso_rl.modules.WORLD_MODELS` (another is a
    ``ValueError`` before anything is written). ``target_variances``: the learned target's variances [D]
    (``GaussianTarget.variances()``), positive and finite, one per latent dim (else a ``ValueError``)."""
    model_class = world_model_name(model)
    if target_variances is not None:
        target_variances = torch.as_tensor(target_variances, dtype=torch.float32).detach().cpu().clone()
        dim = int(model.latent_dim)
        if tuple(target_variances.shape) != (dim,):
            raise ValueError(f"target_variances must be [{dim}] (one per latent dim), "
                             f"got {tuple(target_variances.shape)}")
        if not bool(torch.isfinite(target_variances).all()) or not bool((target_variances > 0).all()):
            raise ValueError("target_variances must be positive and finite")
    record = ModelRecord(
        env=str(env), env_id=env_id, resolution=int(resolution), action_dim=int(action_dim), frameskip=int(frameskip),
        history=int(model.history), split_seed=int(split_seed), val_fraction=float(val_fraction),
        action_mean=torch.as_tensor(action_mean, dtype=torch.float32).detach().cpu().clone(),
        action_std=torch.as_tensor(action_std, dtype=torch.float32).detach().cpu().clone(),
        config=model.config, dataset=None if dataset is None else str(dataset),
        dataset_fingerprint=None if dataset_meta is None else dataset_fingerprint(dataset_meta),
        kappa=None if kappa is None else float(kappa), run_config=run_config or {}, model_class=model_class,
        target_variances=target_variances,
    )
    payload = {
        "format": MODEL_FORMAT, "model_class": model_class, **model.checkpoint(), "action_mean": record.action_mean,
        "action_std": record.action_std, "data": record.data(),
        "kappa": record.kappa, "run_config": record.run_config, "target_variances": record.target_variances,
    }
    return save_checkpoint(payload, path)


def _record_from_file(ckpt: dict[str, Any], source: str) -> ModelRecord:
    """The :class:`ModelRecord` of a loaded ``model.pt`` dict; refuses other formats, missing fields and
    unregistered model classes."""
    fmt = ckpt.get("format", 1)  # format 1 files predate the "format" entry
    if fmt not in _READ_FORMATS:
        if isinstance(fmt, int) and fmt > MODEL_FORMAT:
            raise ModelFormatError(f"{source} is a model file of format {fmt}, newer than this aniso-rl "
                                   f"reads ({MODEL_FORMAT}): upgrade aniso-rl")
        raise ModelFormatError(
            f"{source} is a model file of format {fmt}, written before model files recorded their env, resolution "
            f"and training split (format {min(_READ_FORMATS)} on); it is refused rather than guessed. Retrain, or "
            "re-save its weights with what the model was trained with: model = LeWorldModel.from_checkpoint("
            "load_checkpoint(path)); save_world_model(new_path, model, action_mean=..., action_std=..., env=..., "
            "env_id=..., resolution=..., action_dim=..., frameskip=..., split_seed=..., val_fraction=...)")
    top = _TOP_FIELDS if fmt >= 3 else tuple(k for k in _TOP_FIELDS if k != "model_class")
    missing = [k for k in top if k not in ckpt]
    missing += [f"data.{k}" for k in _DATA_FIELDS if k not in (ckpt.get("data") or {})]
    if missing:
        raise ModelFormatError(f"{source}: model file of format {fmt} without {missing}")
    model_class = ckpt["model_class"] if fmt >= 3 else _FORMAT_2_CLASS
    if model_class not in WORLD_MODELS:
        raise ModelFormatError(f"{source} holds a world model of class {model_class!r}, which this aniso-rl does not "
                               f"know; registered world models: {list(WORLD_MODELS)} "
                               "(aniso_rl.modules.register_world_model adds one)")
    data = ckpt["data"]
    return ModelRecord(
        env=data["env"], env_id=data["env_id"], resolution=int(data["resolution"]), action_dim=int(data["action_dim"]),
        frameskip=int(data["frameskip"]), history=int(data["history"]), split_seed=int(data["split_seed"]),
        val_fraction=float(data["val_fraction"]), action_mean=ckpt["action_mean"], action_std=ckpt["action_std"],
        config=WORLD_MODELS[model_class].config_class(**ckpt["config"]), dataset=data["dataset"],
        dataset_fingerprint=data["dataset_fingerprint"], kappa=ckpt["kappa"], run_config=ckpt["run_config"],
        model_class=model_class, format=fmt, target_variances=ckpt.get("target_variances"),
    )


def check_model_matches(
    record: ModelRecord,
    *,
    env: str | None = None,
    resolution: int | None = None,
    action_dim: int | None = None,
    frameskip: int | None = None,
    dataset_meta: dict[str, Any] | None = None,
    split_seed: int | None = None,
    val_fraction: float | None = None,
    source: str = "model",
) -> None:
    """Raise :class:`ModelMismatchError` listing every field where ``record`` disagrees with its use.

    ``split_seed`` / ``val_fraction`` are compared only when ``dataset_meta`` is the training dataset
    (same fingerprint): on another dataset every episode is unseen anyway.
    """
    wanted = {"env": env, "resolution": resolution, "action_dim": action_dim, "frameskip": frameskip}
    problems = [f"{k}: the model was trained with {getattr(record, k)!r}, used with {v!r}"
                for k, v in wanted.items() if v is not None and getattr(record, k) != v]
    if dataset_meta is not None:
        if record.env_id and dataset_meta.get("env_id") and record.env_id != dataset_meta["env_id"]:
            problems.append(f"env_id: the model was trained on {record.env_id!r}, the dataset is "
                            f"{dataset_meta['env_id']!r}")
        if record.dataset_fingerprint == dataset_fingerprint(dataset_meta):
            if split_seed is not None and split_seed != record.split_seed:
                problems.append(f"split_seed: the training split used {record.split_seed!r}, the evaluation "
                                f"{split_seed!r} (its 'held-out' pairs would come from training episodes)")
            if val_fraction is not None and abs(float(val_fraction) - record.val_fraction) > 1e-12:
                problems.append(f"val_fraction: the training split used {record.val_fraction!r}, the "
                                f"evaluation {val_fraction!r} (its held-out set would overlap the training episodes)")
    if problems:
        raise ModelMismatchError(f"{source} does not match its use:\n  " + "\n  ".join(problems))


def load_world_model(
    path: str | os.PathLike, device: str | torch.device = "cpu", **expect
) -> tuple[LatentWorldModel, ModelRecord]:
    """The world model of a ``model.pt`` in eval mode on ``device``, and its :class:`ModelRecord`.

    The model is built by the class its ``model_class`` names (:data:`~aniso_rl.modules.WORLD_MODELS`;
    a format-2 file: :class:`~aniso_rl.modules.LeWorldModel`), with ``from_checkpoint``.

    Verifies the digest, that every parameter, buffer and action statistic is finite
    (:class:`~aniso_rl.training.CorruptCheckpointError` naming each tensor that is not) and that the
    file is of format :data:`MODEL_FORMAT` with every field (:class:`ModelFormatError` otherwise);
    ``expect`` (``env``, ``resolution``, ``action_dim``, ``frameskip``, ``dataset_meta``, ``split_seed``,
    ``val_fraction``) is checked with :func:`check_model_matches`. The record's tensors stay on the CPU.
    A ``device`` this machine lacks (``"cuda"`` without a GPU) is a ``ValueError`` before the file is read.
    """
    device = check_device(device)
    ckpt = load_checkpoint(path, map_location="cpu")
    if "config" not in ckpt or "state_dict" not in ckpt:
        raise ModelFormatError(f"{path} is not a world-model file (no 'config' / 'state_dict')")
    stats = {k: ckpt[k] for k in ("action_mean", "action_std", "target_variances")
             if isinstance(ckpt.get(k), torch.Tensor)}
    check_finite_tensors({**ckpt["state_dict"], **stats}, str(path), error=CorruptCheckpointError)
    record = _record_from_file(ckpt, str(path))
    if expect:
        check_model_matches(record, source=str(path), **expect)
    return WORLD_MODELS[record.model_class].from_checkpoint(ckpt).to(device).eval(), record
