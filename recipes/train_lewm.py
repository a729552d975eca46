"""Train LeWM (kappa = 1, SIGReg) or AnisoWM (kappa > 1, Lambda-Reg) on one environment, then plan.

    python recipes/train_lewm.py                                  # TwoRoom, cpu preset, kappa 2
    python recipes/train_lewm.py env=pusht preset=paper device=cuda kappa=1
    torchrun --nproc_per_node 2 recipes/train_lewm.py preset=paper device=cuda   # DDP

Steps, top to bottom: collect the offline dataset if it is missing (scripted policy, both cores);
build the clip replay buffer (episode-level train/val split); build the world model, the loss and
LeWM's optimiser; train with checkpoints (resumes after an interruption); save the model; evaluate
planning with the LeWM protocol (and a random policy on the same pairs); print the success rates.
Under torchrun the Lambda-Reg statistic is all-reduced (same directions on every rank), so the
objective is the single-device one on the global batch; rank 0 collects data, logs and evaluates.
"""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from aniso_rl.data import collect_dataset, load_dataset, make_clip_replay_buffer
from aniso_rl.data.collection import reference_env_kwargs
from aniso_rl.data.storage import is_complete
from aniso_rl.eval.tables import write_json
from aniso_rl.training import Trainer, make_lewm_loss, make_optimization, make_world_model, training_steps
from aniso_rl.training.checkpoints import save_checkpoint
from aniso_rl.training.loggers import SpectrumRecorder, make_logger

log = logging.getLogger("train_lewm")


