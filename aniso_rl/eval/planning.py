"""Planning evaluation with TorchRL collectors: the LeWM protocol over several envs in parallel.

Shape letters: P pairs, E envs, F frameskip, A raw action dim.

Each env of a ``ParallelEnv`` (or ``SerialEnv``) is a :func:`~aniso_rl.envs.transforms.make_planning_env`
whose :class:`~aniso_rl.envs.transforms.GoalInjector` cycles through its share of the pairs: at every
reset it restores the start state with ``set_state``, sets the goal state (from the goal row) with
``set_goal_state`` and injects the recorded goal frame. One env step runs one action block (F raw
steps); a ``StepCounter`` truncates an episode after ``budget / F`` blocks (LeWM: 50 raw steps = 10
blocks = 2 plans of 5 blocks). A TorchRL ``Collector`` runs the policy (the latent CEM planner, or a
random policy on the same pairs) over all envs; success is "the success test held at any raw step".
"""

from __future__ import annotations

import functools
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import ParallelEnv, SerialEnv, StepCounter
from torchrl.envs.utils import RandomPolicy
from tqdm.auto import tqdm

from .. import keys
from ..envs.factory import make_env, resolve_env_id
from ..envs.transforms import make_planning_env
from .protocol import EvalPairs, wilson_interval

__all__ = ["RandomBlockPolicy", "evaluate_planning", "goal_states_for_pairs", "write_episode_media"]

log = logging.getLogger(__name__)
SUBSTEP_OUTCOME = ("substeps", "outcome")
SUBSTEP_PIXELS = ("substeps", "pixels")


class RandomBlockPolicy(RandomPolicy):
    """TorchRL's ``RandomPolicy`` over the planning env's block spec, drawing from its own seeded stream.

    The baseline of the LeWM protocol ("a random policy succeeds ~26 % of the time on TwoRoom"),
    evaluated on the same pairs as the planner. The block spec of
    :class:`~aniso_rl.envs.transforms.ActionBlockExpander` is ``Bounded`` (the env's raw bounds mapped to
    normalised space), so a uniform block is a uniform raw action in the env's range, de-normalised by
    the env. Without ``action_spec`` the spec is the env's ``full_action_spec``, set by the ``Collector``.

    Seeding: ``TensorSpec.rand()`` takes no generator in torchrl 0.15 (it draws from torch's global CPU
    RNG), so each call runs under ``torch.random.fork_rng`` with this policy's own RNG state, seeded with
    ``seed``: the draws are reproducible whatever else uses the global RNG, and leave it untouched. The
    stream is the CPU generator's: keep the spec on the CPU (the evaluation envs are).

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> spec = Bounded(-torch.ones(10), torch.ones(10), (10,))
        >>> a = RandomBlockPolicy(spec, seed=0)(TensorDict())["action"]
        >>> b = RandomBlockPolicy(spec, seed=0)(TensorDict())["action"]
        >>> a.shape, bool(torch.equal(a, b)), bool(spec.is_in(a))
        (torch.Size([10]), True, True)
    """

    def __init__(self, action_spec=None, *, seed: int = 0, action_key=keys.ACTION):
        super().__init__(action_spec, action_key=action_key)
        self.seed = int(seed)
        self._rng_state = torch.Generator().manual_seed(self.seed).get_state()

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        with torch.random.fork_rng(devices=[]):
            torch.set_rng_state(self._rng_state)
            tensordict = super().__call__(tensordict)
            self._rng_state = torch.get_rng_state()
        return tensordict


def goal_states_for_pairs(env_name: str, pairs: EvalPairs, *, with_start_states: bool = False):
    """The success target of each pair's goal row (``env.goal_state_from_state``), float64 [P, G].

    With ``with_start_states``, also the env state [P, S] right after the evaluation reset
    (``set_state(start)`` then ``set_goal_state(goal)``): where the goal is part of the state (TwoRoom's
    target) it differs from the dataset row's.
    """
    import gymnasium as gym

    import aniso_envs  # noqa: F401  (registers the ids)

    env = gym.make(resolve_env_id(env_name), resolution=16).unwrapped
    goals, starts = [], []
    try:
        for start, goal_row in zip(pairs.start_state, pairs.goal_state):
            goal = env.goal_state_from_state(goal_row.numpy().astype(np.float64))
            goals.append(goal)
            if with_start_states:
                env.set_state(start.numpy().astype(np.float64))
                env.set_goal_state(goal)
                starts.append(env.get_state())
    finally:
        env.close()
    goals = torch.as_tensor(np.stack(goals), dtype=torch.float64)
    if with_start_states:
        return goals, torch.as_tensor(np.stack(starts), dtype=torch.float64)
    return goals


def _eval_env(env_name, resolution, frameskip, action_mean, action_std, image_size, goals, primer, max_blocks):
    # Module-level (picklable) so ParallelEnv workers can build it.
    base = make_env(env_name, resolution=resolution)
    env = make_planning_env(base, frameskip=frameskip, action_mean=action_mean, action_std=action_std,
                            image_size=image_size, goals=goals, primer=primer,
                            substep_keys=(keys.PIXELS, "outcome"))
    env.append_transform(StepCounter(max_steps=max_blocks))
    return env


