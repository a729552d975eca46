"""Flat-row offline datasets stored as a TensorDict memmap directory, written atomically shard by shard.

Layout of a dataset directory::

    out_dir/
      rows/         TensorDict memmap, batch [N] (one row per frame, episodes contiguous, in order)
      meta.json     env id, resolution, action / state / proprio dims, policy, seed, counts, per-dimension
                    action mean/std, columns (dtype, shape) and "checksums": a SHA-256 per column file
                    and one per meta.json field
      COMPLETE      marker, written last: only a directory holding it loads
      _shards/      while writing: plan.json + shard_00000/ ... (each renamed into place when finished)

Rows (the reference LeWM layout): row ``t`` of an episode holds observation ``o_t`` and the action
``a_t`` taken from it; an episode with ``L`` actions has ``L + 1`` rows and its last row's action is
NaN (there is no action after the final observation). The NaN *is* the validity mask: ``valid =
action.isfinite().all(-1)``; statistics skip these rows and the clip transform maps them to 0.

===============  ==============  ==========================================================
key              dtype / shape   meaning
===============  ==============  ==========================================================
"pixels"         uint8 [N,H,W,3] rendered frame
"action"         float32 [N,A]   raw action from this frame (NaN on each episode's last row)
"state"          float64 [N,S]   full simulator state (``env.set_state``)
"proprio"        float64 [N,P]   proprioception
"goal_state"     float64 [N,G]   success target (``env.set_goal_state``)
"is_success"     bool [N]        success test at this frame (collected data only)
"episode"        int64 [N]       episode id, 0..E-1 (SliceSampler ``traj_key``)
"step"           int64 [N]       index of the row inside its episode
===============  ==============  ==========================================================

Atomicity (why: collections take hours and get interrupted): workers write each shard into
``shard_k.tmp`` and rename it to ``shard_k`` when its files are written, so a shard directory that
exists is finished. :func:`finalize_dataset` concatenates the shards into ``rows.tmp``, renames it to
``rows``, writes ``meta.json`` and only then ``COMPLETE``. A crash at any point leaves no ``COMPLETE``;
a rerun with the same plan skips the finished shards (resume), a different plan is refused unless
``overwrite=True`` (clean restart). The single files (the plan, ``meta.json``, ``COMPLETE``) are written
atomically and fsync'ed (:mod:`aniso_rl.files`); the column data is not fsync'ed, so this guards against
killed processes, not power loss. Shards are deleted only after ``COMPLETE`` (so a crash while
concatenating loses nothing), which needs about twice the dataset's size on disk for a moment; the free
space is checked before each memmap is created and its blocks are reserved (memmap_io.py), so a full
disk is an ``OSError`` naming the sizes, never a ``Bus error``.

Integrity (why: a deleted column file loaded and failed later as ``AttributeError``; overwritten pixel
bytes went unnoticed; an edited ``action_std`` of 0 or NaN, ``seed`` or ``num_episodes`` loaded
silently): :func:`load_dataset` checks that every column listed in ``meta.json`` exists with its
recorded dtype, shape and file size (:class:`CorruptDatasetError` names the column) and that the values
that can be checked for free are sane (``num_episodes`` is the episode column's count, ``action_mean`` /
``action_std`` have ``A`` finite entries and the std's are >= 0, ``resolution`` is a positive integer,
the pixels' height); with ``verify=True`` (the default) also that each ``meta.json`` field still has the
SHA-256 recorded at finalize (the field is named) and each column file its SHA-256 (:func:`verify_dataset`;
~1 s per 1.4 GB, see checksums.py). Datasets written before a checksum existed load with a logged warning
when verification is asked: format 1 (no checksums) and format 2 (column checksums, none of the
``meta.json`` values, which then get the sanity checks only); recollecting (``overwrite=True``) adds them.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from aniso_rl.data.checksums import ALGORITHM, column_file, column_name, file_digest, meta_digests
from aniso_rl.data.frames import (
    FRAME_FILES, FRAMES_DIR, RAW, CompressedFrames, PixelStorage, concat_frames, encode_frames, frames_nbytes,
    save_frames,
)
from aniso_rl.data.memmap_io import empty_memmap, ensure_free_space, memmap_nbytes
from aniso_rl.files import atomic_write_text
from aniso_rl.folder_lock import LOCK_FILE

logger = logging.getLogger(__name__)

__all__ = [
    "FORMAT_VERSION",
    "IncompleteDatasetError",
    "CorruptDatasetError",
    "OfflineDataset",
    "load_dataset",
    "verify_dataset",
    "is_complete",
    "prepare_dataset_dir",
    "write_shard",
    "finished_shards",
    "finalize_dataset",
    "action_statistics",
    "plan_storage_entry",
    "pixel_storage_of",
]

# 1: rows + meta.json with columns. 2: + "checksums" (a SHA-256 per column file) and state/proprio dims.
# 3: + checksums["meta"] (a SHA-256 per meta.json field: action statistics, seed, counts...).
# 4: + "pixel_storage" (raw, or zstd chunks in frames/: frames.py) and checksums["frames"].
FORMAT_VERSION = 4
COMPLETE = "COMPLETE"
META = "meta.json"
ROWS = "rows"
SHARDS = "_shards"
PLAN = "plan.json"
SHARD_STORAGE = "storage.json"


class IncompleteDatasetError(RuntimeError):
    """The directory is not a complete dataset (interrupted or still running collection, or corrupt)."""


class CorruptDatasetError(IncompleteDatasetError):
    """A dataset marked complete whose files disagree with its ``meta.json``.

    A column file is missing, has another dtype / shape / size than recorded, or (:func:`verify_dataset`)
    bytes that no longer hash to the recorded checksum; or a ``meta.json`` value is not sane or
    (``verify``) was changed after the dataset was written. The message names every such column or
    field. A subclass of :class:`IncompleteDatasetError`, so code that refuses incomplete datasets
    refuses these too.
    """


@dataclass
class OfflineDataset:
    """A loaded dataset: memory-mapped rows ``[N]`` plus its metadata.

    Attributes:
        path: the dataset directory.
        rows: TensorDict ``[N]`` of memory-mapped tensors (copy-on-write: writes never reach the files).
        meta: the parsed ``meta.json``.

    Examples:
        >>> ds = load_dataset("data/tworoom_64")  # doctest: +SKIP
        >>> ds.pixels.shape, ds.num_episodes  # doctest: +SKIP
        (torch.Size([N, 64, 64, 3]), E)
    """

    path: Path
    rows: TensorDict
    meta: dict[str, Any]
    _bounds: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = field(default=None, repr=False)
    frames: CompressedFrames | None = field(default=None, repr=False)

    @property
    def pixel_storage(self) -> PixelStorage:
        """How the frames are stored (``meta.json`` ``"pixel_storage"``; raw before format 4)."""
        return pixel_storage_of(self.meta)

    @property
    def pixels(self) -> torch.Tensor | CompressedFrames:
        """uint8 ``[N, H, W, 3]``: the memmapped column (raw) or a :class:`CompressedFrames` reader.

        Both take ``pixels[rows]`` (int, slice, LongTensor) and ``pixels.index_select(0, rows)``;
        read frames through this property, not ``rows["pixels"]`` (absent when compressed).
        """
        return self.frames if self.frames is not None else self.rows["pixels"]

    def __len__(self) -> int:
        return self.rows.shape[0]

    @property
    def num_frames(self) -> int:
        return self.rows.shape[0]

    @property
    def num_episodes(self) -> int:
        return int(self.meta["num_episodes"])

    @property
    def action_mean(self) -> torch.Tensor:
        """float32 ``[A]``, over the valid (non-NaN) actions."""
        return torch.tensor(self.meta["action_mean"], dtype=torch.float32)

    @property
    def action_std(self) -> torch.Tensor:
        """float32 ``[A]`` (population std), over the valid (non-NaN) actions."""
        return torch.tensor(self.meta["action_std"], dtype=torch.float32)

    def episode_bounds(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(episode_ids [E], first_row [E], length [E])`` (int64), in row order."""
        if self._bounds is None:
            ids, counts = torch.unique_consecutive(self.rows["episode"], return_counts=True)
            offsets = torch.cumsum(counts, 0) - counts
            self._bounds = (ids.long(), offsets.long(), counts.long())
        return self._bounds

    def read(self, start: int | None = None, stop: int | None = None) -> TensorDict:
        """Rows ``[start:stop]`` with every column, pixels decoded when compressed (a copy, in memory).

        Examples:
            >>> load_dataset("data/tworoom_64").read(0, 10)["pixels"].shape  # doctest: +SKIP
            torch.Size([10, 64, 64, 3])
        """
        rows = self.rows[start:stop].clone()
        if self.frames is not None:
            rows.set("pixels", self.frames[start:stop])
        return rows

    def episode(self, episode_id: int) -> TensorDict:
        """The rows ``[L + 1]`` of one episode (a copy, pixels included)."""
        ids, offsets, lengths = self.episode_bounds()
        where = (ids == int(episode_id)).nonzero()
        if where.numel() == 0:
            raise KeyError(f"episode {episode_id} is not in {self.path}")
        i = int(where[0, 0])
        start = int(offsets[i])
        return self.read(start, start + int(lengths[i]))


