"""Benchmark: dataset collection frames/s (1 and 2 workers, both backends) and clip-replay batch time.

Collection: wall-clock frames/s of a whole ``collect_dataset`` call (worker start-up, shard writes and
the final concatenation included) at 64 px, for every env that imports, with workers=1 and workers=2
and both backends (``torchrl``: TorchRL GymEnv + env.rollout; ``gymnasium``: direct stepping; the
rows are identical). The baseline measured in the same run is the env's own step + render + policy
rate in a bare gymnasium loop, so the ratios show what the collection machinery costs.

Replay: median time of ``buffer.sample()`` for a batch of 128 clips (4 frames, frameskip 5) at 64 px
from the TwoRoom dataset collected above (2 threads, as in training), against the stock layout whose
storage copies all 20 rows' pixels with advanced indexing (the ratio is what gathering only the kept
frames with ``index_select`` saves), and with ``prefetch=2`` (background threads).

    python benchmarks/bench_collection.py [--envs tworoom pusht] [--scale 1.0]

Writes benchmarks/results/collection.json and prints a table. The machine is shared: the JSON records
the load average before and after.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"
import aniso_envs  # noqa: E402,F401  (defaults MUJOCO_GL=egl before torch / torchrl import mujoco)

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402

RESULTS = Path(__file__).parent / "results"
# episodes per run: roughly 10-30 s of single-worker collection each on this machine
EPISODES = {"tworoom": 300, "pusht": 80, "reacher": 25, "cube": 15}


def bare_gym_fps(name: str, episodes: int, resolution: int) -> float:
    """Frames/s of env.step + render + scripted policy in a plain gymnasium loop (no recording)."""
    import gymnasium as gym

    import aniso_envs
    from aniso_envs.policies import make_policy

    env = gym.make(aniso_envs.ENV_IDS[name], resolution=resolution)
    frames, start = 0, time.perf_counter()
    for e in range(episodes):
        obs, _ = env.reset(seed=e)
        policy = make_policy(name, env.action_space, e)
        policy.reset(obs)
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            frames += 1
            done = terminated or truncated
    env.close()
    return frames / (time.perf_counter() - start)


def collection_fps(name: str, out: Path, episodes: int, workers: int, backend: str, resolution: int) -> dict:
    from aniso_rl.data import collect_dataset

    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    # raw frames: the stock-storage comparison of replay_times reads "pixels" from the rows (compressed
    # storage: benchmarks/bench_frames.py)
    ds = collect_dataset(
        name, out, episodes=episodes, resolution=resolution, workers=workers, backend=backend, progress=False,
        pixel_storage="raw",
    )
    wall = time.perf_counter() - start
    startup = ds.meta["collection"]["startup_seconds"] or 0.0
    return {
        "frames": ds.num_frames,
        "seconds": round(wall, 2),
        "fps": round(ds.num_frames / wall, 1),
        # worker start-up (process + imports) until the first episode: amortised on real dataset sizes
        "startup_seconds": round(startup, 2),
        "fps_after_startup": round(ds.num_frames / max(wall - startup, 1e-9), 1),
    }


def replay_times(path: Path, batches: int = 30) -> dict:
    from torchrl.data import TensorDictReplayBuffer, TensorStorage

    from aniso_rl.data import ClipTransform, EpisodeSliceSampler, load_dataset, make_clip_replay_buffer

    torch.set_num_threads(2)  # training uses both cores; sampling runs inside it
    ds = load_dataset(path)

    mins = {}

    def timed(sample, name) -> float:
        for _ in range(3):
            sample()
        times = []
        for _ in range(batches):
            t0 = time.perf_counter()
            sample()
            times.append(time.perf_counter() - t0)
        mins[name] = round(min(times) * 1000, 1)  # the least disturbed sample on a shared machine
        return statistics.median(times) * 1000

    rb = make_clip_replay_buffer(ds, batch_size=128, split="train", seed=0)
    shape = tuple(rb.sample()["pixels"].shape)
    ours = timed(rb.sample, "ours")
    stock = TensorDictReplayBuffer(
        storage=TensorStorage(ds.rows),
        sampler=EpisodeSliceSampler(
            slice_len=20, traj_key="episode", strict_length=True, output_layout="batch_time",
            truncated_key=None, init_key=None, cache_values=True,
        ),
        transform=ClipTransform(4, 5, ds.action_mean, ds.action_std),
    )
    all_rows = timed(lambda: stock.sample(128 * 20, include_info=False), "stock")
    pre = make_clip_replay_buffer(ds, batch_size=128, split="train", seed=0, prefetch=2)
    prefetched = timed(pre.sample, "prefetch")
    return {
        "dataset_frames": ds.num_frames,
        "batch_pixels_shape": list(shape),
        "ms_per_batch": round(ours, 1),
        "ms_per_batch_stock_storage_all_20_rows": round(all_rows, 1),
        "speedup_vs_stock": round(all_rows / ours, 2),
        "ms_per_batch_prefetch2": round(prefetched, 1),
        "min_ms": mins,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(EPISODES))
    parser.add_argument("--scale", type=float, default=1.0, help="multiply the episode counts")
    parser.add_argument("--resolution", type=int, default=64)
    args = parser.parse_args()

    load_before = os.getloadavg()
    tmp = Path(tempfile.mkdtemp(prefix="bench_collection_"))
    results: dict = {}
    try:
        for name in args.envs:
            episodes = max(2, int(EPISODES.get(name, 10) * args.scale))
            entry: dict = {"episodes": episodes}
            try:
                entry["bare_gym_fps_1proc"] = round(bare_gym_fps(name, max(2, episodes // 4), args.resolution), 1)
                for backend in ("torchrl", "gymnasium"):
                    for workers in (1, 2):
                        out_dir = tmp / f"{name}_{backend}_{workers}"
                        run = collection_fps(name, out_dir, episodes, workers, backend, args.resolution)
                        run["ratio_to_bare_gym"] = round(run["fps"] / entry["bare_gym_fps_1proc"], 2)
                        entry[f"{backend}_w{workers}"] = run
                        print(f"{name:8s} {backend:9s} workers={workers}: {run['fps']:8.1f} frames/s", flush=True)
            except Exception as err:  # an env that is missing or broken is reported, not fatal
                entry["error"] = f"{type(err).__name__}: {err}"
                entry["traceback"] = traceback.format_exc(limit=3)
            results[name] = entry
        replay = None
        if (tmp / "tworoom_gymnasium_2" / "COMPLETE").exists():
            replay = replay_times(tmp / "tworoom_gymnasium_2")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    out = {
        "benchmark": "dataset collection frames/s (wall clock of collect_dataset) and clip replay sampling",
        "resolution": args.resolution,
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "torch": torch.__version__},
        "collection": results,
        "replay_batch_128_clips": replay,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "collection.json").write_text(json.dumps(out, indent=2) + "\n")

    print(f"\ncollection at {args.resolution} px, frames/s (wall clock; bare gym loop = env+policy only)")
    print(f"{'env':8s} {'bare gym':>9s} {'torchrl w1':>11s} {'torchrl w2':>11s} {'gym w1':>9s} {'gym w2':>9s}")
    for name, entry in results.items():
        if "error" in entry:
            print(f"{name:8s} error: {entry['error']}")
            continue
        cells = [entry[f"{b}_w{w}"]["fps"] for b in ("torchrl", "gymnasium") for w in (1, 2)]
        bare = entry["bare_gym_fps_1proc"]
        print(f"{name:8s} {bare:9.0f} {cells[0]:11.0f} {cells[1]:11.0f} {cells[2]:9.0f} {cells[3]:9.0f}")
    if replay:
        print(
            f"\nreplay: 128 clips x 4 frames at 64 px: {replay['ms_per_batch']} ms/batch "
            f"({replay['ms_per_batch_stock_storage_all_20_rows']} ms through the stock storage copying all 20 rows, "
            f"{replay['ms_per_batch_prefetch2']} ms with prefetch=2)"
        )
    print(f"wrote {RESULTS / 'collection.json'}")


if __name__ == "__main__":
    main()