def _match_pairs(observed: torch.Tensor, expected: torch.Tensor, tol: float = 1e-5) -> torch.Tensor:
    """Pair index of each episode from its first state and goal [E, S + G] (robust to extra resets:
    the envs cycle through their pairs, but a batched env may reset once more than the collector)."""
    d = torch.cdist(observed.double(), expected.double())
    dist, idx = d.min(dim=1)
    scale = expected.abs().max().clamp_min(1.0)
    return torch.where(dist <= tol * scale, idx, torch.full_like(idx, -1))


def evaluate_planning(
    policy: nn.Module,
    pairs: EvalPairs,
    *,
    env_name: str,
    resolution: int,
    image_size: int,
    action_mean: torch.Tensor,
    action_std: torch.Tensor,
    frameskip: int = 5,
    budget: int = 50,
    num_envs: int = 2,
    parallel: bool = True,
    primer=None,
    plans_per_episode: int | None = None,
    device: str | torch.device = "cpu",
    progress: bool = True,
) -> dict[str, Any]:
    """Run ``policy`` on every pair for ``budget`` raw steps; returns per-pair results and rollouts.

    Args:
        policy: a TorchRL policy writing normalised action blocks (``LatentCEMPlanner`` or
            :class:`RandomBlockPolicy`).
        pairs: from :func:`~aniso_rl.eval.protocol.sample_eval_pairs`.
        env_name, resolution: the env and its render size (the dataset's).
        image_size: the model's input size (frames are resized with ``interpolate`` if different).
        action_mean, action_std: dataset statistics [A] (blocks are de-normalised with them).
        frameskip, budget: F and the raw-step budget (LeWM: 5, 50).
        num_envs: E envs stepping in parallel (``ParallelEnv`` if ``parallel`` else ``SerialEnv``).
        primer: the planner's ``make_primer()`` (carries its plan state between steps).
        plans_per_episode: for the seconds-per-plan figure (default ``budget / (F * H)``).

    Returns:
        dict with ``success`` bool [P], ``first_success_step`` [P] (raw steps, -1 if never),
        ``final_outcome`` / ``min_outcome`` [P], ``raw_actions`` [P, budget, A], ``outcomes``
        [P, budget], ``frames`` uint8 [P, budget + 1, H, W, 3], ``seconds`` and ``seconds_per_plan``.
    """
    if budget % frameskip:
        raise ValueError(f"budget {budget} must be a multiple of frameskip {frameskip}")
    p = len(pairs)
    num_envs = max(1, min(num_envs, p))
    blocks = budget // frameskip
    goal_states, reset_states = goal_states_for_pairs(env_name, pairs, with_start_states=True)
    per_env = math.ceil(p / num_envs)
    fns = []
    for i in range(num_envs):
        idx = torch.arange(i, p, num_envs)
        goals = {"pixels": pairs.goal_pixels[idx], "goal_state": goal_states[idx], "state": pairs.start_state[idx]}
        fns.append(functools.partial(_eval_env, env_name, resolution, frameskip, action_mean, action_std, image_size,
                                     goals, primer, blocks))
    batched = (ParallelEnv if parallel and num_envs > 1 else SerialEnv)(num_envs, fns)
    # One batch = one episode of every env (E x blocks frames): a progress bar over episode rounds.
    # Each episode is identified by its first state and goal (a batched env may reset once more than
    # the collector, shifting its cycle), and rounds continue until every pair has been run.
    expected = torch.cat([reset_states, goal_states], dim=-1)
    t0 = time.perf_counter()
    max_rounds = per_env + 2
    collector = Collector(batched, policy, frames_per_batch=num_envs * blocks,
                          total_frames=num_envs * blocks * max_rounds, device=device)
    episodes, owners = [], []
    covered = torch.zeros(p, dtype=torch.bool)
    bar = tqdm(total=p, desc=f"evaluate {env_name}", disable=not progress, dynamic_ncols=True)
    try:
        for batch in collector:
            batch = batch.cpu()  # [E, blocks]: one episode per env
            first = torch.cat([batch["state"][:, 0], batch[keys.GOAL_STATE][:, 0]], dim=-1)
            owner = _match_pairs(first, expected)
            episodes.append(batch)
            owners.append(owner)
            fresh = owner[owner >= 0].unique()
            fresh = fresh[~covered[fresh]]
            covered[fresh] = True
            bar.update(int(fresh.numel()))
            if bool(covered.all()):
                break
    finally:
        bar.close()
        collector.shutdown()
    seconds = time.perf_counter() - t0
    data = torch.cat(episodes, dim=0)  # [rounds * E, blocks]
    owner = torch.cat(owners, dim=0)
    a_dim = data["action"].shape[-1] // frameskip
    out = {
        "success": torch.zeros(p, dtype=torch.bool), "first_success_step": torch.full((p,), -1, dtype=torch.int64),
        "final_outcome": torch.zeros(p), "min_outcome": torch.zeros(p),
        "raw_actions": torch.zeros(p, budget, a_dim), "outcomes": torch.zeros(p, budget),
        "frames": torch.zeros(p, budget + 1, *pairs.goal_pixels.shape[1:], dtype=torch.uint8),
    }
    seen = torch.zeros(p, dtype=torch.bool)
    mean = torch.as_tensor(action_mean, dtype=torch.float32)
    std = torch.as_tensor(action_std, dtype=torch.float32)
    for e, pair in enumerate(owner.tolist()):
        if pair < 0 or seen[pair]:
            continue
        seen[pair] = True
        ep = data[e]
        outcome = ep["next", *SUBSTEP_OUTCOME].reshape(budget).float()
        succ = outcome < 1.0  # outcome < 1 is the success test (docs/environments.md, 1 = boundary)
        flag = ep["next", "is_success"].reshape(-1)
        out["success"][pair] = bool(flag.any()) or bool(succ.any())
        hits = succ.nonzero()
        out["first_success_step"][pair] = int(hits[0, 0]) + 1 if hits.numel() else -1
        out["final_outcome"][pair], out["min_outcome"][pair] = outcome[-1], outcome.min()
        out["outcomes"][pair] = outcome
        out["raw_actions"][pair] = (ep["action"].reshape(blocks, frameskip, a_dim) * std + mean).reshape(budget, a_dim)
        out["frames"][pair, 0] = pairs.start_pixels[pair]  # restored with set_state: the same frame
        out["frames"][pair, 1:] = ep["next", *SUBSTEP_PIXELS].reshape(budget, *pairs.goal_pixels.shape[1:])
    if not bool(seen.all()):
        raise RuntimeError(f"pairs {(~seen).nonzero().flatten().tolist()} were never evaluated")
    n_plans = p * (plans_per_episode if plans_per_episode is not None else 1)
    out["seconds"] = seconds
    out["seconds_per_plan"] = seconds / max(1, n_plans)
    return out