def pixel_storage_of(meta: dict[str, Any]) -> PixelStorage:
    """The :class:`PixelStorage` a ``meta.json`` records (none before format 4: raw)."""
    record = meta.get("pixel_storage")
    return PixelStorage.from_json(None if record is None else
                                  {k: v for k, v in record.items() if k in ("codec", "level", "chunk_frames")})


def is_complete(path: str | os.PathLike) -> bool:
    return (Path(path) / COMPLETE).is_file()


def load_dataset(path: str | os.PathLike, verify: bool = True) -> OfflineDataset:
    """Open a complete dataset directory (memory-mapped; only ``verify`` reads the files).

    Args:
        path: the dataset directory.
        verify: also check every column file against the SHA-256 recorded at finalize
            (:func:`verify_dataset`). Measured cost: ~1 s per 1.4 GB in the page cache (a 2,000-episode
            64 px TwoRoom dataset: see checksums.py / the CHANGELOG); ``False`` skips it and keeps the
            structural checks (columns, dtypes, shapes, file sizes), which read no data.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        IncompleteDatasetError: no ``COMPLETE`` marker (interrupted / running collection).
        CorruptDatasetError: marked complete, but ``meta.json`` or a column file is unreadable, missing,
            of another dtype / shape / size than ``meta.json`` records, a ``meta.json`` value fails its
            sanity check, or (``verify``) a ``meta.json`` field or column file changed since it was written.

    Examples:
        >>> ds = load_dataset("data/tworoom_64")  # doctest: +SKIP
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no dataset at {path}")
    if not is_complete(path):
        hint = (
            " It holds unfinished shards: rerun the same collection (recipes/collect_data.py or "
            "collect_dataset) to resume it."
            if (path / SHARDS).is_dir()
            else ""
        )
        raise IncompleteDatasetError(
            f"{path} is not a complete dataset (no {COMPLETE} marker: the collection or import was "
            f"interrupted, is still running, or this is not a dataset directory).{hint}"
        )
    try:
        meta = json.loads((path / META).read_text())
    except (OSError, ValueError) as err:
        raise CorruptDatasetError(f"{path} is marked complete but its {META} cannot be read: {err}") from err
    if not isinstance(meta, dict):
        raise CorruptDatasetError(f"{path / META} holds a JSON {type(meta).__name__}, not the object (field: value) "
                                  "of a dataset's meta.json")
    _check_column_files(path, meta)  # before load_memmap: a missing file would silently drop the column
    frames = _open_frames(path, meta)
    try:
        rows = TensorDict.load_memmap(path / ROWS, mode="r")
    except (OSError, ValueError, KeyError, RuntimeError) as err:
        raise CorruptDatasetError(f"{path} is marked complete but its rows cannot be read: {err}") from err
    if rows.batch_dims != 1 or rows.shape[0] != meta.get("num_frames"):
        raise CorruptDatasetError(
            f"{path}: rows have shape {tuple(rows.shape)} but meta.json says {meta.get('num_frames')} frames"
        )
    _check_columns(path, meta, rows)
    bounds = _check_meta_values(path, meta, rows)
    if verify:
        _verify_checksums(path, meta)
    return OfflineDataset(path=path, rows=rows, meta=meta, _bounds=bounds, frames=frames)


def _row_columns(meta: dict[str, Any]) -> dict[str, Any]:
    """The columns stored as memmaps in ``rows/`` (all but a compressed ``"pixels"``)."""
    columns = meta["columns"]
    if pixel_storage_of(meta).compressed:
        return {name: info for name, info in columns.items() if name != "pixels"}
    return columns


def _open_frames(path: Path, meta: dict[str, Any]) -> CompressedFrames | None:
    """The compressed pixels' reader, after checking its files against ``meta.json`` (None when raw)."""
    try:
        storage = pixel_storage_of(meta)
    except (ValueError, TypeError) as err:
        raise CorruptDatasetError(f"{path}: {META} 'pixel_storage' is {_short(meta.get('pixel_storage'))}: "
                                  f"{err}") from err
    if not storage.compressed:
        return None
    info = meta["columns"].get("pixels")
    folder = path / FRAMES_DIR
    missing = [name for name in FRAME_FILES if not (folder / name).is_file()]
    if info is None or missing:
        raise CorruptDatasetError(f"{path} is marked complete but its compressed frames are damaged: "
                                  + (f"{FRAMES_DIR}/{missing[0]} is missing" if missing
                                     else f"{META} lists no pixels column"))
    recorded = meta["pixel_storage"].get("bytes")
    size = (folder / FRAME_FILES[0]).stat().st_size
    try:
        end = frames_nbytes(folder)
        if size != end or (recorded is not None and size != recorded):
            raise ValueError(f"{FRAMES_DIR}/ holds {size} bytes, its index ends at {end} bytes and {META} records "
                             f"{recorded} bytes")
        frames = CompressedFrames(folder, tuple(info["shape"]))
    except (OSError, ValueError, IndexError) as err:
        raise CorruptDatasetError(f"{path}: its compressed frames are damaged: {err}") from err
    if len(frames) != meta.get("num_frames"):
        raise CorruptDatasetError(f"{path}: {FRAMES_DIR}/ holds {len(frames)} frames, "
                                  f"{META} says {meta.get('num_frames')}")
    return frames


