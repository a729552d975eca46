"""Compressed frame storage: bytes per frame per env and codec, clip-sampling throughput, training speed.

    python benchmarks/bench_frames.py                       # all three parts (~25 min on 2 cores)
    python benchmarks/bench_frames.py --parts sizes --episodes 200 --resolutions 224 64
    python benchmarks/bench_frames.py --parts sampling training
    python benchmarks/bench_frames.py --quick               # a smoke run (tests/test_benchmarks.py)

Parts (each writes its entry of benchmarks/results/frames.json, with the machine record):

* ``sizes``: per env and resolution, ``--episodes`` episodes collected as the paper preset collects them
  (the env's reference data protocol and episode limit; the library's default zstd storage), then the
  bytes per frame of raw (H * W * 3) and of each candidate codec: zstd levels 1 and 3 over chunks of 1 / 4 / 16
  frames of one episode, zstd 9 and 19 per frame, lz4 (when installed), PNG and WebP lossless (opencv). zstd-3 / 1 frame is the
  collected dataset's own file; the other codecs are measured on every frame (zstd, lz4) or on every
  ``--image-stride``-th frame of every episode (PNG, WebP: their encoders take ~0.5-5 ms per frame).
  The extrapolation to the paper preset's 10,000 episodes uses the measured frames per episode.
* ``sampling``: frames per second of the uint8 clip frames (``dataset.pixels.index_select``, what the
  storage costs; on a GPU run the float conversion happens on the GPU) and of a whole
  ``make_clip_replay_buffer(...).sample()`` on the CPU (clips of 4 frames,
  frameskip 5, batch 64 at 64 px / 32 at 224 px) from a raw and from a compressed copy of the same
  PushT episodes (200; 100 at 224 px), with 1 and 2 decode threads, alternated batch by batch.
* ``training``: cpu-preset training steps per second (sample + forward + backward + AdamW, the Trainer's
  work per step) on TwoRoom 64 px stored raw vs compressed, alternated in blocks of ``--block-steps``
  steps; the ratio with a bootstrap interval over the blocks.

Run it alone on the machine: the numbers are wall-clock rates.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_record, print_machine  # noqa: E402

from aniso_rl.data import collect_dataset, load_dataset, make_clip_replay_buffer, reference_env_kwargs  # noqa: E402

RESULTS = Path(__file__).parent / "results"
ENVS = ("tworoom", "pusht", "reacher", "cube")
PAPER_EPISODES = 10_000


def _zstd(level: int):
    import zstandard

    c = zstandard.ZstdCompressor(level=level)
    return lambda frames: len(c.compress(frames.tobytes()))


def _lz4():
    try:
        import lz4.frame
    except ImportError:
        return None
    return lambda frames: len(lz4.frame.compress(frames.tobytes()))


def _image(ext: str, params: list[int]):
    import cv2

    return lambda frames: sum(len(cv2.imencode(ext, f, params)[1]) for f in frames)


def codec_sizes(ds, image_stride: int) -> dict:
    """Bytes per frame of each candidate codec over the dataset's episodes (see the module doc)."""
    import cv2

    candidates = {f"zstd-{lvl}/{chunk}": (_zstd(lvl), chunk, 1) for lvl in (1, 3) for chunk in (1, 4, 16)}
    candidates["zstd-9/1"] = (_zstd(9), 1, 1)
    candidates["zstd-19/1"] = (_zstd(19), 1, image_stride)  # ~30x slower to encode than level 3
    if _lz4() is not None:
        candidates["lz4/1"] = (_lz4(), 1, 1)
    candidates["png-3/1"] = (_image(".png", [cv2.IMWRITE_PNG_COMPRESSION, 3]), 1, image_stride)
    candidates["webp-lossless/1"] = (_image(".webp", [cv2.IMWRITE_WEBP_QUALITY, 101]), 1, image_stride)
    totals = {name: [0, 0] for name in candidates}  # bytes, frames
    ids, offsets, lengths = ds.episode_bounds()
    for first, n in zip(offsets.tolist(), lengths.tolist()):
        frames = ds.pixels[first:first + n].numpy()
        for name, (encode, chunk, stride) in candidates.items():
            kept = frames[::stride] if stride > 1 else frames
            for a in range(0, len(kept), chunk):
                totals[name][0] += encode(np.ascontiguousarray(kept[a:a + chunk]))
            totals[name][1] += len(kept)
    return {name: {"bytes_per_frame": b / f, "frames_measured": f} for name, (b, f) in totals.items()}