def setup_distributed(device: str):
    """torchrun sets WORLD_SIZE / RANK / LOCAL_RANK; returns (rank, world, device, process_group)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return 0, 1, torch.device(device), None
    import torch.distributed as dist

    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    dev = torch.device(device)
    if dev.type == "cuda":
        dev = torch.device("cuda", local)
        torch.cuda.set_device(dev)
    dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    return rank, world, dev, "world"


def collect_if_missing(cfg: DictConfig, rank: int, world: int) -> Path:
    data_dir = Path(cfg.data_dir)
    if rank == 0 and not is_complete(data_dir):
        log.info("collecting %d %s episodes at %d px into %s", cfg.preset.data.episodes, cfg.env.name,
                 cfg.preset.resolution, data_dir)
        collect_dataset(cfg.env.name, data_dir, episodes=cfg.preset.data.episodes,
                        resolution=cfg.preset.resolution, workers=cfg.workers, seed=cfg.seed,
                        backend="gymnasium", env_kwargs=reference_env_kwargs(cfg.env.name))
    if world > 1:
        torch.distributed.barrier()
    return data_dir


def train(cfg: DictConfig) -> dict:
    rank, world, device, group = setup_distributed(cfg.device)
    torch.manual_seed(cfg.seed + rank)
    out_dir = Path(cfg.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dataset = load_dataset(collect_if_missing(cfg, rank, world))
    t = cfg.preset.train
    if t.batch_size % world:
        raise ValueError(f"batch_size {t.batch_size} is not divisible by the {world} ranks")
    frameskip = cfg.env.frameskip
    replay = make_clip_replay_buffer(dataset, num_frames=t.num_frames, frameskip=frameskip,
                                     batch_size=t.batch_size // world, split="train", val_fraction=t.val_fraction,
                                     split_seed=cfg.seed, device=device, seed=cfg.seed + 1000 * rank)
    num_clips = replay.num_clips if hasattr(replay, "num_clips") else len(dataset)
    steps, horizon = training_steps(num_clips=num_clips, batch_size=t.batch_size, epochs=t.epochs,
                                    steps=t.steps, schedule_epochs=t.schedule_epochs)

    model = make_world_model(cfg.preset.model, action_dim=cfg.env.action_dim, frameskip=frameskip,
                             history=cfg.env.history, device=device)
    loss = make_lewm_loss(model, kappa=cfg.kappa, coeff=cfg.coeff, num_directions=cfg.num_directions,
                          seed=cfg.seed, process_group=group)
    optimizer, scheduler = make_optimization(loss, total_steps=horizon, lr=t.lr, weight_decay=t.weight_decay,
                                             warmup_fraction=t.warmup_fraction)
    config = OmegaConf.to_container(cfg, resolve=True)
    is_main = rank == 0
    logger = make_logger(cfg.logger, out_dir, f"{cfg.env.name}_kappa{cfg.kappa}") if is_main else None
    callbacks = [SpectrumRecorder(out_dir / "target_spectrum.jsonl")] if is_main and cfg.kappa > 1 else []
    trainer = Trainer(loss, optimizer, replay.sample, steps, scheduler=scheduler, device=device,
                      grad_clip=t.grad_clip, logger=logger, log_every=t.log_every,
                      checkpoint_path=out_dir / f"checkpoint_rank{rank}.pt" if world > 1 else out_dir / "checkpoint.pt",
                      checkpoint_every=t.checkpoint_every, config=config, process_group=group,
                      progress=is_main, callbacks=callbacks)
    if trainer.maybe_resume():
        log.info("resumed at step %d / %d", trainer.step, steps)
    t0 = time.time()
    metrics = trainer.train()
    train_seconds = time.time() - t0
    model_path = out_dir / "model.pt"
    if is_main:
        save_checkpoint({**model.checkpoint(), "action_mean": dataset.action_mean, "action_std": dataset.action_std,
                         "frameskip": frameskip, "kappa": float(cfg.kappa), "run_config": config}, model_path)
    if world > 1:
        torch.distributed.barrier()
    return {"rank": rank, "world": world, "steps": steps, "train_seconds": train_seconds,
            "final_metrics": metrics, "model_path": str(model_path), "dataset": str(dataset.path)}


def evaluate(cfg: DictConfig, model_path: str, dataset_path: str) -> dict:
    from aniso_rl.eval import evaluate_checkpoint

    e = cfg.preset.eval
    return evaluate_checkpoint(
        model_path, dataset_path, env_name=cfg.env.name, out_dir=Path(cfg.out_dir) / "eval",
        num_pairs=e.num_pairs, goal_offset=cfg.env.eval_offset, budget=cfg.env.eval_budget, seed=e.seed,
        split=e.split, val_fraction=cfg.preset.train.val_fraction, split_seed=cfg.seed, num_envs=e.num_envs,
        num_candidates=cfg.preset.cem.num_candidates, top_k=cfg.preset.cem.top_k,
        optim_steps=cfg.preset.cem.optim_steps, planning_horizon=cfg.preset.cem.planning_horizon,
        replan_every=cfg.preset.cem.replan_every, resolution=cfg.preset.resolution, device=cfg.device,
        with_random_baseline=True, parallel=e.parallel,
    )


@hydra.main(config_path="configs", config_name="train_lewm", version_base=None)
def main(cfg: DictConfig) -> None:
    result = train(cfg)
    if result["rank"] == 0 and cfg.evaluate:
        result["evaluation"] = evaluate(cfg, result["model_path"], result["dataset"])
        ev = result["evaluation"]
        print(f"planning success ({cfg.env.name}, kappa={cfg.kappa}): {100 * ev['success_rate']:.1f} % "
              f"[95 % CI {100 * ev['success_ci'][0]:.1f}, {100 * ev['success_ci'][1]:.1f}] over {ev['num_pairs']} pairs; "
              f"random policy: {100 * ev['random']['success_rate']:.1f} %")
    if result["rank"] == 0:
        write_json(result, Path(cfg.out_dir) / "result.json")  # atomic: kappa_sweep treats it as "done"
        print(f"trained {result['steps']} steps in {result['train_seconds']:.0f} s; results in {cfg.out_dir}")
    if result["world"] > 1:
        torch.distributed.destroy_process_group()


if __name__ == "__main__":
    main()