def verify_dataset(dataset: OfflineDataset | str | os.PathLike) -> list[str]:
    """Check ``meta.json``'s fields and every column file against the checksums recorded at finalize.

    Reads every byte (SHA-256, 8 MiB at a time): ~1 s per 1.4 GB when the files are in the page cache,
    the disk's read speed otherwise. Returns the names of the verified columns; a dataset written
    before checksums existed (format 1) has none: a warning is logged and ``[]`` returned. One of
    format 2 has column checksums but none of its ``meta.json`` values: a warning is logged.

    Raises:
        CorruptDatasetError: naming each ``meta.json`` field that was changed, added or removed, or
            each column whose bytes changed (and the structural errors of :func:`load_dataset`).

    Examples:
        >>> verify_dataset("data/tworoom_64")  # doctest: +SKIP
        ['action', 'episode', 'goal_state', 'is_success', 'pixels', 'proprio', 'state', 'step']
    """
    path = Path(dataset.path if isinstance(dataset, OfflineDataset) else dataset)
    meta = load_dataset(path, verify=False).meta  # the structural checks first: files exist, sizes match
    return _verify_checksums(path, meta)


def _verify_checksums(path: Path, meta: dict[str, Any]) -> list[str]:
    sums = meta.get("checksums")
    if not sums:
        logger.warning(
            "%s has no checksums (format %s, written before they were recorded): its content cannot be "
            "verified; recollect it (overwrite=True) to get them",
            path, meta.get("format_version"),
        )
        return []
    algorithm = sums.get("algorithm", ALGORITHM)
    _verify_meta(path, meta, sums.get("meta"), algorithm)
    start, changed, total = time.perf_counter(), [], 0
    compressed = pixel_storage_of(meta).compressed
    # (column, file, recorded digest): the memmap columns, then a compressed pixels' frame files (their
    # "pixels" column digest is of the decoded frames: the frame files are far cheaper to check)
    files = [(name, column_file(path / ROWS, name), expected) for name, expected in sums["columns"].items()
             if not (compressed and name == "pixels")]
    files += [("pixels", path / FRAMES_DIR / name, expected) for name, expected in sums.get("frames", {}).items()]
    for name, file, expected in files:
        where = file.relative_to(path)
        if not file.is_file():
            changed.append(f"{name!r} ({where} is missing)")
            continue
        total += file.stat().st_size
        found = file_digest(file, algorithm)
        if found != expected:
            changed.append(f"{name!r} ({where}: {algorithm} {found[:12]}..., recorded {expected[:12]}...)")
    seconds = time.perf_counter() - start
    logger.info("verified %s: %d columns, %.1f MB in %.2f s", path, len(sums["columns"]), total / 1e6, seconds)
    if changed:
        raise CorruptDatasetError(
            f"{path}: the content of column{'s' if len(changed) > 1 else ''} {', '.join(changed)} changed "
            "since the dataset was written (checksum mismatch); restore the files or recollect the dataset "
            "(overwrite=True)"
        )
    return sorted(set(sums["columns"]) | ({"pixels"} if sums.get("frames") else set()))


