"""Benchmark: env step + render frames/s of the aniso_envs environments at 64 and 224 px (one thread).

Each env is made with ``gym.make(id, resolution=r)`` (the path data collection takes), stepped with
pre-drawn uniform random actions for ``--seconds`` (resetting at the end of an episode, resets
included), and every step renders its ``pixels`` observation. Targets at 64 px (issue 3):
TwoRoom >= 3000, PushT >= 1500, Reacher >= 400, Cube >= 80 frames/s; PointMaze (UMaze and Medium,
issue 13) >= 120 frames/s, what gymnasium-robotics' own renderer gave at 64 px with shadows on. An env
that fails to import or build is skipped with a note in the JSON. Writes benchmarks/results/envs.json and prints a table.

    python benchmarks/bench_envs.py [--seconds 2] [--envs tworoom pusht] [--resolutions 64 224]
"""

from __future__ import annotations

import os

# An env benchmark: one thread (set before numpy / torch / mujoco import their thread pools).
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"
import aniso_envs  # noqa: E402,F401  (defaults MUJOCO_GL=egl before anything imports mujoco)

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

RESULTS = Path(__file__).parent / "results"
TARGETS_64 = {
    "tworoom": 3000.0,
    "pusht": 1500.0,
    "reacher": 400.0,
    "cube": 80.0,
    "pointmaze": 120.0,
    "pointmaze_medium": 120.0,
}


def _limit_torch_threads() -> None:
    try:
        import torch
    except ImportError:  # the envs never need torch
        return
    torch.set_num_threads(1)


def _cpu_model() -> str:
    """The CPU model name (lscpu's "Model name"), from /proc/cpuinfo where it exists."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def bench_env(env_id: str, resolution: int, seconds: float, seed: int = 0) -> dict:
    """Frames/s of ``step`` (rendering its pixels) for one env and resolution."""
    env = gym.make(env_id, resolution=resolution, disable_env_checker=True)
    try:
        rng = np.random.default_rng(seed)
        space = env.action_space
        actions = rng.uniform(space.low, space.high, size=(4096, *space.shape)).astype(space.dtype)
        obs, _ = env.reset(seed=seed)
        has_pixels = isinstance(obs, dict) and "pixels" in obs
        if has_pixels and obs["pixels"].shape != (resolution, resolution, 3):
            raise RuntimeError(f"pixels shape {obs['pixels'].shape} != {(resolution, resolution, 3)}")
        for i in range(10):  # warm-up (first render, caches)
            env.step(actions[i])
        env.reset(seed=seed + 1)
        frames, resets, i = 0, 0, 0
        c0, t0 = time.process_time(), time.perf_counter()
        deadline = t0 + seconds
        while True:
            obs, _, terminated, truncated, _ = env.step(actions[i % len(actions)])
            if not has_pixels:
                env.render()
            frames += 1
            i += 1
            if terminated or truncated:
                env.reset()
                resets += 1
            if frames % 16 == 0 and time.perf_counter() >= deadline:
                break
        elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        env.close()
    # Wall-clock frames/s is the number that counts; CPU-time frames/s shows what the env itself
    # costs when other processes share the cores (they are equal on an idle machine).
    return {"fps": frames / elapsed, "fps_cpu": frames / cpu, "frames": frames, "resets": resets}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="timed seconds per env and resolution")
    parser.add_argument("--envs", nargs="+", default=list(TARGETS_64), choices=list(TARGETS_64))
    parser.add_argument("--resolutions", nargs="+", type=int, default=[64, 224])
    parser.add_argument("--out", type=Path, default=RESULTS / "envs.json")
    args = parser.parse_args()
    _limit_torch_threads()

    import aniso_envs  # registers the ids

    results: dict[str, dict] = {}
    for name in args.envs:
        env_id = aniso_envs.ENV_IDS[name]
        entry: dict = {"env_id": env_id, "target_fps_64": TARGETS_64[name], "fps": {}, "fps_cpu": {}}
        try:
            for res in args.resolutions:
                run = bench_env(env_id, res, args.seconds)
                entry["fps"][str(res)] = round(run["fps"], 1)
                entry["fps_cpu"][str(res)] = round(run["fps_cpu"], 1)
        except Exception as exc:  # an env still being written, or a missing optional backend
            entry.update(skipped=True, note=f"failed: {type(exc).__name__}: {exc}")
            entry["traceback_tail"] = traceback.format_exc().strip().splitlines()[-3:]
        fps64 = entry["fps"].get("64")
        entry["pass"] = None if fps64 is None else bool(fps64 >= TARGETS_64[name])
        cpu64 = entry["fps_cpu"].get("64")
        entry["pass_cpu_time"] = None if cpu64 is None else bool(cpu64 >= TARGETS_64[name])
        results[name] = entry

    report = {
        "benchmark": "env step + render frames/s (gym.make, random actions, 1 thread)",
        "seconds_per_config": args.seconds,
        "load_average_before": list(os.getloadavg()),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpu_model": _cpu_model(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
        },
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    tmp.replace(args.out)  # never leave a half-written result behind

    cols = [str(r) for r in args.resolutions]
    print("frames/s, wall clock (CPU time)")
    print(f"{'env':<17}" + "".join(f"{c + ' px':>16}" for c in cols) + f"{'target@64':>11}{'pass':>7}")
    for name, entry in results.items():
        nan = float("nan")
        row = "".join(
            f"{entry['fps'].get(c, nan):>8.0f} ({entry['fps_cpu'].get(c, nan):>5.0f})" for c in cols
        )
        status = "skip" if entry.get("skipped") else ("yes" if entry["pass"] else "NO")
        print(f"{name:<17}{row}{entry['target_fps_64']:>11.0f}{status:>7}")
        if entry.get("skipped"):
            print(f"  note: {entry['note']}")
    print(f"load average before: {report['load_average_before'][0]:.2f}; wrote {args.out}")


if __name__ == "__main__":
    main()