def sizes(args, root: Path) -> dict:
    out = {}
    for env in args.envs:
        for res in args.resolutions:
            path = root / f"{env}_{res}"
            t0 = time.perf_counter()
            ds = collect_dataset(env, path, episodes=args.episodes, resolution=res, workers=args.workers, seed=0,
                                 backend="gymnasium", env_kwargs=reference_env_kwargs(env), progress=not args.quick)
            collect_s = time.perf_counter() - t0
            raw = res * res * 3
            stored = ds.meta["pixel_storage"]["bytes"] / ds.num_frames
            t0 = time.perf_counter()
            codecs = codec_sizes(ds, args.image_stride)
            frames_per_episode = ds.num_frames / ds.num_episodes
            entry = {
                "episodes": ds.num_episodes, "frames": ds.num_frames, "frames_per_episode": frames_per_episode,
                "raw_bytes_per_frame": raw, "stored_bytes_per_frame": stored, "stored_fraction": stored / raw,
                "codecs": {k: {**v, "fraction": v["bytes_per_frame"] / raw} for k, v in codecs.items()},
                "paper_dataset_gb": {"raw": PAPER_EPISODES * frames_per_episode * raw / 1e9,
                                     "stored": PAPER_EPISODES * frames_per_episode * stored / 1e9},
                "collect_seconds": collect_s, "codec_seconds": time.perf_counter() - t0,
            }
            out[f"{env}_{res}"] = entry
            best = min(codecs.items(), key=lambda kv: kv[1]["bytes_per_frame"])
            print(f"{env:8s} {res:3d} px  raw {raw:6d} B  stored (zstd-3/1) {stored:8.0f} B = {100 * stored / raw:5.1f} %"
                  f"  best {best[0]} {100 * best[1]['bytes_per_frame'] / raw:5.1f} %"
                  f"  paper 10k episodes: {entry['paper_dataset_gb']['raw']:7.1f} GB raw, "
                  f"{entry['paper_dataset_gb']['stored']:6.1f} GB stored", flush=True)
            if not args.keep_data and res != 64 or args.quick:
                shutil.rmtree(path, ignore_errors=True)
    return out


def _raw_copy(ds, path: Path):
    """The same episodes as ``ds`` stored raw (a recollection with pixel_storage="raw")."""
    m = ds.meta
    return collect_dataset(m["env_name"], path, episodes=m["num_episodes"], resolution=m["resolution"], workers=2,
                           seed=m["seed"], backend="gymnasium", env_kwargs=m["env_kwargs"], pixel_storage="raw",
                           max_steps=m["max_steps"], progress=False)


def sampling(args, root: Path) -> dict:
    out = {}
    for res in args.resolutions:
        episodes = 40 if args.quick else (200 if res <= 96 else 100)  # 100 at 224 px: 4.5 GB raw, in the page cache
        packed = collect_dataset("pusht", root / f"sampling_{res}", episodes=episodes, resolution=res, workers=2,
                                 seed=0, backend="gymnasium", env_kwargs=reference_env_kwargs("pusht"),
                                 max_steps=60 if args.quick else None, progress=False)
        raw = _raw_copy(packed, root / f"sampling_{res}_raw")
        batch = 64 if res <= 96 else 32
        sources = {"raw": raw.pixels, "zstd_1thread": packed.frames, "zstd_2threads": packed.frames.with_threads(2)}
        buffers = {"raw": make_clip_replay_buffer(raw, batch_size=batch, seed=0, split="all"),
                   "zstd_1thread": make_clip_replay_buffer(packed, batch_size=batch, seed=0, split="all"),
                   "zstd_2threads": make_clip_replay_buffer(packed, batch_size=batch, seed=0, split="all",
                                                            decode_threads=2)}
        gen = torch.Generator().manual_seed(0)

        def clip_rows() -> torch.Tensor:  # batch clips of 4 frames 5 rows apart, as ClipTransform gathers
            starts = torch.randint(0, packed.num_frames - 16, (batch, 1), generator=gen)
            return (starts + torch.arange(0, 20, 5)).reshape(-1)

        gather = {name: [] for name in sources}
        times = {name: [] for name in buffers}
        for name in buffers:  # warm-up: page cache, thread pools
            for _ in range(3):
                buffers[name].sample()
                sources[name].index_select(0, clip_rows())
        for _ in range(args.sampling_batches):
            rows = clip_rows()
            for name, rb in buffers.items():
                t0 = time.perf_counter()
                sources[name].index_select(0, rows)
                gather[name].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                rb.sample()
                times[name].append(time.perf_counter() - t0)
        frames = batch * 4
        out[str(res)] = {name: {"frames_per_second": frames / float(np.median(t)),
                                "uint8_frames_per_second": frames / float(np.median(gather[name])),
                                "batch": batch, "batches": len(t)} for name, t in times.items()}
        print(f"sampling {res:3d} px, {batch} clips of 4 frames (uint8 gather / full CPU sample): " + ", ".join(
            f"{n} {v['uint8_frames_per_second']:8.0f} / {v['frames_per_second']:6.0f} frames/s"
            for n, v in out[str(res)].items()), flush=True)
        for path in (packed.path, raw.path):
            shutil.rmtree(path, ignore_errors=True)
    return out


