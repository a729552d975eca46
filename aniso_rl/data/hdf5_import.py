"""Import LeWM / stable-worldmodel HDF5 datasets into our memmap dataset format, streaming.

The reference layout is one ``.h5`` file of flat rows: a dataset per column with ``N`` rows
(``"pixels"`` ``N x 224 x 224 x 3`` uint8 (or ``N x 3 x H x W``), ``"action"`` ``N x A`` with NaN on
the last row of every episode, ``"proprio"``, ``"state"``, plus env-specific columns) and two
per-episode arrays, ``"ep_len"`` and ``"ep_offset"`` (first row of each episode). That is the same
row convention as ours (storage.py), so the import copies columns and adds ``"episode"`` / ``"step"``.

Memory stays bounded: rows are read in groups of whole episodes of about ``chunk_rows`` rows; each group
becomes one shard (so an interrupted import resumes), and the shards are concatenated at the end.
Reading 1-2 M frames of 224 px costs ~150-300 GB of memory if loaded whole, hence the streaming.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from aniso_rl.data.frames import PixelStorage
from aniso_rl.data.storage import (
    OfflineDataset, finalize_dataset, load_dataset, plan_storage_entry, prepare_dataset_dir, write_shard,
)
from aniso_rl.envs.pixels import resize_uint8_pixels
from aniso_rl.validation import check_int, check_resolution

logger = logging.getLogger(__name__)

__all__ = ["import_lewm_hdf5"]

EPISODE_ARRAYS = ("ep_len", "ep_offset")
RESERVED = ("episode", "step")


def _import_h5py():
    try:
        import h5py
    except ImportError as err:  # optional dependency
        raise ImportError(
            "importing HDF5 datasets needs h5py, which is an optional extra: pip install 'aniso-rl[hdf5]'"
        ) from err
    try:  # the reference files may be compressed with filters (blosc, ...) that hdf5plugin registers
        import hdf5plugin  # noqa: F401
    except ImportError:
        pass
    return h5py


def _episode_groups(offsets: np.ndarray, lengths: np.ndarray, chunk_rows: int) -> list[np.ndarray]:
    """Episode indices (in row order) grouped into runs of about ``chunk_rows`` rows (whole episodes)."""
    groups, current, rows = [], [], 0
    for i in np.argsort(offsets, kind="stable"):
        current.append(i)
        rows += int(lengths[i])
        if rows >= chunk_rows:
            groups.append(np.asarray(current))
            current, rows = [], 0
    if current:
        groups.append(np.asarray(current))
    return groups


def _read_rows(ds, offsets: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Rows of the given episodes (in the given order) of one HDF5 column; one slice when contiguous."""
    first, last = int(offsets[0]), int(offsets[-1] + lengths[-1])
    if np.array_equal(offsets[1:], offsets[:-1] + lengths[:-1]):
        return ds[first:last]
    return np.concatenate([ds[int(o) : int(o + n)] for o, n in zip(offsets, lengths)])


