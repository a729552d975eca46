"""Flat-row offline datasets stored as a TensorDict memmap directory, written atomically shard by shard.

Layout of a dataset directory::

    out_dir/
      rows/         TensorDict memmap, batch [N] (one row per frame, episodes contiguous, in order)
      meta.json     env id, resolution, policy, seed, counts, per-dimension action mean/std, columns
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
``overwrite=True`` (clean restart). Files are not fsync'ed: this guards against killed processes, not
power loss. Shards are deleted only after ``COMPLETE`` (so a crash while concatenating loses nothing),
which needs about twice the dataset's size on disk for a moment.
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

logger = logging.getLogger(__name__)

__all__ = [
    "FORMAT_VERSION",
    "IncompleteDatasetError",
    "OfflineDataset",
    "load_dataset",
    "is_complete",
    "prepare_dataset_dir",
    "write_shard",
    "finished_shards",
    "finalize_dataset",
    "action_statistics",
]

FORMAT_VERSION = 1
COMPLETE = "COMPLETE"
META = "meta.json"
ROWS = "rows"
SHARDS = "_shards"
PLAN = "plan.json"


class IncompleteDatasetError(RuntimeError):
    """The directory is not a complete dataset (interrupted or still running collection, or corrupt)."""


@dataclass
class OfflineDataset:
    """A loaded dataset: memory-mapped rows ``[N]`` plus its metadata.

    Attributes:
        path: the dataset directory.
        rows: TensorDict ``[N]`` of memory-mapped tensors (copy-on-write: writes never reach the files).
        meta: the parsed ``meta.json``.

    Examples:
        >>> ds = load_dataset("data/tworoom_64")  # doctest: +SKIP
        >>> ds.rows["pixels"].shape, ds.num_episodes  # doctest: +SKIP
        (torch.Size([N, 64, 64, 3]), E)
    """

    path: Path
    rows: TensorDict
    meta: dict[str, Any]
    _bounds: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = field(default=None, repr=False)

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

    def episode(self, episode_id: int) -> TensorDict:
        """The rows ``[L + 1]`` of one episode (a copy)."""
        ids, offsets, lengths = self.episode_bounds()
        where = (ids == int(episode_id)).nonzero()
        if where.numel() == 0:
            raise KeyError(f"episode {episode_id} is not in {self.path}")
        i = int(where[0, 0])
        start = int(offsets[i])
        return self.rows[start : start + int(lengths[i])].clone()


def is_complete(path: str | os.PathLike) -> bool:
    return (Path(path) / COMPLETE).is_file()


def load_dataset(path: str | os.PathLike) -> OfflineDataset:
    """Open a complete dataset directory (memory-mapped, nothing is read eagerly).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        IncompleteDatasetError: no ``COMPLETE`` marker (interrupted / running collection) or the
            files disagree with ``meta.json``.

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
        rows = TensorDict.load_memmap(path / ROWS, mode="r")
    except (OSError, ValueError, KeyError) as err:
        raise IncompleteDatasetError(f"{path} is marked complete but cannot be read: {err}") from err
    if rows.batch_dims != 1 or rows.shape[0] != meta.get("num_frames"):
        raise IncompleteDatasetError(
            f"{path}: rows have shape {tuple(rows.shape)} but meta.json says {meta.get('num_frames')} frames"
        )
    return OfflineDataset(path=path, rows=rows, meta=meta)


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
    if path.exists() and any(path.iterdir()):
        old_plan = _read_plan(path)
        if overwrite or old_plan is None or old_plan != plan:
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
    shards.mkdir(parents=True, exist_ok=True)
    _atomic_write_text(shards / PLAN, json.dumps(plan, indent=1, sort_keys=True))
    for tmp in shards.glob("*.tmp"):  # half-written shards of an interrupted run
        shutil.rmtree(tmp, ignore_errors=True)
    done = finished_shards(path)
    if done:
        logger.info("resuming %s: %d finished shards kept", path, len(done))
    return done


def _read_plan(path: Path) -> dict[str, Any] | None:
    for candidate in (path / SHARDS / PLAN, path / META):
        if candidate.is_file():
            try:
                data = json.loads(candidate.read_text())
            except ValueError:
                return None
            return data.get("plan", data) if candidate.name == META else data
    return None


