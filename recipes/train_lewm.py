"""Train LeWM (kappa = 1, SIGReg) or AnisoWM (kappa > 1, Lambda-Reg) on one environment, then plan; another
world model of ``aniso_rl.modules.WORLD_MODELS`` trains with the same loss (``preset.model.name``).

    python recipes/train_lewm.py                                  # TwoRoom, cpu preset, kappa 2
    python recipes/train_lewm.py env=pusht preset=paper device=cuda kappa=1
    torchrun --nproc_per_node 2 recipes/train_lewm.py preset=paper device=cuda   # DDP
    python recipes/train_lewm.py -m preset=smoke preset.model.latent_dim=32,64   # a sweep: one run dir per job
    python recipes/train_lewm.py planner=icem planner.optim_steps=20  # plan with iCEM (configs/planner/)
    python recipes/train_lewm.py preset.model.name=frozen_encoder      # the frozen-encoder baseline

Steps, top to bottom: collect the offline dataset if it is missing (scripted policy, both cores);
build the clip replay buffer (episode-level train/val split); build the world model, the loss and
LeWM's optimiser; train with checkpoints (resumes after an interruption); save the model; measure its
prediction loss on training vs held-out clips (eval mode); evaluate
planning with the LeWM protocol (and a random policy on the same pairs); print the success rates.
Under torchrun (DistributedDataParallel, global BatchNorm, the Lambda-Reg statistic all-reduced with the
same directions on every rank) the objective is the one-process objective on the same global batch;
rank 0 collects data, logs and evaluates.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from aniso_rl.data import check_dataset_compatible, collect_dataset, load_dataset, make_clip_replay_buffer
from aniso_rl.data.collection import reference_env_kwargs
from aniso_rl.data.storage import is_complete
from aniso_rl.envs.factory import resolve_env_id
from aniso_rl.eval.plots import plot_training_curves
from aniso_rl.eval.tables import retire_evaluation, write_json
from aniso_rl.training import (Trainer, check_train_settings, make_lewm_loss, make_optimization, make_world_model, save_world_model,
                               setup_distributed, training_steps)
from aniso_rl.training.loggers import SpectrumRecorder, make_logger
from aniso_rl.folder_lock import FolderLock
from aniso_rl.precision import describe_compute, resolve_precision
from aniso_rl.training.checkpoints import check_process_count, checkpoint_path
from aniso_rl.training.model_file import dataset_identity
from aniso_rl.validation import as_bool, as_int, as_real, check_booleans, check_device

log = logging.getLogger("train_lewm")

# Config keys that do not change what is trained: a resume may differ in these (out_dir: a run directory
# moved elsewhere resumes there; preset.eval / preset.planning / planner: the evaluation only; preset.cem: the
# planning budget's key in the configs of checkpoints written before the planner group, which resume).
# data_seed / data_policy only matter when a collection runs: a resumed run trains on the dataset it started on.
RESUMABLE_CHANGES = ("evaluate", "preset.eval", "preset.planning", "planner", "preset.cem", "out_dir", "workers",
                     "logger", "allow_config_change", "verify_data", "data_seed", "data_policy", "preset.data.policy", "require_data_seed", "fit_clips",
                     "pixel_storage", "decode_threads", "sample_ahead")


# Fields added to the configuration after runs were recorded without them, with the value those runs had:
# every run before the world-model registry trained LeWM, so its checkpoints resume as `preset.model.name=lewm`.
CONFIG_DEFAULTS = {"preset.model.name": "lewm"}


# The keys the default out_dir already names (env.name, preset.name, kappa, seed): a multirun job that
# overrides only these trains in the out_dir of the same single run.
NAMED_IN_OUT_DIR = ("env", "preset", "kappa", "seed")


def multirun_subdir(overrides: list[str], *, named_in_out_dir: bool = True) -> str:
    """The sub-directory of ``out_dir`` a multirun (``-m``) job trains in: its command-line ``overrides``
    that change training, sorted, ``key=value`` joined by ``,`` (hydra's ``override_dirname`` format; a
    ``/`` in a value becomes ``_``), without the :data:`RESUMABLE_CHANGES` keys and, when the default
    ``out_dir`` is used (``named_in_out_dir``), the keys it names (:data:`NAMED_IN_OUT_DIR`).

    Two jobs of a sweep that train differently get different directories (one directory for both made
    the second resume the first's checkpoint: ``ConfigMismatchError``); a rerun of the sweep resumes each.

    Example:
        >>> multirun_subdir(["preset=smoke", "preset.model.latent_dim=64", "logger=none", "preset.eval.num_pairs=8"])
        'preset.model.latent_dim=64'
        >>> multirun_subdir(["kappa=1", "preset=smoke"])  # the default out_dir names both
        ''
        >>> multirun_subdir(["env=pusht", "env.frameskip=10"])  # it names env.name, not env.frameskip
        'env.frameskip=10'
        >>> multirun_subdir(["kappa=1", "out_dir=/tmp/sweep"], named_in_out_dir=False)
        'kappa=1'
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    named = NAMED_IN_OUT_DIR if named_in_out_dir else ()

    def changes_training(key: str) -> bool:  # named keys: the group or value itself (preset.train.lr is not named)
        return key not in named and not any(key == k or key.startswith(k + ".") for k in RESUMABLE_CHANGES)

    lines = [o.input_line for o in OverridesParser.create().parse_overrides(list(overrides))
             if changes_training(o.key_or_group)]
    return ",".join(sorted(lines)).replace("/", "_")


def resolve_out_dir(cfg: DictConfig) -> None:
    """A multirun job's ``out_dir``: ``out_dir / multirun_subdir(its overrides)`` (hydra's record of the job:
    ``hydra.sweep.dir / <job number>``); a single run's (and a config composed outside ``hydra.main``) is
    left as it is, so its resume finds the same directory."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.types import RunMode

    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return
    hc = HydraConfig.get()
    overrides = list(hc.overrides.task)
    own_out_dir = any(o.key_or_group == "out_dir" for o in OverridesParser.create().parse_overrides(overrides))
    sub = multirun_subdir(overrides, named_in_out_dir=not own_out_dir)
    if sub:
        cfg.out_dir = str(Path(cfg.out_dir) / sub)
    log.info("multirun job %s: out_dir %s (hydra record: %s)", hc.job.num, cfg.out_dir, hc.runtime.output_dir)


def collect_if_missing(cfg: DictConfig, ctx) -> Path:
    data_dir = Path(cfg.data_dir)
    if ctx.is_main and not is_complete(data_dir):
        log.info("collecting %d %s episodes at %d px into %s", cfg.preset.data.episodes, cfg.env.name,
                 cfg.preset.resolution, data_dir)
        collect_dataset(cfg.env.name, data_dir, episodes=cfg.preset.data.episodes,
                        resolution=cfg.preset.resolution, workers=cfg.workers, seed=cfg.data_seed,
                        policy=cfg.data_policy, backend="gymnasium", env_kwargs=reference_env_kwargs(cfg.env.name),
                        pixel_storage=cfg.get("pixel_storage"))
    ctx.barrier()
    return data_dir


def check_data_seed(dataset, *, data_dir, data_seed: int, required: bool) -> None:
    """A dataset already on disk is used as it is, whatever seed collected it: say so when that is not
    ``data_seed``, and refuse it (before any training) when ``required`` (recipes/compare.py: every run of
    an env must train on the same episodes)."""
    seed = dataset.meta.get("seed")
    if seed is None or int(seed) == int(data_seed):
        return
    msg = (f"{data_dir} was collected with seed {seed}, not data_seed={data_seed}: this run trains on those "
           "episodes (move the dataset aside to collect the data_seed ones, or pass data_dir)")
    if required:
        raise RuntimeError(msg + "; require_data_seed=true refuses it")
    log.warning("%s", msg)


BOOLEAN_OPTIONS = ("evaluate", "verify_data", "allow_config_change", "require_data_seed", "preset.eval.parallel")


def evaluation_config(cfg: DictConfig):
    """The evaluation's settings: the preset's protocol and the ``planner`` group's planner on this run's split
    (its seed and validation fraction) and resolution."""
    from aniso_rl.eval import EvaluationConfig

    return EvaluationConfig.from_preset(cfg.preset, cfg.env, planner=cfg.planner, split_seed=cfg.split_seed,
                                        val_fraction=cfg.preset.train.val_fraction, resolution=cfg.preset.resolution)


def check_evaluation_settings(cfg: DictConfig):
    """The evaluation's settings (pairs, split, the planner and its options, offset, budget), validated before
    training: a bad one used to surface after the whole training run (hours at the paper preset). ``None``
    when the run does not evaluate."""
    return evaluation_config(cfg) if cfg.evaluate else None


def check_splits_before_training(dataset, cfg: DictConfig, evaluation) -> None:
    """A dataset whose held-out split cannot serve the fit measurement or the evaluation is refused before
    training (``val_fraction=0`` or a 1-episode dataset trained fully, then failed "split 'val' is empty")."""
    t = cfg.preset.train
    if cfg.fit_clips > 0:
        make_clip_replay_buffer(dataset, num_frames=t.num_frames, frameskip=cfg.env.frameskip, batch_size=1,
                                split="val", val_fraction=t.val_fraction, split_seed=cfg.split_seed, seed=0)
    if evaluation is not None:
        from aniso_rl.eval.protocol import sample_eval_pairs

        sample_eval_pairs(dataset, evaluation.num_pairs, evaluation.goal_offset, seed=evaluation.seed,
                          split=evaluation.split, val_fraction=t.val_fraction, split_seed=cfg.split_seed)


def open_loop_settings(t: DictConfig) -> tuple[int, float, bool]:
    """``preset.train.open_loop_steps`` / ``open_loop_coeff`` / ``open_loop_stop_gradient`` (absent: 0 / 1 / false,
    LeWM's loss; set them with ``+``), checked against the clip length before any data is read.

    Example:
        >>> from omegaconf import OmegaConf
        >>> open_loop_settings(OmegaConf.create({"num_frames": 4}))
        (0, 1.0, False)
        >>> open_loop_settings(OmegaConf.create({"num_frames": 6, "open_loop_steps": 5, "open_loop_stop_gradient": True}))
        (5, 1.0, True)
        >>> open_loop_settings(OmegaConf.create({"num_frames": 4, "open_loop_steps": 5}))
        Traceback (most recent call last):
        ...
        ValueError: preset.train.open_loop_steps=5 needs clips of at least 6 frames: set preset.train.num_frames=6 (it is 4)
    """
    steps = as_int("preset.train.open_loop_steps", t.get("open_loop_steps", 0), low=0)
    coeff = as_real("preset.train.open_loop_coeff", t.get("open_loop_coeff", 1.0), low=0.0)
    stop = t.get("open_loop_stop_gradient", False)
    if not isinstance(stop, bool):
        raise ValueError(f"preset.train.open_loop_stop_gradient must be true or false, got {stop!r}")
    if steps and int(t.num_frames) < steps + 1:
        raise ValueError(f"preset.train.open_loop_steps={steps} needs clips of at least {steps + 1} frames: set "
                         f"preset.train.num_frames={steps + 1} (it is {t.num_frames})")
    return steps, coeff, stop


def train(cfg: DictConfig) -> dict:
    # 1. Everything that can be checked without data first: a bad kappa, device or logger must not wait
    #    for a collection that takes minutes (cpu preset) to hours (paper preset).
    check_booleans(cfg, BOOLEAN_OPTIONS)  # evaluate=no is the string "no": true in Python
    for name in ("seed", "split_seed", "data_seed"):
        as_int(name, cfg[name], low=0)
    check_device(cfg.device)
    resolve_precision(cfg.preset.precision, cfg.device)  # validates the name before any work
    ctx = setup_distributed(cfg.device)
    rank, world, device = ctx.rank, ctx.world, ctx.device
    env_id = resolve_env_id(cfg.env.name)
    t = cfg.preset.train
    check_train_settings(batch_size=t.batch_size, steps=t.steps, epochs=t.epochs, lr=t.lr,
                         weight_decay=t.weight_decay, warmup_fraction=t.warmup_fraction, grad_clip=t.grad_clip,
                         num_frames=t.num_frames, val_fraction=t.val_fraction, log_every=t.log_every,
                         checkpoint_every=t.checkpoint_every, world=world)
    if isinstance(cfg.fit_clips, bool) or not isinstance(cfg.fit_clips, int) or cfg.fit_clips < 0:
        raise ValueError(f"fit_clips must be an integer >= 0 (0: skip the fit measurement), got {cfg.fit_clips!r}")
    evaluation = check_evaluation_settings(cfg)
    out_dir = Path(cfg.out_dir)
    # A run folder holds one layout of checkpoints: a run resumed with another process count would start
    # from step 0 and replace model.pt, metrics.csv and result.json beside the other layout's checkpoints.
    check_process_count(out_dir, world)
    torch.manual_seed(cfg.seed)  # the same initial model on every rank (DDP also broadcasts rank 0's)
    frameskip = cfg.env.frameskip
    model = make_world_model(action_dim=cfg.env.action_dim, frameskip=frameskip, history=cfg.env.history,
                             device=device, **OmegaConf.to_container(cfg.preset.model, resolve=True))
    open_loop_steps, open_loop_coeff, open_loop_stop_gradient = open_loop_settings(t)
    loss = make_lewm_loss(model, kappa=cfg.kappa, coeff=cfg.coeff, num_directions=cfg.num_directions,
                          seed=cfg.seed, process_group=ctx.process_group, open_loop_steps=open_loop_steps,
                          open_loop_coeff=open_loop_coeff, open_loop_stop_gradient=open_loop_stop_gradient)
    # out_dir/metrics.csv (every logger but "none"), plus TensorBoard / W&B event files if chosen
    logger = make_logger(cfg.logger, out_dir, f"{cfg.env.name}_kappa{cfg.kappa}", create=ctx.is_main)

    # 2. Data: collected once (rank 0), checked against the env it is meant for.
    out_dir.mkdir(parents=True, exist_ok=True)
    dataset = load_dataset(collect_if_missing(cfg, ctx), verify=cfg.verify_data)
    check_dataset_compatible(dataset, env_name=env_id, resolution=cfg.preset.resolution,
                             action_dim=cfg.env.action_dim)
    check_data_seed(dataset, data_dir=cfg.data_dir, data_seed=cfg.data_seed, required=cfg.require_data_seed)
    check_splits_before_training(dataset, cfg, evaluation)
    # Every rank samples the same global batch of B clips (same seed) and trains on its B / W shard, so
    # a W-process run sees exactly the clips of a one-process run (tests/reliability/test_ddp_recipe.py).
    sample_ahead = device.type == "cuda" if str(cfg.sample_ahead) == "auto" else as_bool("sample_ahead", cfg.sample_ahead)
    replay = make_clip_replay_buffer(dataset, num_frames=t.num_frames, frameskip=frameskip,
                                     batch_size=t.batch_size, split="train", val_fraction=t.val_fraction,
                                     split_seed=cfg.split_seed, device=device, seed=cfg.seed + 1,
                                     decode_threads=as_int("decode_threads", cfg.decode_threads, low=1),
                                     sample_ahead=sample_ahead)
    shard = t.batch_size // world
    sample = replay.sample if world == 1 else (lambda: replay.sample()[rank * shard:(rank + 1) * shard])
    steps, horizon = training_steps(num_clips=replay.num_clips, batch_size=t.batch_size, epochs=t.epochs,
                                    steps=t.steps, schedule_epochs=t.schedule_epochs)
    optimizer, scheduler = make_optimization(loss, total_steps=horizon, lr=t.lr, weight_decay=t.weight_decay,
                                             warmup_fraction=t.warmup_fraction, adam_eps=t.adam_eps)

    # 3. Train (resumes from the checkpoint of an interrupted run with the same configuration).
    # The dataset's identity (meta.json's fingerprint and a digest of its column checksums) is part of what
    # a checkpoint resumes only with: the same data_dir recollected with other episodes is another dataset.
    config = {**OmegaConf.to_container(cfg, resolve=True), "world_size": world,
              "dataset_identity": dataset_identity(dataset.meta)}
    if logger is not None:  # rank 0: out_dir/hparams.json, TensorBoard's hparams, the W&B run config
        logger.log_hparams(config)
    spectrum = SpectrumRecorder(out_dir / "target_spectrum.jsonl") if ctx.is_main and cfg.kappa > 1 else None
    torch.manual_seed(cfg.seed + rank)  # dropout masks: independent across ranks, reproducible per rank
    trainer = Trainer(loss, optimizer, sample, steps, scheduler=scheduler, device=device, precision=cfg.preset.precision,
                      grad_clip=t.grad_clip, logger=logger, log_every=t.log_every,
                      checkpoint_path=checkpoint_path(out_dir, rank, world),
                      checkpoint_every=t.checkpoint_every, config=config, config_ignore=RESUMABLE_CHANGES,
                      config_defaults=CONFIG_DEFAULTS,
                      allow_config_change=cfg.allow_config_change, process_group=ctx.process_group,
                      progress=ctx.is_main, callbacks=[spectrum] if spectrum else [],
                      extra_state={"replay_rng": (replay.get_rng_state, replay.set_rng_state)})
    if trainer.maybe_resume():
        log.info("resumed at step %d / %d", trainer.step, steps)
    start_step = trainer.step
    if spectrum is not None:  # also at step 0: a run killed before its first checkpoint logged entries too
        spectrum.truncate_after(trainer.step)  # entries a killed run logged after its last checkpoint
    if logger is not None:  # also without a checkpoint (step 0): a run killed before its first one
        logger.truncate_after(trainer.step)  # metrics.csv rows the resume will log again
    t0 = time.time()
    metrics = trainer.train()
    train_seconds = time.time() - t0
    model_path = out_dir / "model.pt"
    if ctx.is_main:
        save_world_model(model_path, model, action_mean=dataset.action_mean, action_std=dataset.action_std,
                         env=cfg.env.name, env_id=env_id, resolution=cfg.preset.resolution,
                         action_dim=cfg.env.action_dim, frameskip=frameskip, split_seed=cfg.split_seed,
                         val_fraction=t.val_fraction, dataset=dataset.path, dataset_meta=dataset.meta,
                         kappa=cfg.kappa, run_config=config, target_variances=loss.target_variances())
    fit = None
    if ctx.is_main and cfg.fit_clips > 0:
        fit = fit_losses(model, dataset, cfg, device=device)
        log.info("prediction loss (eval mode, %d clips): train %.4f, held-out %.4f (x%.2f)", fit["clips"],
                 fit["train"], fit["val"], fit["val_over_train"])
    if logger is not None:  # rank 0: curves.png from metrics.csv (the whole run, resumes included)
        logger.flush()
        plot_training_curves(logger.path, out_dir / "curves.png", kappa=cfg.kappa if cfg.kappa > 1 else None,
                             title=f"{cfg.env.name}, kappa {cfg.kappa:g}")
    ctx.barrier()
    # train_seconds: this process's training only (a resumed run trained steps - resumed_at_step steps here)
    return {"rank": rank, "world": world, "steps": steps, "train_seconds": train_seconds, "resumed_at_step": start_step,
            "final_metrics": metrics, "prediction_loss": fit,
            # `auto` is bf16 on one machine, fp32 on another: what this run (and its evaluation) computed in
            "compute": describe_compute(cfg.preset.precision, device), "model_path": str(model_path), "dataset": str(dataset.path),
            "ctx": ctx}


FIT_BATCH = 256  # clips per forward pass of the fit measurement (fp32 pixels: 50 MB at 64 px, 620 MB at 224 px)


def fit_losses(model, dataset, cfg: DictConfig, *, device) -> dict:
    """The trained model's prediction loss on ``fit_clips`` training clips and as many held-out ones (eval
    mode, fixed sampling seed, so every run of a split sees the same clips): held-out / train well above 1
    says more data would help, ~1 says more steps or capacity would."""
    from aniso_rl.eval import teacher_forced_loss

    t = cfg.preset.train
    # No gradients here: clips go FIT_BATCH at a time whatever the training batch (the smoke preset's 8 made
    # the 2 x 4,096 clips 1,024 forward passes: 114 s of a profiled 6-step CI run on a loaded host; 2 x 16
    # passes of 256 took 18.6 s there).
    batch = min(FIT_BATCH, int(cfg.fit_clips))
    num_batches = -(-int(cfg.fit_clips) // batch)
    out = {"clips": batch * num_batches}
    for split in ("train", "val"):
        buffer = make_clip_replay_buffer(dataset, num_frames=t.num_frames, frameskip=cfg.env.frameskip, batch_size=batch,
                                         split=split, val_fraction=t.val_fraction, split_seed=cfg.split_seed,
                                         device=device, seed=0)
        out[split] = teacher_forced_loss(model, buffer.sample, num_batches=num_batches)
    out["val_over_train"] = out["val"] / out["train"]
    return out


def evaluate(cfg: DictConfig, model_path: str, dataset_path: str) -> dict:
    from aniso_rl.eval import evaluate_checkpoint

    return evaluate_checkpoint(model_path, dataset_path, evaluation_config(cfg), env_name=cfg.env.name,
                               out_dir=Path(cfg.out_dir) / "eval", device=cfg.device)


@hydra.main(config_path="configs", config_name="train_lewm", version_base=None)
def main(cfg: DictConfig) -> None:
    resolve_out_dir(cfg)  # a multirun job: its own run directory
    # One writer per run folder (two runs at once duplicated metrics.csv rows): rank 0 holds the lock until
    # the evaluation and result.json are written; a second run is refused, naming this process's pid.
    lock = FolderLock(cfg.out_dir, "training") if int(os.environ.get("RANK", "0")) == 0 else None
    if lock is not None:
        lock.acquire()
    try:
        run(cfg)
    finally:
        if lock is not None:
            lock.release()


def finished_result(cfg: DictConfig) -> dict | None:
    """The ``result.json`` of a finished run of exactly this configuration in ``out_dir`` (evaluated, when
    ``evaluate``), else ``None``: a rerun of a finished run (a multirun started again) is skipped, while a
    run interrupted before its result.json resumes from its checkpoint."""
    out = Path(cfg.out_dir)
    try:
        result = json.loads((out / "result.json").read_text())
    except (OSError, ValueError):
        return None
    if result.get("run_config") != OmegaConf.to_container(cfg, resolve=True) or not (out / "model.pt").is_file():
        return None
    if cfg.evaluate and not (out / "eval" / "evaluation.json").is_file():
        return None
    return result


def run(cfg: DictConfig) -> None:
    """Train, evaluate, write result.json (what ``main`` runs under the run folder's lock); a finished run of
    the same configuration is skipped (:func:`finished_result`)."""
    if finished_result(cfg) is not None:
        log.info("%s holds a finished run of this configuration (result.json): skipped", cfg.out_dir)
        return
    result = train(cfg)
    if result["rank"] == 0 and cfg.evaluate:
        result["evaluation"] = evaluate(cfg, result["model_path"], result["dataset"])
        ev = result["evaluation"]
        print(f"planning success ({cfg.env.name}, kappa={cfg.kappa}): {100 * ev['success_rate']:.1f} % "
              f"[95 % CI {100 * ev['success_ci'][0]:.1f}, {100 * ev['success_ci'][1]:.1f}] over {ev['num_pairs']} pairs; "
              f"random policy: {100 * ev['random']['success_rate']:.1f} %")
    ctx = result.pop("ctx")
    if ctx.is_main:
        if not cfg.evaluate:  # eval/ holds an earlier model's evaluation: move it aside, record it as such
            previous = retire_evaluation(Path(cfg.out_dir) / "eval", reason="an earlier run's evaluation of an "
                                         "earlier model.pt; this run did not evaluate (evaluate=false)")
            if previous is not None:
                result["previous_evaluation"] = previous
        result["run_config"] = OmegaConf.to_container(cfg, resolve=True)  # what a rerun must match to be skipped
        write_json(result, Path(cfg.out_dir) / "result.json")  # atomic: kappa_sweep treats it as "done"
        print(f"trained {result['steps']} steps in {result['train_seconds']:.0f} s; results in {cfg.out_dir}")
    ctx.close()


if __name__ == "__main__":
    from aniso_rl.eval import check_planner_overrides

    try:  # preset.cem.*: say where it went (hydra alone: "not in struct")
        check_planner_overrides(sys.argv[1:])
    except ValueError as e:
        sys.exit(f"train_lewm.py: {e}")
    main()