def training(args, root: Path) -> dict:
    from omegaconf import OmegaConf

    from aniso_rl.data import make_clip_replay_buffer
    from aniso_rl.training import make_lewm_loss, make_optimizer, make_world_model

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from presets import load_preset

    preset = load_preset("cpu")
    episodes = 40 if args.quick else 200
    packed = collect_dataset("tworoom", root / "train_zstd", episodes=episodes, resolution=int(preset.resolution),
                             workers=2, seed=0, backend="gymnasium", env_kwargs=reference_env_kwargs("tworoom"),
                             progress=False)
    raw = _raw_copy(packed, root / "train_raw")
    env_cfg = OmegaConf.load(Path(__file__).resolve().parents[1] / "recipes" / "configs" / "env" / "tworoom.yaml")
    steps = {}
    runners = {}
    for name, ds in (("raw", raw), ("zstd", packed)):
        torch.manual_seed(0)
        model = make_world_model(action_dim=int(env_cfg.action_dim), frameskip=int(env_cfg.frameskip),
                                 history=int(env_cfg.history), **OmegaConf.to_container(preset.model, resolve=True))
        loss = make_lewm_loss(model, kappa=2.0)
        opt = make_optimizer(loss.model_parameters(), loss.target_parameters())
        loss.attach(opt)
        rb = make_clip_replay_buffer(ds, num_frames=4, frameskip=int(env_cfg.frameskip),
                                     batch_size=int(preset.train.batch_size), seed=0)

        def step(loss=loss, opt=opt, rb=rb, model=model):
            out = loss(rb.sample())
            opt.zero_grad()
            (out["loss_prediction"] + out["loss_lambdareg"]).backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()

        runners[name] = step
        steps[name] = []
        for _ in range(3):
            step()
    block = 2 if args.quick else args.block_steps
    for _ in range(2 if args.quick else args.blocks):
        for name, step in runners.items():
            t0 = time.perf_counter()
            for _ in range(block):
                step()
            steps[name].append(block / (time.perf_counter() - t0))
    a, b = np.array(steps["zstd"]), np.array(steps["raw"])
    rng = np.random.default_rng(0)
    boot = [a[i].mean() / b[i].mean() for i in rng.integers(0, len(a), (2000, len(a)))]
    out = {"steps_per_second": {"raw": float(b.mean()), "zstd": float(a.mean())},
           "ratio_zstd_over_raw": float(a.mean() / b.mean()), "ratio_ci95": [float(np.percentile(boot, 2.5)),
                                                                            float(np.percentile(boot, 97.5))],
           "blocks": len(a), "block_steps": block, "batch": int(preset.train.batch_size),
           "resolution": int(preset.resolution), "episodes": episodes}
    print(f"training (cpu preset, TwoRoom {preset.resolution} px): raw {b.mean():.2f} steps/s, zstd {a.mean():.2f} "
          f"steps/s, ratio {out['ratio_zstd_over_raw']:.3f} [{out['ratio_ci95'][0]:.3f}, {out['ratio_ci95'][1]:.3f}]")
    for ds in (packed, raw):
        shutil.rmtree(ds.path, ignore_errors=True)
    return out