def _verify_meta(path: Path, meta: dict[str, Any], recorded: dict[str, str] | None, algorithm: str) -> None:
    """Each ``meta.json`` field (but the checksums) still hashes to its digest recorded at finalize."""
    if recorded is None:
        logger.warning(
            "%s: its %s values have no checksum (format %s, written before they were recorded): its action "
            "statistics, seed and counts get the sanity checks only; recollect it (overwrite=True) to get them",
            path, META, meta.get("format_version"),
        )
        return
    found = meta_digests(meta, algorithm)
    changed = [name for name in sorted(set(found) & set(recorded)) if found[name] != recorded[name]]
    problems = [f"{name!r} (now {_short(meta[name])})" for name in changed]
    problems += [f"{name!r} (added)" for name in sorted(set(found) - set(recorded))]
    problems += [f"{name!r} (removed)" for name in sorted(set(recorded) - set(found))]
    if problems:
        raise CorruptDatasetError(
            f"{path}: {META} field{'s' if len(problems) > 1 else ''} {', '.join(problems)} changed since the dataset "
            f"was written (checksum mismatch); restore {META} or recollect the dataset (overwrite=True)"
        )


def _short(value: Any, limit: int = 60) -> str:
    text = json.dumps(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_meta_values(path: Path, meta: dict[str, Any], rows: TensorDict):
    """The free sanity checks of ``meta.json``'s values; returns the episode bounds (computed for the count).

    ``num_episodes`` must be the episode column's count, ``action_dim`` / ``action_mean`` / ``action_std``
    the action column's size, with finite entries and std's >= 0, ``resolution`` (when recorded) a positive
    integer equal to the pixels' height. A std of 0 is what :func:`action_statistics` gives a constant
    action dimension (a dataset with one valid action has only such dimensions); the replay floors it at
    1e-6, so it is accepted here, and only the checksum (``verify``) tells an edited 0 from a computed one.
    """
    problems = []
    columns = meta["columns"]
    action_shape = columns.get("action", {}).get("shape")
    action_dim = int(action_shape[-1]) if action_shape else None
    if "action_dim" in meta and action_dim is not None and meta["action_dim"] != action_dim:
        problems.append(f"'action_dim' is {_short(meta['action_dim'])}, the action column has {action_dim}")
    for name, nonnegative in (("action_mean", False), ("action_std", True)) if action_dim is not None else ():
        value = meta.get(name)
        ok = (isinstance(value, list) and len(value) == action_dim
              and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                      and (v >= 0 or not nonnegative) for v in value))
        if not ok:
            want = "finite numbers >= 0" if nonnegative else "finite numbers"
            problems.append(f"{name!r} is {_short(value)}, not {action_dim} {want}")
    resolution = meta.get("resolution")
    pixel_shape = columns.get("pixels", {}).get("shape")
    if resolution is not None:
        if not _is_int(resolution) or resolution < 1:
            problems.append(f"'resolution' is {_short(resolution)}, not a positive integer")
        elif pixel_shape and len(pixel_shape) == 3 and resolution != pixel_shape[0]:
            problems.append(f"'resolution' is {resolution}, the pixels are {pixel_shape[0]} px high")
    bounds = None
    if "episode" in columns:
        ids, counts = torch.unique_consecutive(torch.as_tensor(rows["episode"]), return_counts=True)
        bounds = (ids.long(), (torch.cumsum(counts, 0) - counts).long(), counts.long())
        if meta.get("num_episodes") != ids.numel() or not _is_int(meta.get("num_episodes")):
            problems.append(f"'num_episodes' is {_short(meta.get('num_episodes'))}, the episode column holds "
                            f"{ids.numel()} episodes")
    if problems:
        raise CorruptDatasetError(f"{path}: {META} values that cannot be right: " + "; ".join(problems)
                                  + f" (an edited or damaged {META}: restore it or recollect the dataset)")
    return bounds