def _looks_like_dataset(path: Path) -> bool:
    return any((path / name).exists() for name in (SHARDS, COMPLETE, META, ROWS, ROWS + ".tmp"))


def _plan_diff(old: dict | None, new: dict) -> str:
    if old is None:
        return "no plan recorded"
    keys = sorted(set(old) | set(new))
    diffs = [f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in keys if old.get(k) != new.get(k)]
    return "; ".join(diffs) or "identical"


def _clear_dir(path: Path) -> None:
    for child in path.iterdir():
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child)
        else:
            child.unlink()


def _atomic_write_text(target: Path, text: str) -> None:
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, target)


def _shard_dir(path: Path, index: int) -> Path:
    return path / SHARDS / f"shard_{index:05d}"


def finished_shards(path: str | os.PathLike) -> set[int]:
    """Indices of the shards whose directory exists (a shard is renamed into place only when written)."""
    shards = Path(path) / SHARDS
    if not shards.is_dir():
        return set()
    return {int(p.name.split("_")[1]) for p in shards.glob("shard_?????") if p.is_dir()}


def write_shard(path: str | os.PathLike, index: int, rows: TensorDict) -> None:
    """Write shard ``index`` (a TensorDict ``[n]`` of rows) of the dataset at ``path``, atomically.

    Safe to call from worker processes: each shard has its own directory.
    """
    if rows.batch_dims != 1:
        raise ValueError(f"a shard must be a TensorDict with one batch dim, got {rows.batch_size}")
    final = _shard_dir(Path(path), index)
    tmp = final.with_name(final.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    rows.memmap(prefix=tmp)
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


def finalize_dataset(
    path: str | os.PathLike, num_shards: int, meta: dict[str, Any], plan: dict[str, Any] | None = None
) -> OfflineDataset:
    """Concatenate shards ``0..num_shards-1`` into ``rows/``, write ``meta.json``, then ``COMPLETE``.

    ``meta`` is completed with the counts, the action statistics, the column schema and ``plan``.
    Shards must hold whole episodes in increasing episode order, or split episodes only at shard
    boundaries in row order (imports); episodes must end up contiguous.
    """
    path = Path(path)
    missing = sorted(set(range(num_shards)) - finished_shards(path))
    if missing:
        raise IncompleteDatasetError(f"{path}: cannot finalize, shards {missing[:10]} are not written")
    shards = [TensorDict.load_memmap(_shard_dir(path, i), mode="r") for i in range(num_shards)]
    total = sum(s.shape[0] for s in shards)
    if total == 0:
        raise ValueError(f"{path}: the dataset would have no rows")
    tmp, final = path / (ROWS + ".tmp"), path / ROWS
    for stale in (tmp, final):
        shutil.rmtree(stale, ignore_errors=True)
    out = shards[0][0].expand(total).memmap_like(prefix=tmp)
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
    num_episodes = int(torch.unique_consecutive(episode).numel())
    del out, shards
    os.replace(tmp, final)

    full_meta = dict(meta)
    rows = TensorDict.load_memmap(final, mode="r")
    full_meta.update(
        format_version=FORMAT_VERSION,
        num_frames=total,
        num_episodes=num_episodes,
        num_valid_actions=n_valid,
        action_dim=int(rows["action"].shape[-1]),
        action_mean=mean,
        action_std=std,
        columns={
            k: {"dtype": str(v.dtype).replace("torch.", ""), "shape": list(v.shape[1:])}
            for k, v in rows.items(include_nested=True, leaves_only=True)
        },
        created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    )
    if plan is not None:
        full_meta["plan"] = json.loads(json.dumps(plan))
    _atomic_write_text(path / META, json.dumps(full_meta, indent=1))
    (path / COMPLETE).write_text("ok\n")  # last: its presence is the completion signal
    shutil.rmtree(path / SHARDS, ignore_errors=True)
    logger.info("dataset %s complete: %d episodes, %d frames", path, num_episodes, total)
    return load_dataset(path)
