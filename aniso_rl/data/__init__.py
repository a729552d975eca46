"""Offline datasets: TensorDict memmap storage with zstd-compressed frames, scripted collection, clip replay,
LeWM HDF5 import."""

# MUJOCO_GL (read by mujoco, which `import torchrl.envs` imports) is defaulted by aniso_envs, which
# aniso_rl/__init__.py imports before this package runs.
from aniso_rl.data.collection import (
    DEFAULT_POLICY,
    ScriptedPolicyModule,
    collect_dataset,
    collect_episode,
    collect_episode_gym,
    episode_rows,
    episode_seeds,
    reference_env_kwargs,
)
from aniso_rl.data.compatibility import DatasetMismatchError, canonical_env_name, check_dataset_compatible
from aniso_rl.data.frames import CompressedFrames, PixelStorage
from aniso_rl.data.hdf5_import import import_lewm_hdf5
from aniso_rl.data.replay import (
    ClipReplayBuffer,
    ClipTransform,
    EpisodeSliceSampler,
    make_clip_replay_buffer,
    split_episodes,
)
from aniso_rl.data.storage import (
    CorruptDatasetError,
    IncompleteDatasetError,
    OfflineDataset,
    action_statistics,
    finalize_dataset,
    is_complete,
    load_dataset,
    prepare_dataset_dir,
    verify_dataset,
    write_shard,
)
from aniso_rl.validation import MIN_RESOLUTION

__all__ = [
    "ClipReplayBuffer",
    "ClipTransform",
    "EpisodeSliceSampler",
    "make_clip_replay_buffer",
    "split_episodes",
    "import_lewm_hdf5",
    "CompressedFrames",
    "PixelStorage",
    "DatasetMismatchError",
    "canonical_env_name",
    "check_dataset_compatible",
    "CorruptDatasetError",
    "MIN_RESOLUTION",
    "verify_dataset",
    "DEFAULT_POLICY",
    "IncompleteDatasetError",
    "OfflineDataset",
    "ScriptedPolicyModule",
    "action_statistics",
    "collect_dataset",
    "collect_episode",
    "collect_episode_gym",
    "episode_rows",
    "episode_seeds",
    "reference_env_kwargs",
    "finalize_dataset",
    "is_complete",
    "load_dataset",
    "prepare_dataset_dir",
    "write_shard",
]
