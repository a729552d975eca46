"""Refuse a dataset that does not belong to the run: env, resolution, action / state dims vs ``meta.json``.

Why: nothing tied a run to its data, so ``env=pusht`` trained on a TwoRoom dataset with rc=0, and a
TwoRoom model evaluated on PushT data printed ``success 0.0 %``. Training and evaluation call
:func:`check_dataset_compatible` with what they expect; every differing field is listed at once.

Env names are compared canonically (:func:`canonical_env_name`): ``"tworoom"``, ``"TwoRoom"`` and
``"aniso_envs/TwoRoom-v0"`` (what collection records as ``env_id``) are the same env, as are
``"pkg.module:my/Env-v0"`` (gymnasium's import-then-make form) and ``"my/Env-v0"``.
"""

from __future__ import annotations

import logging
import os
from typing import Any

from aniso_rl.envs.factory import short_env_name

logger = logging.getLogger(__name__)

__all__ = ["DatasetMismatchError", "canonical_env_name", "check_dataset_compatible"]


class DatasetMismatchError(ValueError):
    """The dataset was recorded for another env / resolution / action or state size than the run's.

    Attributes:
        differences: ``{field: (expected, found)}`` of every differing field.
    """

    def __init__(self, message: str, differences: dict[str, tuple[Any, Any]]):
        super().__init__(message)
        self.differences = differences


def canonical_env_name(name: str) -> str:
    """One spelling per env: the short name of an aniso_envs env, else the gymnasium id, lower-cased.

    Examples:
        >>> canonical_env_name("aniso_envs/TwoRoom-v0"), canonical_env_name("TwoRoom")
        ('tworoom', 'tworoom')
        >>> canonical_env_name("tests.data.fake_env:aniso_fake/Point-v0")
        'aniso_fake/point-v0'
    """
    name = str(name).rsplit(":", 1)[-1]  # gymnasium's "module:EnvId": the module only registers the id
    return short_env_name(name).lower()


def _meta_of(dataset) -> tuple[dict[str, Any], str]:
    from aniso_rl.data.storage import OfflineDataset, load_dataset

    if isinstance(dataset, OfflineDataset):
        return dataset.meta, str(dataset.path)
    if isinstance(dataset, dict):
        return dataset, "the dataset"
    if isinstance(dataset, (str, os.PathLike)):
        ds = load_dataset(dataset, verify=False)
        return ds.meta, str(ds.path)
    raise TypeError(f"dataset must be an OfflineDataset, its directory or its meta dict, got {type(dataset).__name__}")


def _column_dim(meta: dict[str, Any], column: str) -> int | None:
    shape = meta.get("columns", {}).get(column, {}).get("shape")
    return int(shape[0]) if shape is not None and len(shape) == 1 else None


def check_dataset_compatible(
    dataset,
    *,
    env_name: str | None = None,
    resolution: int | None = None,
    action_dim: int | None = None,
    state_dim: int | None = None,
    proprio_dim: int | None = None,
) -> None:
    """Raise :class:`DatasetMismatchError` unless the dataset matches every field that is given.

    Args:
        dataset: an :class:`~aniso_rl.data.storage.OfflineDataset`, its directory, or its ``meta`` dict.
        env_name: expected env (short name or gymnasium id; compared with :func:`canonical_env_name`).
        resolution: expected stored image side (``meta["resolution"]``, the pixels' ``H = W``).
        action_dim: expected action size ``A`` (``meta["action_dim"]``, the ``action [N, A]`` column).
        state_dim, proprio_dim: expected ``state [N, S]`` / ``proprio [N, P]`` sizes.

    A field the dataset does not record (an HDF5 import without ``env_name``; ``None`` arguments are
    not checked) cannot be compared: it is skipped with a logged warning, not an error.

    Raises:
        DatasetMismatchError: (a ``ValueError``) listing ``field: expected X, found Y`` for each mismatch.

    Examples:
        >>> meta = {"env_name": "tworoom", "env_id": "aniso_envs/TwoRoom-v0", "resolution": 64, "action_dim": 2}
        >>> check_dataset_compatible(meta, env_name="tworoom", resolution=64, action_dim=2)
        >>> try:
        ...     check_dataset_compatible(meta, env_name="pusht", resolution=32)
        ... except DatasetMismatchError as err:
        ...     print(err)  # doctest: +NORMALIZE_WHITESPACE
        the dataset does not match this run: env: expected 'pusht', found 'tworoom'
        (aniso_envs/TwoRoom-v0); resolution: expected 32, found 64
    """
    meta, where = _meta_of(dataset)
    found_env = meta.get("env_id") or meta.get("env_name")
    found_res = meta.get("resolution")
    if found_res is None:
        pixel_shape = meta.get("columns", {}).get("pixels", {}).get("shape")
        found_res = pixel_shape[0] if pixel_shape else None
    found_action = meta.get("action_dim", _column_dim(meta, "action"))
    found_state = meta.get("state_dim", _column_dim(meta, "state"))
    found_proprio = meta.get("proprio_dim", _column_dim(meta, "proprio"))

    differences: dict[str, tuple[Any, Any]] = {}
    shown: list[str] = []
    unknown: list[str] = []
    if env_name is not None:
        if found_env is None:
            unknown.append("env")
        elif canonical_env_name(env_name) != canonical_env_name(found_env):
            differences["env"] = (env_name, found_env)
            found_short = meta.get("env_name") or canonical_env_name(found_env)
            detail = f" ({found_env})" if found_env != found_short else ""
            shown.append(f"env: expected {env_name!r}, found {found_short!r}{detail}")
    for field, expected, found in (
        ("resolution", resolution, found_res),
        ("action_dim", action_dim, found_action),
        ("state_dim", state_dim, found_state),
        ("proprio_dim", proprio_dim, found_proprio),
    ):
        if expected is None:
            continue
        if found is None:
            unknown.append(field)
        elif int(expected) != int(found):
            differences[field] = (int(expected), int(found))
            shown.append(f"{field}: expected {int(expected)}, found {int(found)}")
    if unknown:
        logger.warning("%s does not record %s: not checked against this run", where, ", ".join(unknown))
    if differences:
        raise DatasetMismatchError(f"{where} does not match this run: " + "; ".join(shown), differences)