def import_lewm_hdf5(
    h5_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    chunk_rows: int = 1024,
    resolution: int | None = None,
    env_name: str | None = None,
    columns: list[str] | None = None,
    overwrite: bool = False,
    progress: bool = True,
    pixel_storage: PixelStorage | str | None = None,
) -> OfflineDataset:
    """Convert a reference HDF5 dataset into a dataset directory at ``out_dir`` (see storage.py).

    Args:
        h5_path: the ``.h5`` file (flat rows + ``ep_len`` / ``ep_offset``).
        out_dir: output dataset directory.
        chunk_rows: rows read per step (rounded up to whole episodes); bounds the memory used.
        resolution: if given (>= ``MIN_RESOLUTION`` = 16), pixels are resized once here (bilinear,
            antialiased) to this side, e.g. 64 for the cpu preset, instead of at every sampled batch.
        env_name: recorded in ``meta.json`` (e.g. ``"pusht"``), which
            :func:`~aniso_rl.data.check_dataset_compatible` compares with the run's env.
        columns: row columns to import (default: every numeric one with ``N`` rows). ``"pixels"`` and
            ``"action"`` are required.
        overwrite: replace an existing dataset written with different arguments.
        progress: tqdm bar over rows.
        pixel_storage: how frames are stored (``None``: zstd chunks, as every new dataset; ``"raw"``).

    Episode ids are the episodes' ranks in row order (their index in ``ep_len`` for files written in
    order, as the reference writer does); ``"step"`` counts rows inside each episode. Actions are stored
    as float32; other columns keep their dtype; text columns are skipped (logged).

    Raises:
        ImportError: h5py is missing (the ``hdf5`` extra).
        ValueError: ``ep_len`` / ``ep_offset`` missing or inconsistent, or no ``pixels`` / ``action``.

    Examples:
        >>> ds = import_lewm_hdf5("pusht_expert.h5", "data/pusht_ref_64", resolution=64)  # doctest: +SKIP
    """
    h5py = _import_h5py()
    storage = PixelStorage.parse(pixel_storage)
    h5_path = Path(h5_path)
    if not h5_path.is_file():
        raise FileNotFoundError(f"no HDF5 file at {h5_path}")
    chunk_rows = check_int("chunk_rows", chunk_rows, 1)
    resolution = check_resolution("resolution", resolution, allow_none=True)
    with h5py.File(h5_path, "r") as f:
        for name in EPISODE_ARRAYS:
            if name not in f:
                raise ValueError(f"{h5_path} has no {name!r} array: not the LeWM / stable-worldmodel layout")
        lengths = np.asarray(f["ep_len"][:], dtype=np.int64)
        offsets = np.asarray(f["ep_offset"][:], dtype=np.int64)
        if lengths.shape != offsets.shape or lengths.ndim != 1 or lengths.size == 0:
            raise ValueError(f"{h5_path}: ep_len {lengths.shape} and ep_offset {offsets.shape} must be equal 1-D")
        if "pixels" not in f or "action" not in f:
            raise ValueError(f"{h5_path} must hold 'pixels' and 'action' columns, has {sorted(f.keys())}")
        n_rows = f["action"].shape[0]
        order = np.argsort(offsets, kind="stable")
        ends = offsets[order] + lengths[order]
        if (lengths < 1).any() or offsets.min() < 0 or ends.max() > n_rows or (offsets[order][1:] < ends[:-1]).any():
            raise ValueError(f"{h5_path}: episodes overlap or reach past the {n_rows} rows")
        names = columns if columns is not None else [k for k in f.keys() if k not in EPISODE_ARRAYS]
        selected = []
        for name in names:
            ds = f[name]
            if not isinstance(ds, h5py.Dataset) or ds.ndim == 0 or ds.shape[0] != n_rows:
                logger.info("skipping %r: not a per-row dataset", name)
                continue
            if ds.dtype.kind not in "biuf":
                logger.warning("skipping column %r of dtype %s (only numeric columns are imported)", name, ds.dtype)
                continue
            if name in RESERVED:
                logger.warning("skipping column %r: the importer writes its own %r", name, name)
                continue
            selected.append(name)
        for required in ("pixels", "action"):
            if required not in selected:
                raise ValueError(f"{h5_path}: column {required!r} is missing or not numeric")
        pixel_shape = f["pixels"].shape[1:]
        stat = h5_path.stat()

    chw = len(pixel_shape) == 3 and pixel_shape[0] == 3 and pixel_shape[-1] != 3
    if len(pixel_shape) != 3 or (pixel_shape[-1] != 3 and not chw):
        raise ValueError(f"{h5_path}: pixels must be N x H x W x 3 or N x 3 x H x W, got rows of {pixel_shape}")
    stored_side = int(pixel_shape[1] if chw else pixel_shape[0])
    plan = {
        "kind": "hdf5_import",
        "source": str(h5_path.resolve()),
        "source_size": stat.st_size,
        "source_mtime": int(stat.st_mtime),
        "chunk_rows": int(chunk_rows),
        "resolution": resolution,
        "columns": selected,
        **plan_storage_entry(storage),
    }
    done = prepare_dataset_dir(out_dir, plan, overwrite=overwrite)
    if done is None:
        return load_dataset(out_dir)

    groups = _episode_groups(offsets, lengths, chunk_rows)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)  # episode id = rank in row order (non-decreasing rows)
    from tqdm.auto import tqdm

    bar = tqdm(total=int(lengths.sum()), unit="row", disable=not progress, desc=h5_path.name)
    try:
        with h5py.File(h5_path, "r") as f:
            for index, group in enumerate(groups):
                n = int(lengths[group].sum())
                if index in done:
                    bar.update(n)
                    continue
                rows = _read_group(f, selected, offsets[group], lengths[group], rank[group], chw, resolution)
                write_shard(out_dir, index, rows, pixel_storage=storage)
                bar.update(n)
    finally:
        bar.close()
    meta: dict[str, Any] = {
        "env_name": env_name,
        "env_id": None,
        "resolution": int(resolution) if resolution is not None else stored_side,
        "policy": "imported",
        "seed": None,
        "source": str(h5_path.resolve()),
        "source_resolution": stored_side,
    }
    return finalize_dataset(out_dir, len(groups), meta, plan=plan)


def _read_group(f, columns, offsets, lengths, episode_ids, chw: bool, resolution: int | None) -> TensorDict:
    n = int(lengths.sum())
    data = {}
    for name in columns:
        value = torch.from_numpy(np.ascontiguousarray(_read_rows(f[name], offsets, lengths)))
        if name == "pixels":
            if value.dtype != torch.uint8:
                raise ValueError(f"pixels must be uint8, got {value.dtype}")
            if chw:
                value = value.permute(0, 2, 3, 1).contiguous()
            if resolution is not None:
                # sub-batches: one float copy of 1024 frames at 224 px would take ~600 MB
                value = torch.cat([resize_uint8_pixels(value[i : i + 128], resolution) for i in range(0, n, 128)])
        elif name == "action":
            value = value.to(torch.float32)
        data[name] = value
    data["episode"] = torch.from_numpy(np.repeat(episode_ids.astype(np.int64), lengths))
    data["step"] = torch.from_numpy(np.concatenate([np.arange(k, dtype=np.int64) for k in lengths]))
    return TensorDict(data, batch_size=[n])