def report(result: dict) -> str:
    """Markdown tables of a frames.json (docs/data.md)."""
    lines = []
    sizes = result.get("sizes")
    if sizes:
        cpu = result.get("sizes_machine", result["machine"])["cpu"]["model"]
        names = list(next(iter(sizes.values()))["codecs"])
        lines += [f"Bytes per frame as a percentage of raw (`H * W * 3`), {next(iter(sizes.values()))['episodes']} "
                  f"episodes per env collected as the paper preset collects them ({cpu}); `zstd-L/C`: zstd level L "
                  "over chunks of C frames of one episode; **stored**: the default, the dataset's own file.", "",
                  "| env | px | frames | raw B/frame | **stored** | " + " | ".join(names) + " | 10,000 episodes raw / stored |",
                  "|---|---|---|---|---|" + "---|" * len(names) + "---|"]
        for key, e in sizes.items():
            env, res = key.rsplit("_", 1)
            cells = [f"{100 * e['codecs'][n]['fraction']:.1f}" for n in names]
            lines.append(f"| {env} | {res} | {e['frames']} | {e['raw_bytes_per_frame']} | **{100 * e['stored_fraction']:.1f}** | "
                         + " | ".join(cells) + f" | {e['paper_dataset_gb']['raw']:.1f} GB / {e['paper_dataset_gb']['stored']:.1f} GB |")
        lines.append("")
    sampling = result.get("sampling")
    if sampling:
        cpu = result.get("sampling_machine", result["machine"])
        lines += [f"Clip sampling, frames per second (PushT, clips of 4 frames 5 rows apart; {cpu['cpu']['model']}, "
                  f"{cpu['threads']} torch threads; median over alternated batches):", "",
                  "| px | batch (clips) | what | raw | zstd, 1 decode thread | zstd, 2 decode threads |",
                  "|---|---|---|---|---|---|"]
        for res, e in sampling.items():
            for what, key in (("uint8 clip frames", "uint8_frames_per_second"),
                              ("whole sample (CPU, float model pixels)", "frames_per_second")):
                lines.append(f"| {res} | {e['raw']['batch']} | {what} | {e['raw'][key]:,.0f} | "
                             f"{e['zstd_1thread'][key]:,.0f} | {e['zstd_2threads'][key]:,.0f} |")
        lines.append("")
    training = result.get("training")
    if training:
        cpu = result.get("training_machine", result["machine"])
        lo, hi = training["ratio_ci95"]
        lines += [f"cpu-preset training on TwoRoom {training['resolution']} px (batch {training['batch']}, {cpu['cpu']['model']}, "
                  f"{cpu['threads']} threads; {training['blocks']} alternated blocks of {training['block_steps']} steps): "
                  f"raw {training['steps_per_second']['raw']:.2f} steps/s, zstd {training['steps_per_second']['zstd']:.2f} "
                  f"steps/s, ratio {training['ratio_zstd_over_raw']:.3f} [{lo:.3f}, {hi:.3f}] (95 % bootstrap over blocks).", ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="+", default=["sizes", "sampling", "training"],
                        choices=["sizes", "sampling", "training"])
    parser.add_argument("--envs", nargs="+", default=list(ENVS), choices=list(ENVS))
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--resolutions", nargs="+", type=int, default=[224, 64])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--image-stride", type=int, default=10, help="PNG / WebP / zstd-19: every n-th frame")
    parser.add_argument("--sampling-batches", type=int, default=40)
    parser.add_argument("--blocks", type=int, default=8)
    parser.add_argument("--block-steps", type=int, default=10)
    parser.add_argument("--data-root", type=Path, default=None, help="where the datasets are collected (a temp dir)")
    parser.add_argument("--keep-data", action="store_true", help="keep the 224 px datasets of the sizes part")
    parser.add_argument("--quick", action="store_true", help="a smoke run: 3 episodes, 16 px, 2 blocks")
    parser.add_argument("--out", type=Path, default=RESULTS / "frames.json")
    parser.add_argument("--report", action="store_true", help="print the Markdown tables of --out and exit")
    args = parser.parse_args()
    if args.report:
        print(report(json.loads(args.out.read_text())))
        return
    if args.quick:
        args.episodes, args.resolutions, args.image_stride, args.sampling_batches = 3, [16], 1, 2
    threads = torch.get_num_threads()
    record = machine_record(threads)
    print_machine(record)
    root = Path(args.data_root or tempfile.mkdtemp(prefix="bench_frames_"))
    root.mkdir(parents=True, exist_ok=True)
    result = json.loads(args.out.read_text()) if args.out.is_file() and not args.quick else {}
    result["machine"] = record
    for part in args.parts:
        result[part] = {"sizes": sizes, "sampling": sampling, "training": training}[part](args, root)
        result[part + "_machine"] = record
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")  # after each part: a long run keeps what it measured
    if args.data_root is None:
        shutil.rmtree(root, ignore_errors=True)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
