"""Clip replay for world-model training: TorchRL ``TensorDictReplayBuffer`` + ``SliceSampler`` over a dataset.

A training clip (LeWM) is ``num_frames`` frames ``frameskip`` raw steps apart, with the ``frameskip``
raw actions that follow each kept frame concatenated into one action block. TorchRL's ``SliceSampler``
has no stride, so we sample contiguous slices of ``L = num_frames * frameskip`` rows (strict length:
a slice never leaves its episode) and :class:`ClipTransform` subsamples them::

    rows   t   t+1 ... t+k-1 | t+k ... t+2k-1 | ... | t+(T-1)k ... t+Tk-1      (L = T k rows)
    frames t                 | t+k            | ... | t+(T-1)k                  [B, T]
    blocks [a_t .. a_t+k-1]  | [a_t+k .. ]    | ... | [.. a_t+Tk-1]             [B, T, k A]

The last block may reach the NaN action of the episode's final row; it is z-scored (NaN stays NaN)
and then set to 0 (= the mean action), as the reference replaces NaN actions by 0. LeWM's predictor
never uses the last block of a clip anyway.

Two deliberate differences from a stock ``SliceSampler``, both in :class:`EpisodeSliceSampler`:

* ``episodes``: only trajectories of those episodes are sampled (an episode-level train/val split;
  the reference split by clip, which leaks frames of validation episodes into training).
* ``weighting="clip"`` (default): an episode is drawn with probability proportional to its number of
  clip starts ``len - L + 1``, so every clip of the dataset is equally likely, as in the reference's
  "every start offset of every episode" dataset. A stock ``SliceSampler`` draws episodes uniformly
  (``weighting="episode"``), which over-weights short episodes (TwoRoom's early-success ones).

Pixels are not in the buffer's storage: :class:`ClipTransform` gathers only the kept frames
(``1 / frameskip`` of the slice) from the memmap with ``index_select``; copying all ``L`` frames with
advanced indexing dominated the sampling cost (see benchmarks/bench_collection.py).

Exact resume: every random draw of ``sample`` comes from one generator (``seed=`` creates it; TorchRL
hands the same object to the sampler, the storage and the writer). :meth:`ClipReplayBuffer.get_rng_state`
/ :meth:`ClipReplayBuffer.set_rng_state` save and restore it as plain tensors, for a
``torch.save(..., weights_only=True)`` checkpoint.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import ReplayBuffer, TensorDictReplayBuffer, TensorStorage
from torchrl.data.replay_buffers.samplers import SliceSampler
from torchrl.envs import Transform

from aniso_rl.data.storage import OfflineDataset, load_dataset
from aniso_rl.data.validation import check_int
from aniso_rl.envs.pixels import to_model_pixels

__all__ = ["make_clip_replay_buffer", "split_episodes", "episodes_of_split", "EpisodeSliceSampler", "ClipTransform",
           "ClipReplayBuffer"]

PASSTHROUGH_KEYS = ("state", "proprio", "goal_state", "is_success", "episode", "step")


def split_episodes(
    episode_ids: torch.Tensor, val_fraction: float = 0.05, split_seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Seeded episode-level split: ``(train_ids, val_ids)``, disjoint, sorted, covering ``episode_ids``.

    ``round(val_fraction * E)`` episodes go to validation (at least 1 when ``val_fraction > 0`` and
    ``E > 1``). The permutation uses its own generator, so the split depends only on the ids and seed.

    Examples:
        >>> train, val = split_episodes(torch.arange(100), val_fraction=0.1, split_seed=0)
        >>> len(train), len(val), bool(torch.isin(val, train).any())
        (90, 10, False)
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    ids = torch.unique(torch.as_tensor(episode_ids, dtype=torch.int64))
    n_val = round(val_fraction * ids.numel())
    if val_fraction > 0 and ids.numel() > 1:
        n_val = min(max(n_val, 1), ids.numel() - 1)
    perm = torch.randperm(ids.numel(), generator=torch.Generator().manual_seed(int(split_seed)))
    val = ids[perm[:n_val]].sort().values
    train = ids[perm[n_val:]].sort().values
    return train, val


def episodes_of_split(
    episode_ids: torch.Tensor, split: str, val_fraction: float = 0.05, split_seed: int = 0
) -> torch.Tensor:
    """The episode ids of ``split`` (``"train"`` / ``"val"`` of :func:`split_episodes`, or ``"all"``).

    The one place that maps a split name to episodes: the replay buffer and the evaluation pairs use it
    with the same ``val_fraction`` / ``split_seed``, so held-out pairs never come from training episodes.
    """
    if split == "all":
        return episode_ids
    if split not in ("train", "val"):
        raise ValueError(f"split must be 'train', 'val' or 'all', got {split!r}")
    train, val = split_episodes(episode_ids, val_fraction, split_seed)
    chosen = train if split == "train" else val
    if chosen.numel() == 0:
        raise ValueError(f"split={split!r} is empty (val_fraction={val_fraction}, {episode_ids.numel()} episodes)")
    return chosen


# TorchRL 0.15 has no public way to restrict SliceSampler to some trajectories or to weight them (no
# trajectory-weights or filter argument; ``trajectories=`` only names the runs). ``sample()`` goes
# through two private methods, and TorchRL's own subclasses extend it through them
# (``SliceSamplerWithoutReplacement`` both, ``PrioritizedSliceSampler`` the first), so they are the de
# facto subclass contract: ``_get_stop_and_length(storage)`` -> (start [n, ndim], stop [n, ndim], lengths [n]) and
# ``_sample_slices(lengths, start_idx, stop_idx, seq_length, num_slices, storage_length, traj_idx, *,
# storage)``. pyproject pins torchrl < 0.16; the names below are checked when a sampler is built, and
# tests/data/test_replay.py pins the exact signatures and that ``sample()`` reaches both overrides, so a
# release that changes them fails loudly instead of silently sampling every episode uniformly.
_SLICE_SAMPLER_CONTRACT = {
    "_get_stop_and_length": ("storage", "fallback"),
    "_sample_slices": ("lengths", "start_idx", "stop_idx", "seq_length", "num_slices", "storage_length", "traj_idx",
                       "storage"),
}


def check_slice_sampler_contract(cls: type = SliceSampler) -> None:
    """Raise ``RuntimeError`` if ``cls`` lacks the private methods (and parameters) that
    :class:`EpisodeSliceSampler` overrides; see ``_SLICE_SAMPLER_CONTRACT``."""
    import torchrl

    for name, expected in _SLICE_SAMPLER_CONTRACT.items():
        method = getattr(cls, name, None)
        params = [] if method is None else list(inspect.signature(method).parameters)
        missing = [p for p in expected if p not in params]
        if method is None or missing:
            found = "gone" if method is None else f"{name}({', '.join(params)}), without {missing}"
            raise RuntimeError(
                f"torchrl {torchrl.__version__}: SliceSampler.{name} is {found}; EpisodeSliceSampler "
                "(episode-level split, clip weighting) overrides it as in torchrl 0.15: install torchrl "
                "0.15.x (pyproject pins it)"
            )


class EpisodeSliceSampler(SliceSampler):
    """``SliceSampler`` restricted to a set of episodes, with optional clip-uniform weighting.

    Keyword Args:
        episodes: episode ids that may be sampled (``None``: all).
        weighting: ``"clip"`` (each valid clip equally likely) or ``"episode"`` (stock SliceSampler:
            each eligible episode equally likely).
        **kwargs: forwarded to ``SliceSampler`` (``slice_len``, ``traj_key``, ``strict_length``, ...).

    Trajectories shorter than ``slice_len`` are dropped here, before sampling: the stock strict-length
    path de-duplicates explicitly passed trajectory indices and would return fewer slices.

    It overrides two private ``SliceSampler`` methods (TorchRL 0.15 has no public hook for either
    change; see ``_SLICE_SAMPLER_CONTRACT`` above); the constructor checks that they still exist.
    """

    def __init__(
        self,
        *,
        episodes: torch.Tensor | Sequence[int] | None = None,
        weighting: Literal["clip", "episode"] = "clip",
        **kwargs,
    ) -> None:
        check_slice_sampler_contract()
        super().__init__(**kwargs)
        if weighting not in ("clip", "episode"):
            raise ValueError(f"weighting must be 'clip' or 'episode', got {weighting!r}")
        if self.slice_len is None:
            raise ValueError("EpisodeSliceSampler needs slice_len")
        self.episodes = None if episodes is None else torch.as_tensor(episodes, dtype=torch.int64).unique()
        self.weighting = weighting
        self._split_cache: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None

    def _get_stop_and_length(self, storage, fallback=True):
        # The dataset is static: compute the filtered trajectory table once.
        if self._split_cache is None:
            start, stop, lengths = super()._get_stop_and_length(storage, fallback=fallback)
            traj_ids = storage[:][self.traj_key]
            ids = torch.as_tensor(traj_ids)[start[:, 0]].to(torch.int64)
            keep = lengths >= self.slice_len
            if self.episodes is not None:
                keep &= torch.isin(ids, self.episodes)
            if not keep.any():
                raise RuntimeError(
                    f"no episode of the split has at least slice_len={self.slice_len} rows "
                    f"({int(lengths.numel())} episodes in storage, longest {int(lengths.max())})"
                )
            self._split_cache = (start[keep], stop[keep], lengths[keep])
        return self._split_cache

    def _sample_slices(
        self, lengths, start_idx, stop_idx, seq_length, num_slices, storage_length, traj_idx=None, *, storage
    ):
        if traj_idx is None and self.weighting == "clip":
            weights = (lengths - seq_length + 1).clamp_min(0).to(torch.float64)
            traj_idx = torch.multinomial(weights, num_slices, replacement=True, generator=self._rng)
        # by name: a reordering in a later torchrl raises a TypeError instead of binding wrongly
        return super()._sample_slices(
            lengths=lengths, start_idx=start_idx, stop_idx=stop_idx, seq_length=seq_length, num_slices=num_slices,
            storage_length=storage_length, traj_idx=traj_idx, storage=storage,
        )

    def num_clips(self, storage) -> int:
        """Number of distinct clips (valid slice starts) in the split."""
        _, _, lengths = self._get_stop_and_length(storage)
        return int((lengths - self.slice_len + 1).clamp_min(0).sum())


class ClipTransform(Transform):
    """Raw slices ``[B, T * k]`` -> training clips ``[B, T]`` (replay-buffer transform).

    Output entries (on ``device``):
        ``"pixels"`` float ``[B, T, 3, R, R]`` in model normalisation (:func:`to_model_pixels`),
        ``"action"`` float32 ``[B, T, k * A]`` z-scored action blocks (NaN -> 0),
        ``"state"``, ``"proprio"``, ``"goal_state"``, ``"is_success"``, ``"episode"``, ``"step"``
        at the kept frames ``[B, T, ...]`` (those present in the data).

    Args:
        num_frames: ``T``.
        frameskip: ``k``.
        action_mean, action_std: ``[A]`` dataset statistics (std is floored at 1e-6 so a constant
            action dimension maps to 0 instead of inf).
        pixel_source: uint8 ``[N, H, W, 3]`` to gather kept frames from, using ``row_offsets``: the
            dataset's ``pixels`` (a memmap, or :class:`~aniso_rl.data.frames.CompressedFrames`, which
            decodes only the kept frames); ``None`` reads ``"pixels"`` from the sampled rows instead.
        row_offsets: int64 ``[max_episode + 1]``: first row of each episode id in ``pixel_source``.
        resolution: output image side (``None``: as stored).
        device: output device (pixels are converted there: a uint8 copy is 4x smaller).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> B, T, k, A = 2, 4, 5, 2
        >>> rows = TensorDict({"action": torch.ones(B, T * k, A), "pixels": torch.zeros(B, T * k, 8, 8, 3,
        ...     dtype=torch.uint8), "step": torch.arange(T * k).expand(B, T * k)}, [B, T * k])
        >>> clip = ClipTransform(T, k, torch.zeros(A), torch.ones(A))(rows)
        >>> clip["action"].shape, clip["pixels"].shape, clip["step"][0].tolist()
        (torch.Size([2, 4, 10]), torch.Size([2, 4, 3, 8, 8]), [0, 5, 10, 15])
    """

    def __init__(
        self,
        num_frames: int,
        frameskip: int,
        action_mean: torch.Tensor,
        action_std: torch.Tensor,
        pixel_source: torch.Tensor | None = None,
        row_offsets: torch.Tensor | None = None,
        resolution: int | None = None,
        device: str | torch.device | None = None,
    ) -> None:
        super().__init__(in_keys=["pixels", "action"], out_keys=["pixels", "action"])
        if (pixel_source is None) != (row_offsets is None):
            raise ValueError("pixel_source and row_offsets go together")
        self.num_frames = int(num_frames)
        self.frameskip = int(frameskip)
        self.register_buffer("action_mean", torch.as_tensor(action_mean, dtype=torch.float32).clone())
        self.register_buffer("action_std", torch.as_tensor(action_std, dtype=torch.float32).clamp_min(1e-6))
        self.pixel_source = pixel_source
        self.row_offsets = row_offsets
        self.resolution = resolution
        self.out_device = None if device is None else torch.device(device)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        T, k = self.num_frames, self.frameskip
        if tensordict.batch_dims != 2 or tensordict.shape[1] != T * k:
            raise ValueError(f"ClipTransform expects rows [B, {T * k}], got {tuple(tensordict.shape)}")
        B = tensordict.shape[0]
        device = self.out_device or tensordict.device or torch.device("cpu")
        kept = tensordict[:, ::k]
        out = TensorDict(
            {key: kept.get(key) for key in PASSTHROUGH_KEYS if key in kept.keys()}, batch_size=[B, T]
        ).to(device)
        action = tensordict.get("action").to(device=device, dtype=torch.float32)
        action = (action - self.action_mean.to(device)) / self.action_std.to(device)
        out.set("action", torch.nan_to_num(action, nan=0.0).reshape(B, T, -1))
        if self.pixel_source is not None:
            rows = self.row_offsets[kept.get("episode")] + kept.get("step")
            # index_select, not pixels[rows]: advanced indexing of uint8 [N, H, W, 3] is ~30x slower here
            # (34 ms vs 1 ms for 512 frames at 64 px)
            flat = self.pixel_source.index_select(0, rows.reshape(-1))  # a memmap or CompressedFrames
            pixels = flat.reshape(B, T, *self.pixel_source.shape[1:])
        else:
            pixels = kept.get("pixels")
        out.set("pixels", to_model_pixels(pixels.to(device, non_blocking=True), size=self.resolution))
        return out

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self.forward(next_tensordict)


class ClipReplayBuffer(TensorDictReplayBuffer):
    """``TensorDictReplayBuffer`` whose ``sample(batch_size)`` counts *clips*, not rows.

    The sampler works in rows (``batch_size * num_frames * frameskip``); the transform turns them into
    ``[batch_size, num_frames]`` clips, so the stock ``TensorDictReplayBuffer.sample`` could not attach
    its row-shaped ``"index"``. Here ``"index"`` is the storage row of each kept frame ``[B, T]``.
    """

    RNG_STATE_VERSION = 1

    def __init__(self, *, num_frames: int, frameskip: int, clip_batch_size: int, sample_ahead: bool = False,
                 **kwargs) -> None:
        self.num_frames = check_int("num_frames", num_frames, 1)
        self.frameskip = check_int("frameskip", frameskip, 1)
        self.clip_batch_size = check_int("batch_size", clip_batch_size, 1)
        # the one generator of the sample path (None: torch's global one); kept here because TorchRL
        # installs it lazily and under private names
        self._sample_generator: torch.Generator | None = kwargs.get("generator")
        self._prefetching = bool(kwargs.get("prefetch"))
        if sample_ahead and (self._sample_generator is None or self._prefetching):
            raise ValueError("sample_ahead needs a seeded buffer (seed=) and no prefetch: its batch order and "
                             "resume state come from the buffer's own generator")
        self._ahead = None  # (future of the next default batch, generator state before it was drawn)
        self._ahead_pool = ThreadPoolExecutor(1, thread_name_prefix="clips") if sample_ahead else None
        super().__init__(batch_size=self.clip_batch_size * self.num_frames * self.frameskip, **kwargs)
        # sample(n) with another clip count is intended here: silence torchrl's one-time conflict warning
        self._warned_batch_size_conflict = True

    def sample(self, batch_size: int | None = None, return_info: bool = False, **kwargs):
        """``[batch_size, num_frames]`` clips (``batch_size`` defaults to the buffer's).

        With ``prefetch`` only the default batch size can be sampled (a TorchRL restriction).
        """
        clips = self.clip_batch_size if batch_size is None else check_int("batch_size", batch_size, 1)
        if self._ahead_pool is not None:
            if clips != self.clip_batch_size or kwargs:
                raise ValueError(f"a sample_ahead buffer samples only its own batch size ({self.clip_batch_size} "
                                 f"clips), got {clips}{' and ' + str(sorted(kwargs)) if kwargs else ''}")
            if self._ahead is None:
                state = self._sample_generator.get_state()  # before the worker starts drawing
                self._ahead = (self._ahead_pool.submit(self._sample_now, clips), state)
            data, info = self._ahead[0].result()
            # the generator now stands after this batch's draws: the state an exact resume restores
            # (get_rng_state) while the next batch is drawn ahead
            state = self._sample_generator.get_state()
            self._ahead = (self._ahead_pool.submit(self._sample_now, clips), state)
            return (data, info) if return_info else data
        data, info = self._sample_now(clips, **kwargs)
        return (data, info) if return_info else data

    def _sample_now(self, clips: int, **kwargs):
        slice_len = self.num_frames * self.frameskip
        rows = None if clips == self.clip_batch_size else clips * slice_len  # None: the prefetchable default
        data, info = ReplayBuffer.sample(self, rows, return_info=True, **kwargs)
        index = info.get("index")
        if isinstance(index, tuple):
            index = index[0]
        if isinstance(index, torch.Tensor):
            data.set("index", index.reshape(clips, slice_len)[:, :: self.frameskip].to(data.device))
        return data, info

    @property
    def num_clips(self) -> int:
        """Distinct clips (valid slice starts) of this buffer's split."""
        return self.sampler.num_clips(self.storage)

    def set_rng(self, generator) -> None:
        # TorchRL's hook (also called by its lazy init): keep our reference to the generator in sync
        super().set_rng(generator)
        self._sample_generator = generator

    def get_rng_state(self) -> dict[str, torch.Tensor | int]:
        """The state of every generator ``sample`` draws from, for an exact resume.

        ``{"version": 1, "generator": uint8 tensor}`` for a seeded buffer (``seed=`` of
        :func:`make_clip_replay_buffer`: one ``torch.Generator`` shared by the sampler, the storage and
        the writer; the transform draws nothing). An unseeded buffer draws from torch's global
        generator: its state is returned as ``"global_generator"`` (restoring it resets the global
        RNG, as a trainer's own RNG checkpoint would). Only tensors and ints: it goes into a
        ``torch.save(..., weights_only=True)`` checkpoint.

        Raises:
            RuntimeError: with ``prefetch``: batches are drawn ahead, concurrently, in threads, so no
                generator state corresponds to "the next batch" (build the buffer without prefetch).
        """
        if self._prefetching:
            raise RuntimeError(
                "get_rng_state: this buffer prefetches batches in background threads, so its generator "
                "is ahead of the batches returned and the draw order is not fixed; an exact resume "
                "needs prefetch=None"
            )
        if self._sample_generator is None:
            return {"version": self.RNG_STATE_VERSION, "global_generator": torch.get_rng_state()}
        if self._ahead is not None:  # the batch drawn ahead is not returned yet: the state before it
            return {"version": self.RNG_STATE_VERSION, "generator": self._ahead[1].clone()}
        return {"version": self.RNG_STATE_VERSION, "generator": self._sample_generator.get_state()}

    def set_rng_state(self, state: dict[str, torch.Tensor | int]) -> None:
        """Restore :meth:`get_rng_state` (from this buffer or one built with the same arguments).

        Raises:
            ValueError: ``state`` is not such a dict, or a seeded buffer's state is given to an unseeded
                one (or the reverse): they draw from different generators.
        """
        if not isinstance(state, dict) or state.get("version") != self.RNG_STATE_VERSION:
            raise ValueError(f"not a ClipReplayBuffer RNG state (version {self.RNG_STATE_VERSION}): {state!r:.200}")
        key = "global_generator" if self._sample_generator is None else "generator"
        if not isinstance(state.get(key), torch.Tensor):
            have = sorted(k for k in state if k != "version")
            raise ValueError(
                f"this buffer is {'unseeded' if key == 'global_generator' else 'seeded'} and needs a state "
                f"with {key!r}, got {have}: build it with the same seed= as the one that was saved"
            )
        if key == "generator":
            if self._ahead is not None:  # a batch drawn ahead from the old state: drop it
                self._ahead[0].result()
                self._ahead = None
            self._sample_generator.set_state(state[key].cpu())
        else:
            torch.set_rng_state(state[key].cpu())


def make_clip_replay_buffer(
    dataset: OfflineDataset | str | os.PathLike,
    num_frames: int = 4,
    frameskip: int = 5,
    batch_size: int = 128,
    split: Literal["train", "val", "all"] = "train",
    val_fraction: float = 0.05,
    split_seed: int = 0,
    resolution: int | None = None,
    device: str | torch.device = "cpu",
    weighting: Literal["clip", "episode"] = "clip",
    seed: int | None = None,
    prefetch: int | None = None,
    decode_threads: int = 1,
    sample_ahead: bool = False,
) -> ClipReplayBuffer:
    """A replay buffer of training clips over a dataset (no copy: the storage maps the dataset files).

    ``buffer.sample()`` returns a TensorDict ``[batch_size, num_frames]`` with ``"pixels"`` float
    ``[B, T, 3, R, R]``, ``"action"`` ``[B, T, frameskip * A]`` (z-scored blocks) and the kept frames'
    ``"state"``, ``"proprio"``, ``"goal_state"``, ``"episode"``, ``"step"`` (see :class:`ClipTransform`).

    Args:
        dataset: a loaded dataset or its directory.
        num_frames: frames per clip ``T`` (LeWM: 4), an integer >= 1.
        frameskip: raw steps between kept frames ``k`` (LeWM: 5), an integer >= 1.
        batch_size: clips per sample ``B``, an integer >= 1.
        split: ``"train"`` / ``"val"`` episodes of :func:`split_episodes`, or ``"all"``.
        val_fraction, split_seed: the episode-level split (use the same values for both buffers).
        resolution: output image side (``None``: as stored).
        device: device of the sampled batch.
        weighting: ``"clip"`` (uniform over clips, as the reference) or ``"episode"``.
        seed: seeds the sampler's generator (``None``: torch's global RNG). Checkpoint it with
            :meth:`ClipReplayBuffer.get_rng_state` for an exact resume.
        prefetch: number of batches sampled ahead in background threads (``None``: off). They overlap the
            decoding of compressed frames with the training step (zstd releases the GIL), at the cost of
            an exact resume (:meth:`ClipReplayBuffer.get_rng_state` refuses).
        decode_threads: threads that decode a batch's compressed frames (a dataset stored raw ignores
            it). docs/data.md has the measured frames per second.
        sample_ahead: draw and decode the next batch in a background thread while the caller trains on
            this one, keeping the exact batch order and resume of a plain buffer (needs ``seed``; only
            the default ``batch_size`` can then be sampled). The training loop waits only when decoding
            takes longer than its step.

    Raises:
        TypeError, ValueError: a non-integer or < 1 ``num_frames`` / ``frameskip`` / ``batch_size``, an
            unknown or empty split, or a split with no episode of at least ``num_frames * frameskip``
            rows; all before any sampling.

    Examples:
        >>> rb = make_clip_replay_buffer("data/tworoom_64", batch_size=128, split="train")  # doctest: +SKIP
        >>> batch = rb.sample()  # doctest: +SKIP
        >>> batch["pixels"].shape, batch["action"].shape  # doctest: +SKIP
        (torch.Size([128, 4, 3, 64, 64]), torch.Size([128, 4, 10]))
    """
    num_frames = check_int("num_frames", num_frames, 1)
    frameskip = check_int("frameskip", frameskip, 1)
    batch_size = check_int("batch_size", batch_size, 1)  # 0 was a ZeroDivisionError inside TorchRL
    resolution = check_int("resolution", resolution, 1, allow_none=True)
    seed = check_int("seed", seed, allow_none=True)
    prefetch = check_int("prefetch", prefetch, 0, allow_none=True)
    decode_threads = check_int("decode_threads", decode_threads, 1)
    if not isinstance(dataset, OfflineDataset):
        dataset = load_dataset(dataset)
    ids, offsets, lengths = dataset.episode_bounds()
    episodes = episodes_of_split(ids, split, val_fraction, split_seed)
    slice_len = num_frames * frameskip
    split_lengths = lengths[torch.isin(ids, episodes)]
    if not (split_lengths >= slice_len).any():
        # here, not at the first sample (hours later, inside the training loop)
        raise ValueError(
            f"no episode of split={split!r} ({split_lengths.numel()} episodes, longest "
            f"{int(split_lengths.max())} rows) has the slice_len={slice_len} rows a clip needs "
            f"(num_frames={num_frames} x frameskip={frameskip})"
        )

    rows = dataset.rows
    row_offsets = torch.full((int(ids.max()) + 1,), -1, dtype=torch.int64)
    row_offsets[ids] = offsets
    storage = TensorStorage(rows.exclude("pixels"))  # pixels are gathered by the transform (kept frames)
    sampler = EpisodeSliceSampler(
        episodes=episodes,
        weighting=weighting,
        slice_len=slice_len,
        traj_key="episode",
        strict_length=True,
        output_layout="batch_time",
        truncated_key=None,
        init_key=None,
        cache_values=True,
    )
    transform = ClipTransform(
        num_frames,
        frameskip,
        dataset.action_mean,
        dataset.action_std,
        pixel_source=dataset.pixels if dataset.frames is None else dataset.frames.with_threads(decode_threads),
        row_offsets=row_offsets,
        resolution=resolution,
        device=device,
    )
    generator = None if seed is None else torch.Generator().manual_seed(int(seed))
    return ClipReplayBuffer(
        num_frames=num_frames,
        frameskip=frameskip,
        clip_batch_size=batch_size,
        storage=storage,
        sampler=sampler,
        transform=transform,
        generator=generator,
        prefetch=prefetch,
        sample_ahead=bool(sample_ahead),
    )
