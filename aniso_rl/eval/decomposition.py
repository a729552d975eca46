"""Where planning fails: the same search with the simulator, the simulator plus the latent cost, or the model.

Shape letters: P pairs, A action-block dim.

Three planners that differ in one part each, run on the same evaluation pairs with the same CEM budget
and seed (:data:`DECOMPOSITION_PLANNERS`, in this order):

* ``"simulator_outcome"``: CEM on the true simulator scored with the env's own goal distance (a
  :class:`~aniso_rl.planners.SimulatorRollout` in ``"outcome"`` mode with
  :class:`~aniso_rl.planners.SimulatorOutcomeCost`): the ceiling of search + horizon + protocol;
* ``"simulator_latent"``: CEM on the true simulator scored with the latent cost (each candidate's end
  frame encoded by the model, ``||encode(end frame) - z_goal||^2``): the cost geometry alone;
* ``"latent"``: today's planner, CEM on the model's latent rollout with the same cost.

(i) -> (ii) isolates the learned cost, (ii) -> (iii) the learned dynamics. Each runs through
:func:`~aniso_rl.eval.planning.evaluate_planning` (the same envs, pairs, budget and success test); the
simulator planners read each env's full state from the planning env's ``"state"`` observation when they
replan.

Example (a trained ``model.pt`` and its dataset; a reduced budget on the slow simulators):
    >>> from aniso_rl.data import load_dataset  # doctest: +SKIP
    >>> from aniso_rl.eval import sample_eval_pairs, load_world_model  # doctest: +SKIP
    >>> from aniso_rl.planners import CEM_BUDGETS  # doctest: +SKIP
    >>> model, record = load_world_model("run/model.pt")  # doctest: +SKIP
    >>> pairs = sample_eval_pairs(load_dataset("data/tworoom_64px"), 50, 25, seed=0)  # doctest: +SKIP
    >>> out = planning_decomposition(model, pairs, env_name="tworoom", resolution=64,  # doctest: +SKIP
    ...                              action_mean=record.action_mean, action_std=record.action_std,
    ...                              frameskip=record.frameskip, cem=CEM_BUDGETS["cpu"], seed=0)
    >>> {name: float(s.float().mean()) for name, s in out["success"].items()}  # doctest: +SKIP
    {'simulator_outcome': ..., 'simulator_latent': ..., 'latent': ...}
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from ..modules.protocol import LatentWorldModel
from ..planners import (CEMBudget, LatentCEMPlanner, SimulatorOutcomeCost, SimulatorRollout,
                        TerminalGoalCost)
from ..validation import as_int
from .planning import evaluate_planning
from .protocol import EvalPairs

__all__ = ["DECOMPOSITION_PLANNERS", "decompose_checkpoint", "decomposition_planner", "planning_decomposition"]

DECOMPOSITION_PLANNERS = ("simulator_outcome", "simulator_latent", "latent")


def decomposition_planner(
    name: str,
    world_model: LatentWorldModel,
    *,
    env_name: str,
    resolution: int,
    action_mean,
    action_std,
    frameskip: int,
    cem: CEMBudget,
    seed: int = 0,
) -> LatentCEMPlanner:
    """The CEM planner ``name`` of :data:`DECOMPOSITION_PLANNERS` (same budget and seed for all three).

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> from aniso_rl.planners import CEM_BUDGETS
        >>> model = LeWorldModel(world_model_config("smoke", image_size=32)).eval()
        >>> kw = dict(env_name="tworoom", resolution=32, action_mean=None, action_std=None, frameskip=5,
        ...           cem=CEM_BUDGETS["smoke"])
        >>> [type(decomposition_planner(n, model, **kw).world_model).__name__ for n in DECOMPOSITION_PLANNERS]
        ['SimulatorRollout', 'SimulatorRollout', 'LeWorldModel']
    """
    if name not in DECOMPOSITION_PLANNERS:
        raise ValueError(f"planner must be one of {DECOMPOSITION_PLANNERS}, got {name!r}")
    if not isinstance(cem, CEMBudget):
        raise TypeError(f"cem must be a CEMBudget (aniso_rl.planners.CEM_BUDGETS), got {type(cem).__name__}")
    seed = as_int("seed", seed)
    if name == "latent":
        return LatentCEMPlanner.from_world_model(world_model, TerminalGoalCost(), **cem.as_kwargs(), seed=seed)
    mode = "outcome" if name == "simulator_outcome" else "latent"
    sim = SimulatorRollout(world_model, env_name, resolution=resolution, action_mean=action_mean,
                           action_std=action_std, frameskip=frameskip, mode=mode)
    cost = SimulatorOutcomeCost() if mode == "outcome" else TerminalGoalCost()
    return LatentCEMPlanner.from_world_model(sim, cost, **cem.as_kwargs(), seed=seed)


def planning_decomposition(
    world_model: LatentWorldModel,
    pairs: EvalPairs,
    *,
    env_name: str,
    resolution: int,
    action_mean,
    action_std,
    frameskip: int = 5,
    cem: CEMBudget,
    seed: int = 0,
    budget: int = 50,
    planners: Sequence[str] = DECOMPOSITION_PLANNERS,
    num_envs: int = 1,
    parallel: bool = False,
    progress: bool = False,
) -> dict[str, Any]:
    """Run the planners of :data:`DECOMPOSITION_PLANNERS` on the same ``pairs``, budget and seed.

    Args:
        world_model: a :class:`~aniso_rl.modules.LatentWorldModel` (LeWM, AnisoWM, the frozen-encoder baseline) in
            eval mode.
        pairs: from :func:`~aniso_rl.eval.protocol.sample_eval_pairs` (their ``start_state`` rows restore
            the env; the simulator planners then restore every replan's state from the env's ``"state"``).
        env_name, resolution, action_mean, action_std, frameskip: the dataset's env, render size, action
            statistics ``[R]`` or ``[A]`` and F (the model record's; statistics None: 0 / 1, raw blocks).
        cem: the CEM budget of all three (a reduced one where the simulator is slow: Cube, Reacher).
        seed: the planners' seed (each planner's generator starts from it, so the three draw the same
            first candidates).
        budget: raw env steps per episode (LeWM: 50).
        planners: which of the three to run (default all, in order).
        num_envs, parallel: :func:`~aniso_rl.eval.planning.evaluate_planning`'s (the simulator search runs
            in this process, one candidate after another, whatever the number of envs).

    Returns:
        ``{"planners": [names], "start_rows": int64 [P], "goal_rows": int64 [P], "success": {name: bool [P]},
        "first_success_step": {name: int64 [P]}, "min_outcome": {name: [P]}, "simulator_steps": {name: int},
        "results": {name: evaluate_planning's dict}}``: pair i is the same pair in every array.
    """
    planners = list(planners)
    unknown = [p for p in planners if p not in DECOMPOSITION_PLANNERS]
    if unknown or not planners or len(set(planners)) != len(planners):
        raise ValueError(f"planners must be distinct names of {DECOMPOSITION_PLANNERS}, got {planners}")
    image_size = int(world_model.image_size)
    frameskip = as_int("frameskip", frameskip, low=1)
    raw_dim = int(world_model.action_dim) // frameskip
    # evaluate_planning's envs de-normalise with explicit statistics: None means raw blocks (0 / 1)
    action_mean = torch.zeros(raw_dim) if action_mean is None else action_mean
    action_std = torch.ones(raw_dim) if action_std is None else action_std
    out: dict[str, Any] = {"planners": planners, "start_rows": pairs.start_rows.clone(),
                           "goal_rows": pairs.goal_rows.clone(), "success": {}, "first_success_step": {},
                           "min_outcome": {}, "simulator_steps": {}, "results": {}}
    for name in planners:
        planner = decomposition_planner(name, world_model, env_name=env_name, resolution=resolution,
                                        action_mean=action_mean, action_std=action_std, frameskip=frameskip,
                                        cem=cem, seed=seed)
        plans = max(1, budget // (frameskip * cem.replan_every))
        try:
            result = evaluate_planning(planner, pairs, env_name=env_name, resolution=resolution,
                                       image_size=image_size, action_mean=action_mean, action_std=action_std,
                                       frameskip=frameskip, budget=budget, num_envs=num_envs, parallel=parallel,
                                       primer=planner.make_primer(), plans_per_episode=plans, progress=progress)
        finally:
            sim = planner.world_model
            if isinstance(sim, SimulatorRollout):
                sim.close()
        out["results"][name] = result
        out["success"][name] = result["success"].clone()
        out["first_success_step"][name] = result["first_success_step"].clone()
        out["min_outcome"][name] = result["min_outcome"].clone()
        sim = planner.world_model
        out["simulator_steps"][name] = int(sim.env_steps) if isinstance(sim, SimulatorRollout) else 0
    return out


# ---------------------------------------------------------------- one planner on a checkpoint, in resumable chunks

_WORKER: dict[str, Any] = {}  # a worker process's evaluation setup (decompose_checkpoint with workers > 1)


def _chunk_positions(num_pairs: int, chunk_pairs: int) -> list[torch.Tensor]:
    return [torch.arange(a, min(a + chunk_pairs, num_pairs)) for a in range(0, num_pairs, chunk_pairs)]


def _init_worker(model_path, dataset_path, config, env_name: str, device, threads: int | None) -> None:
    from .evaluate import evaluation_setup

    if threads is not None:
        torch.set_num_threads(threads)
    _WORKER["setup"] = evaluation_setup(model_path, dataset_path, config, env_name=env_name, device=device)


def _run_chunk(task: tuple) -> dict[str, Any]:
    """Plan one chunk of pairs with one decomposition planner and write its file (atomically)."""
    from .tables import write_json

    index, positions, name, cem, seed, settings_sha256, path = task
    setup = _WORKER["setup"]
    c = setup.common
    pairs = setup.pairs.subset(positions)
    out = planning_decomposition(setup.model, pairs, env_name=c["env_name"], resolution=c["resolution"],
                                 action_mean=c["action_mean"], action_std=c["action_std"], frameskip=c["frameskip"],
                                 cem=cem, seed=seed, budget=c["budget"], planners=[name], num_envs=1, parallel=False)
    chunk = {"settings_sha256": settings_sha256, "chunk": index, "planner": name,
             "positions": positions.tolist(),
             "pairs": torch.stack([pairs.start_rows, pairs.goal_rows], 1).tolist(),
             "success": out["success"][name].int().tolist(),
             "first_success_step": out["first_success_step"][name].tolist(),
             "min_outcome": out["min_outcome"][name].double().tolist(),
             "simulator_steps": out["simulator_steps"][name],
             "seconds": float(out["results"][name]["seconds"])}
    write_json(chunk, path)
    return chunk


def _read_chunk(path, settings_sha256: str, positions: torch.Tensor, pairs: EvalPairs) -> dict[str, Any] | None:
    import json

    if not path.is_file():
        return None
    chunk = json.loads(path.read_text())
    rows = torch.stack([pairs.start_rows[positions], pairs.goal_rows[positions]], 1).tolist()
    if chunk.get("settings_sha256") != settings_sha256 or chunk.get("pairs") != rows:
        raise RuntimeError(f"{path} holds a chunk of other settings or pairs "
                           f"({str(chunk.get('settings_sha256'))[:8]} vs "
                           f"{settings_sha256[:8]}): move the folder aside to rerun, or resume with its settings")
    return chunk


def decompose_checkpoint(
    model_path,
    dataset_path,
    config,
    *,
    env_name: str,
    planner: str,
    cem: CEMBudget,
    chunk_dir,
    settings_sha256: str,
    chunk_pairs: int = 20,
    workers: int = 1,
    seed: int = 0,
    device: str | torch.device = "cpu",
    progress: bool = True,
) -> dict[str, Any]:
    """One planner of :data:`DECOMPOSITION_PLANNERS` on a checkpoint's evaluation pairs, resumable by chunks.

    The simulator planners run every candidate in the env (PushT ~5 ms each on a 2-core AMD EPYC Zen 3),
    so one 200-pair run can take an hour: the pairs are planned in chunks of ``chunk_pairs`` (each with
    a fresh planner seeded with ``seed``: the outcomes depend on the chunking, recorded in the settings),
    each chunk written to ``chunk_dir/chunk_<i>.json`` as it finishes, and a rerun with the same
    ``settings_sha256`` plans only the missing chunks (a chunk of other settings or pairs is refused).
    ``workers > 1`` plans chunks in that many spawned processes (one torch thread each): the simulator
    search is one Python loop, so on 2 cores two workers plan nearly twice as fast.

    Args:
        model_path, dataset_path, config: as :func:`~aniso_rl.eval.evaluate_checkpoint` (its
            :class:`~aniso_rl.eval.EvaluationConfig` gives the pairs, split, goal offset and env-step budget;
            its planner is not used).
        env_name: the env. planner: the decomposition planner's name. cem: the CEM budget.
        chunk_dir: the chunk files' folder (locked while planning: a second writer is refused).
        settings_sha256: the digest of everything that defines the run (the caller's record hash).

    Returns:
        ``{"pairs": [[start_row, goal_row]] * P, "success": bool [P], "first_success_step": int64 [P],
        "min_outcome": float64 [P], "simulator_steps": int, "seconds": float, "chunks": int}`` in pair order.
    """
    from pathlib import Path

    from ..folder_lock import FolderLock
    from .evaluate import evaluation_setup

    if planner not in DECOMPOSITION_PLANNERS:
        raise ValueError(f"planner must be one of {DECOMPOSITION_PLANNERS}, got {planner!r}")
    if not isinstance(cem, CEMBudget):
        raise TypeError(f"cem must be a CEMBudget (aniso_rl.planners.CEM_BUDGETS), got {type(cem).__name__}")
    chunk_pairs = as_int("chunk_pairs", chunk_pairs, low=1)
    workers = as_int("workers", workers, low=1)
    seed = as_int("seed", seed)
    if not isinstance(settings_sha256, str) or not settings_sha256:
        raise ValueError("settings_sha256 must name the run's settings (a non-empty digest)")
    chunk_dir = Path(chunk_dir)
    setup = evaluation_setup(model_path, dataset_path, config, env_name=env_name, device=device)
    chunks = _chunk_positions(len(setup.pairs), chunk_pairs)
    with FolderLock(chunk_dir, purpose=f"planning decomposition ({planner})"):
        done = {i: _read_chunk(chunk_dir / f"chunk_{i:03d}.json", settings_sha256, pos, setup.pairs)
                for i, pos in enumerate(chunks)}
        todo = [(i, pos, planner, cem, seed, settings_sha256, chunk_dir / f"chunk_{i:03d}.json")
                for i, pos in enumerate(chunks) if done[i] is None]
        bar = None
        if progress and todo:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(todo), desc=f"{env_name} {planner}", unit="chunk")
        if workers == 1 or len(todo) <= 1:
            _WORKER["setup"] = setup
            try:
                for task in todo:
                    done[task[0]] = _run_chunk(task)
                    if bar is not None:
                        bar.update(1)
            finally:
                _WORKER.clear()
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            del setup  # each worker loads its own
            with ProcessPoolExecutor(min(workers, len(todo)), mp_context=mp.get_context("spawn"),
                                     initializer=_init_worker,
                                     initargs=(model_path, dataset_path, config, env_name, device, 1)) as pool:
                for chunk in pool.map(_run_chunk, todo):
                    done[chunk["chunk"]] = chunk
                    if bar is not None:
                        bar.update(1)
        if bar is not None:
            bar.close()
    ordered = [done[i] for i in range(len(chunks))]
    return {"pairs": [p for c in ordered for p in c["pairs"]],
            "success": torch.tensor([bool(s) for c in ordered for s in c["success"]]),
            "first_success_step": torch.tensor([s for c in ordered for s in c["first_success_step"]],
                                               dtype=torch.int64),
            "min_outcome": torch.tensor([m for c in ordered for m in c["min_outcome"]], dtype=torch.float64),
            "simulator_steps": int(sum(c["simulator_steps"] for c in ordered)),
            "seconds": float(sum(c["seconds"] for c in ordered)), "chunks": len(ordered)}