def write_episode_media(result: dict, pairs: EvalPairs, out_dir: str | Path, num_episodes: int = 3, fps: int = 10,
                        upscale: int = 2) -> list[Path]:
    """``episodes.png`` and ``episodes.mp4`` of the first ``num_episodes`` episodes.

    The PNG (:func:`~aniso_rl.eval.plots.plot_episode_strips`): one row per episode, frames every 5 raw
    steps then the goal column (titled "goal"), each row labelled with its pair index (as in
    ``evaluation.json``'s ``per_pair``), dataset episode, success / failure and first success step.
    The MP4: each frame beside the goal, ``upscale`` x nearest-neighbour, ``fps`` frames per second.
    """
    import cv2

    from . import plots

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    n = min(num_episodes, len(pairs))
    if n:
        path = plots.plot_episode_strips(
            result["frames"][:n].numpy(), pairs.goal_pixels[:n].numpy(), out_dir / "episodes.png",
            success=result["success"][:n].numpy(), first_success_step=result["first_success_step"][:n].numpy(),
            pair_ids=np.arange(n), episode_ids=pairs.episodes[:n].numpy())
        written.append(path)
        h, w = result["frames"].shape[2:4]
        path = out_dir / "episodes.mp4"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (2 * w * upscale, h * upscale))
        for i in range(n):
            goal = pairs.goal_pixels[i].numpy()
            for frame in result["frames"][i].numpy():
                both = np.concatenate([frame, goal], axis=1)
                both = cv2.resize(both, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_NEAREST)
                writer.write(cv2.cvtColor(both, cv2.COLOR_RGB2BGR))
        writer.release()
        written.append(path)
    return written


def summarize(result: dict, pairs: EvalPairs) -> dict[str, Any]:
    """JSON-able summary: success rate with its Wilson 95 % interval and the per-pair outcomes."""
    succ = result["success"]
    k, n = int(succ.sum()), len(pairs)
    return {
        "success_rate": k / n, "success_ci": list(wilson_interval(k, n)), "num_pairs": n, "successes": k,
        "seconds": result["seconds"], "seconds_per_plan": result["seconds_per_plan"],
        "per_pair": [
            {"pair": i, "episode": int(pairs.episodes[i]), "start_row": int(pairs.start_rows[i]),
             "goal_row": int(pairs.goal_rows[i]), "success": bool(succ[i]),
             "first_success_step": int(result["first_success_step"][i]),
             "final_outcome": float(result["final_outcome"][i]), "min_outcome": float(result["min_outcome"][i])}
            for i in range(n)
        ],
    }


def rollouts_tensordict(result: dict) -> TensorDict:
    """The executed rollouts [P] (raw actions, outcomes after each raw step): input of the ranking diagnostic."""
    return TensorDict({"raw_actions": result["raw_actions"], "outcomes": result["outcomes"],
                       "success": result["success"]}, batch_size=[result["success"].shape[0]])
