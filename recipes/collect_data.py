"""Collect an offline dataset (scripted data policy, sharded over worker processes) and summarise it.

    python recipes/collect_data.py                                   # TwoRoom, 1000 episodes, 64 px
    python recipes/collect_data.py env=pusht episodes=2000 workers=2 resolution=224

Rerunning the same command resumes an interrupted collection (finished shards are kept) or, when the
dataset is complete, only prints the summary. The dataset directory loads with
``aniso_rl.data.load_dataset`` and feeds ``make_clip_replay_buffer``.

``verify=true`` (the default) checks every column file against the checksum recorded when the dataset
was written (~1 s per 1.4 GB), so rerunning the command on an existing dataset verifies it:

    python recipes/collect_data.py env=tworoom episodes=2000 verify=true
"""

from __future__ import annotations

import logging
import time

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from aniso_rl.data import collect_dataset, reference_env_kwargs, verify_dataset
from aniso_rl.validation import check_booleans

log = logging.getLogger("collect_data")


def pixel_bytes(ds) -> int:
    """Bytes the frames take on disk (the compressed file, or the raw column)."""
    if ds.frames is not None:
        return (ds.frames.folder / "pixels.zst").stat().st_size
    return ds.pixels.numel()


def summary(ds) -> dict:
    """Episode count, frames, episode lengths and the fraction of episodes that reach success."""
    ids, _, lengths = ds.episode_bounds()
    out = {
        "path": str(ds.path),
        "env": ds.meta["env_id"],
        "resolution": ds.meta["resolution"],
        "episodes": ds.num_episodes,
        "frames": ds.num_frames,
        "pixel_storage": ds.pixel_storage.codec,
        "pixel_bytes_per_frame": round(pixel_bytes(ds) / max(ds.num_frames, 1), 1),
        "episode_length_mean": float(lengths.float().mean()),
        "episode_length_min": int(lengths.min()),
        "episode_length_max": int(lengths.max()),
        "action_mean": [round(v, 4) for v in ds.meta["action_mean"]],
        "action_std": [round(v, 4) for v in ds.meta["action_std"]],
    }
    if "is_success" in ds.rows.keys():
        rank = torch.repeat_interleave(torch.arange(ids.numel()), lengths)
        reached = torch.zeros(ids.numel(), dtype=torch.bool).index_put_((rank,), ds.rows["is_success"], accumulate=True)
        out["episodes_reaching_success"] = round(float(reached.float().mean()), 4)
    collection = ds.meta.get("collection", {})
    if collection.get("frames_per_second"):
        out["frames_per_second_last_run"] = round(collection["frames_per_second"], 1)
        out["workers"] = collection["workers"]
        out["backend"] = collection.get("backend")
    return out


@hydra.main(version_base=None, config_path="configs", config_name="collect_data")
def main(cfg: DictConfig) -> None:
    check_booleans(cfg, ["overwrite", "verify", "progress"])  # overwrite=no is the string "no": true in Python
    start = time.perf_counter()
    if cfg.env_kwargs is None:
        env_kwargs = reference_env_kwargs(cfg.env.name)  # TwoRoom: episodes end on success
    else:
        env_kwargs = OmegaConf.to_container(cfg.env_kwargs, resolve=True)
    ds = collect_dataset(
        cfg.env.name,
        cfg.out_dir,
        episodes=cfg.episodes,
        resolution=cfg.resolution,
        workers=cfg.workers,
        seed=cfg.seed,
        policy=cfg.policy,
        max_steps=cfg.max_steps,
        progress=cfg.progress,
        episodes_per_shard=cfg.episodes_per_shard,
        overwrite=cfg.overwrite,
        backend=cfg.backend,
        env_kwargs=env_kwargs,
        verify=False,  # below, timed and reported
        pixel_storage=cfg.pixel_storage,
    )
    verified = None
    if cfg.verify:
        t0 = time.perf_counter()
        columns = verify_dataset(ds)  # raises CorruptDatasetError naming a changed column
        verified = f"{len(columns)} columns in {time.perf_counter() - t0:.1f} s" if columns else "no checksums recorded"
    info = summary(ds)
    if verified is not None:
        info["checksums_verified"] = verified
    info["wall_seconds"] = round(time.perf_counter() - start, 1)
    width = max(map(len, info))
    print(f"dataset {info['path']}")
    for key, value in info.items():
        print(f"  {key:<{width}}  {value}")


if __name__ == "__main__":
    main()