def _column_nbytes(info: dict[str, Any], num_frames: int) -> int | None:
    dtype = getattr(torch, str(info.get("dtype")), None)
    if not isinstance(dtype, torch.dtype):
        return None
    return math.prod([int(num_frames), *map(int, info.get("shape", []))]) * dtype.itemsize


def _check_column_files(path: Path, meta: dict[str, Any]) -> None:
    """Every column of ``meta["columns"]`` has its memmap file, of the size its dtype and shape give."""
    columns, num_frames = meta.get("columns"), meta.get("num_frames")
    if not isinstance(columns, dict) or not isinstance(num_frames, int):
        raise CorruptDatasetError(f"{path}: {META} has no 'columns' / 'num_frames': not a dataset of this library")
    try:  # TensorDict's own record of the row count: a clearer message than every column's size
        stored = json.loads((path / ROWS / META).read_text()).get("shape")
    except (OSError, ValueError):
        stored = None  # load_memmap will report it
    if isinstance(stored, list) and stored != [num_frames]:
        raise CorruptDatasetError(f"{path}: rows have shape {tuple(stored)} but {META} says {num_frames} frames")
    problems = []
    for name, info in columns.items():
        if name == "pixels" and isinstance(meta.get("pixel_storage"), dict) \
                and meta["pixel_storage"].get("codec") not in (None, "raw"):
            continue  # compressed: frames/ (_open_frames)
        if not isinstance(info, dict) or not isinstance(info.get("shape"), list):
            raise CorruptDatasetError(f"{path}: {META} column {name!r} is {_short(info)}, not "
                                      "{'dtype': ..., 'shape': [...]}")
        file = column_file(path / ROWS, name)
        expected = _column_nbytes(info, num_frames)
        if not file.is_file():
            problems.append(f"column {name!r}: {file.relative_to(path)} is missing")
        elif expected is not None and file.stat().st_size != expected:
            problems.append(
                f"column {name!r}: {file.relative_to(path)} has {file.stat().st_size} bytes, {META} "
                f"({num_frames} rows of {info.get('dtype')} {info.get('shape')}) needs {expected}"
            )
    if problems:
        raise CorruptDatasetError(f"{path} is marked complete but its files are damaged: " + "; ".join(problems))


def _check_columns(path: Path, meta: dict[str, Any], rows: TensorDict) -> None:
    """The loaded columns are exactly ``meta["columns"]``, with the recorded dtypes and row shapes."""
    loaded = {column_name(k): v for k, v in rows.items(include_nested=True, leaves_only=True)}
    problems = []
    for name, info in _row_columns(meta).items():
        value = loaded.get(name)
        if value is None:
            problems.append(f"column {name!r} is listed in {META} but not in {ROWS}/")
            continue
        dtype, shape = str(value.dtype).replace("torch.", ""), list(value.shape[1:])
        if dtype != info.get("dtype") or shape != info.get("shape"):
            problems.append(
                f"column {name!r} is {dtype} {shape}, {META} says {info.get('dtype')} {info.get('shape')}"
            )
    extra = sorted(set(loaded) - set(_row_columns(meta)))
    if extra:
        problems.append(f"{ROWS}/ holds columns {extra} that {META} does not list")
    if problems:
        raise CorruptDatasetError(f"{path} is marked complete but disagrees with its {META}: " + "; ".join(problems))


# ---- writing -----------------------------------------------------------------------------------


def prepare_dataset_dir(
    path: str | os.PathLike, plan: dict[str, Any], overwrite: bool = False
) -> set[int] | None:
    """Get ``path`` ready to receive the shards of ``plan``; returns the indices of finished shards.

    ``plan`` is the JSON-serialisable description of what will be written (env, seeds, counts...). A
    rerun with an equal plan resumes: finished shards are kept. A different plan in a partial directory
    raises ``FileExistsError`` unless ``overwrite=True``, which deletes the directory's content first.
    A complete dataset with an equal plan is left alone and ``None`` is returned (nothing to do); with a
    different plan it is refused the same way.
    """
    path = Path(path)
    plan = json.loads(json.dumps(plan))  # normalise (tuples -> lists) so equality is exact
    shards = path / SHARDS
    if path.exists() and any(child.name != LOCK_FILE for child in path.iterdir()):
        old_plan = _read_plan(path)
        # a complete dataset is used in the storage it has (a raw one from before compression existed too)
        same = old_plan is not None and (old_plan == plan
                                         or (is_complete(path) and _drop_storage(old_plan) == _drop_storage(plan)))
        if overwrite or not same:
            if not _looks_like_dataset(path):
                # never delete a directory we did not write (e.g. a mistyped out_dir=$HOME)
                raise FileExistsError(f"{path} is not empty and is not a dataset directory")
            if not overwrite:
                raise FileExistsError(
                    f"{path} already holds a {'complete' if is_complete(path) else 'partial'} dataset "
                    f"written with different arguments ({_plan_diff(old_plan, plan)}); pass overwrite=True "
                    "to replace it or choose another directory"
                )
            logger.info("overwrite=True: removing the content of %s", path)
            _clear_dir(path)
        elif is_complete(path):
            shutil.rmtree(shards, ignore_errors=True)  # leftovers of a crash after COMPLETE
            return None
    for folder in (path, *path.parents):
        if folder.is_symlink() and not folder.exists():  # mkdir would fail with a bare "File exists"
            raise FileNotFoundError(f"{folder} is a symbolic link to {os.readlink(folder)}, which does not exist: "
                                    "create its target or remove the link")
    shards.mkdir(parents=True, exist_ok=True)
    atomic_write_text(shards / PLAN, json.dumps(plan, indent=1, sort_keys=True))
    for tmp in shards.glob("*.tmp"):  # half-written shards of an interrupted run
        shutil.rmtree(tmp, ignore_errors=True)
    done = finished_shards(path)
    if done:
        logger.info("resuming %s: %d finished shards kept", path, len(done))
    return done


def plan_storage_entry(storage: PixelStorage) -> dict[str, Any]:
    """The plan's record of the pixel storage: ``{}`` for raw (a raw plan is the plan of the datasets
    before compression existed, so their partial collections still resume), else ``{"pixel_storage": ...}``."""
    return {"pixel_storage": storage.to_json()} if storage.compressed else {}


def _drop_storage(plan: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in plan.items() if k != "pixel_storage"}


def _read_plan(path: Path) -> dict[str, Any] | None:
    for candidate in (path / SHARDS / PLAN, path / META):
        if candidate.is_file():
            try:
                data = json.loads(candidate.read_text())
            except ValueError:
                return None
            if not isinstance(data, dict):  # not a plan this library wrote: nothing to resume
                return None
            return data.get("plan", data) if candidate.name == META else data
    return None


def _looks_like_dataset(path: Path) -> bool:
    return any((path / name).exists() for name in (SHARDS, COMPLETE, META, ROWS, ROWS + ".tmp", FRAMES_DIR))


def _plan_diff(old: dict | None, new: dict) -> str:
    if old is None:
        return "no plan recorded"
    keys = sorted(set(old) | set(new))
    diffs = [f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in keys if old.get(k) != new.get(k)]
    return "; ".join(diffs) or "identical"


def _clear_dir(path: Path) -> None:
    for child in path.iterdir():
        if child.name == LOCK_FILE:  # the collection's own lock (aniso_rl.folder_lock): never deleted
            continue
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child)
        else:
            child.unlink()


def _shard_dir(path: Path, index: int) -> Path:
    return path / SHARDS / f"shard_{index:05d}"


def finished_shards(path: str | os.PathLike) -> set[int]:
    """Indices of the shards whose directory exists (a shard is renamed into place only when written)."""
    shards = Path(path) / SHARDS
    if not shards.is_dir():
        return set()
    return {int(p.name.split("_")[1]) for p in shards.glob("shard_?????") if p.is_dir()}


def write_shard(path: str | os.PathLike, index: int, rows: TensorDict,
                pixel_storage: PixelStorage | str | None = None) -> None:
    """Write shard ``index`` (a TensorDict ``[n]`` of rows) of the dataset at ``path``, atomically.

    ``pixel_storage``: how the ``"pixels"`` column is stored (``None``: zstd, :data:`~aniso_rl.data.frames.ZSTD`;
    ``"raw"``: a memmap); every shard of a dataset must use the same (:func:`finalize_dataset` checks).
    Safe to call from worker processes: each shard has its own directory. A full disk raises ``OSError``
    (ENOSPC, with the sizes) before any row is written (memmap_io.py), and leaves no ``shard_k``.
    """
    if rows.batch_dims != 1:
        raise ValueError(f"a shard must be a TensorDict with one batch dim, got {rows.batch_size}")
    storage = PixelStorage.parse(pixel_storage)
    final = _shard_dir(Path(path), index)
    tmp = final.with_name(final.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    compressed = storage.compressed and "pixels" in rows.keys()
    if compressed:
        # compressed in memory first, so the free-space check below knows the bytes to be written
        frame_shape = [int(x) for x in rows.get("pixels").shape[1:]]
        blobs, frame_index = encode_frames(rows.get("pixels"), rows.get("episode"), storage)
        ensure_free_space(final.parent, int(frame_index[-1, 1]) + memmap_nbytes(rows.exclude("pixels")),
                          f"shard {index} of {path}")
        rows = rows.exclude("pixels")
    out = empty_memmap(rows, tmp)  # blocks reserved: writing through mmap can no longer SIGBUS
    out.update_(rows)
    del out
    if compressed:
        save_frames(tmp / FRAMES_DIR, blobs, frame_index)
        atomic_write_text(tmp / FRAMES_DIR / SHARD_STORAGE, json.dumps({**storage.to_json(), "shape": frame_shape}))
    os.replace(tmp, final)  # why: a directory rename is atomic, so `final` exists only when complete


def action_statistics(action: torch.Tensor, chunk_rows: int = 1 << 16) -> tuple[list[float], list[float], int]:
    """Per-dimension mean and population std over the valid (all-finite) rows of ``action [N, A]``.

    Streams over ``chunk_rows`` rows at a time in float64, so a memmapped column is never loaded whole.
    Returns ``(mean [A], std [A], num_valid)``.

    Examples:
        >>> import torch
        >>> a = torch.tensor([[1.0, 0.0], [3.0, 2.0], [float("nan")] * 2])
        >>> action_statistics(a)
        ([2.0, 1.0], [1.0, 1.0], 2)
    """
    dim = action.shape[-1]
    total = torch.zeros(dim, dtype=torch.float64)
    total_sq = torch.zeros(dim, dtype=torch.float64)
    count = 0
    for start in range(0, action.shape[0], chunk_rows):
        a = torch.as_tensor(action[start : start + chunk_rows]).to(torch.float64)
        a = a[torch.isfinite(a).all(-1)]
        count += a.shape[0]
        total += a.sum(0)
        total_sq += (a * a).sum(0)
    if count == 0:
        return [math.nan] * dim, [math.nan] * dim, 0
    mean = total / count
    var = (total_sq / count - mean * mean).clamp_min(0.0)
    return mean.tolist(), var.sqrt().tolist(), count


def _shard_storage(path: Path, num_shards: int) -> tuple[PixelStorage, list[int] | None]:
    """The pixel storage every shard was written with and the frame shape (``frames/storage.json``;
    none: raw, ``(RAW, None)``)."""
    found = set()
    for i in range(num_shards):
        record = _shard_dir(path, i) / FRAMES_DIR / SHARD_STORAGE
        found.add(json.dumps(json.loads(record.read_text()), sort_keys=True) if record.is_file() else None)
    if len(found) > 1:
        raise ValueError(f"{path}: its shards store their pixels differently ({sorted(map(str, found))}): "
                         "rerun the collection with overwrite=True")
    record = found.pop()
    if record is None:
        return RAW, None
    record = json.loads(record)
    return PixelStorage.from_json({k: v for k, v in record.items() if k != "shape"}), record["shape"]


def finalize_dataset(
    path: str | os.PathLike, num_shards: int, meta: dict[str, Any], plan: dict[str, Any] | None = None
) -> OfflineDataset:
    """Concatenate shards ``0..num_shards-1`` into ``rows/``, write ``meta.json``, then ``COMPLETE``.

    ``meta`` is completed with the counts, the action statistics, the action / state / proprio dims, the
    column schema, ``plan`` and ``"checksums"``: a SHA-256 per column file and one per ``meta.json``
    field (``checksums["meta"]``, :func:`~aniso_rl.data.checksums.meta_digests`).
    Shards must hold whole episodes in increasing episode order, or split episodes only at shard
    boundaries in row order (imports); episodes must end up contiguous.

    Raises:
        IncompleteDatasetError: a shard is missing.
        ValueError: no rows, no valid action (every episode a single frame: nothing to train on), or
            episodes out of order.
        OSError: ENOSPC, before any row is copied, when the disk cannot hold the rows (memmap_io.py).
            The shards are kept, so a rerun after freeing space resumes; nothing is marked complete.
    """
    path = Path(path)
    missing = sorted(set(range(num_shards)) - finished_shards(path))
    if missing:
        raise IncompleteDatasetError(f"{path}: cannot finalize, shards {missing[:10]} are not written")
    shards = [TensorDict.load_memmap(_shard_dir(path, i), mode="r") for i in range(num_shards)]
    total = sum(s.shape[0] for s in shards)
    if total == 0:
        raise ValueError(f"{path}: the dataset would have no rows")
    storage, frame_shape = _shard_storage(path, num_shards)
    tmp, final = path / (ROWS + ".tmp"), path / ROWS
    frames_tmp, frames_final = path / (FRAMES_DIR + ".tmp"), path / FRAMES_DIR
    for stale in (tmp, final, frames_tmp, frames_final):
        shutil.rmtree(stale, ignore_errors=True)
    if storage.compressed:
        parts = [_shard_dir(path, i) / FRAMES_DIR for i in range(num_shards)]
        ensure_free_space(path, sum(frames_nbytes(p) for p in parts), f"the frames of {path}")
        concat_frames(parts, frames_tmp)
    out = empty_memmap(shards[0][0].expand(total), tmp)  # free-space check + reserved blocks
    try:
        start = 0
        for shard in shards:
            for a in range(0, shard.shape[0], 4096):  # bounded copies: a shard may be large
                piece = shard[a : a + 4096]
                out[start + a : start + a + piece.shape[0]].update_(piece)
            start += shard.shape[0]
        episode = torch.as_tensor(out["episode"])
        if (episode[1:] < episode[:-1]).any():
            raise ValueError(f"{path}: episode ids must be non-decreasing in row order")
        mean, std, n_valid = action_statistics(out["action"])
        if n_valid == 0:
            raise ValueError(
                f"{path}: the dataset would have no valid action (every episode is a single frame): "
                "nothing to train on"
            )
        num_episodes = int(torch.unique_consecutive(episode).numel())
        columns = {
            column_name(k): {"dtype": str(v.dtype).replace("torch.", ""), "shape": list(v.shape[1:])}
            for k, v in out.items(include_nested=True, leaves_only=True)
        }
        del out, shards, episode
        # hash the files as written (read back, in the page cache): verify_dataset re-reads the same bytes
        checksums = {"algorithm": ALGORITHM, "columns": {name: file_digest(column_file(tmp, name)) for name in columns}}
        pixel_record = storage.to_json()
        if storage.compressed:
            frames = CompressedFrames(frames_tmp, frame_shape)
            columns["pixels"] = {"dtype": "uint8", "shape": list(frame_shape)}
            checksums["frames"] = {name: file_digest(frames_tmp / name) for name in FRAME_FILES}
            # the SHA-256 the raw pixel column would have: a dataset's identity (model_file.dataset_identity)
            # is then the same whichever storage it was collected in
            checksums["columns"]["pixels"] = frames.raw_digest(ALGORITHM)
            pixel_record.update(bytes=frames_nbytes(frames_tmp), num_chunks=frames.num_chunks)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(frames_tmp, ignore_errors=True)
        raise
    os.replace(tmp, final)
    if storage.compressed:
        os.replace(frames_tmp, frames_final)

    full_meta = dict(meta)
    full_meta.update(
        format_version=FORMAT_VERSION,
        num_frames=total,
        num_episodes=num_episodes,
        num_valid_actions=n_valid,
        action_dim=int(columns["action"]["shape"][-1]),
        action_mean=mean,
        action_std=std,
        columns=columns,
        pixel_storage=pixel_record,
        checksums=checksums,
        created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    )
    for name in ("state", "proprio", "goal_state"):  # cheap from the schema; check_dataset_compatible
        if name in columns and len(columns[name]["shape"]) == 1:
            full_meta[f"{name}_dim"] = int(columns[name]["shape"][0])
    if plan is not None:
        full_meta["plan"] = json.loads(json.dumps(plan))
    full_meta = json.loads(json.dumps(full_meta))  # as load_dataset will parse it (tuples -> lists, str keys)
    full_meta["checksums"]["meta"] = meta_digests(full_meta)
    atomic_write_text(path / META, json.dumps(full_meta, indent=1))
    # last, and atomically (a disk full while writing it must not leave an empty marker that loads)
    atomic_write_text(path / COMPLETE, "ok\n")
    shutil.rmtree(path / SHARDS, ignore_errors=True)
    logger.info("dataset %s complete: %d episodes, %d frames", path, num_episodes, total)
    return load_dataset(path, verify=False)  # just hashed
