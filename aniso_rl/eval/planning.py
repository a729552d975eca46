"""Planning evaluation with TorchRL collectors: the LeWM protocol over several envs in parallel.

Shape letters: P pairs, E envs, F frameskip, A raw action dim.

Each env of a ``ParallelEnv`` (or ``SerialEnv``) is a :func:`~aniso_rl.envs.transforms.make_planning_env`
whose :class:`~aniso_rl.envs.transforms.GoalInjector` cycles through its share of the pairs (env e runs
pairs e, e + E, e + 2E, ... in that order, then starts again): every reset resets the env with
``options={"state": start, "goal_state": goal}`` and injects the recorded goal frame, and a
:class:`PairLabel` on the same env writes the index of that pair (``keys.EVAL_PAIR``), so each episode
says which pair it ran. One env step runs one action block (F raw steps); a ``StepCounter`` truncates
an episode after ``budget / F`` blocks (LeWM: 50 raw steps = 10 blocks = 2 plans of 5 blocks). A TorchRL
``Collector`` runs the policy (the latent CEM planner, or a random policy on the same pairs) over all
envs; success is "the success test held at any raw step".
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
from torchrl.data import Composite, Unbounded
from torchrl.envs import ParallelEnv, SerialEnv, StepCounter, Transform
from torchrl.envs.utils import RandomPolicy
from tqdm.auto import tqdm

from .. import keys
from ..envs.factory import make_env, resolve_env_id
from ..envs.transforms import make_planning_env
from ..modules.utils import module_device
from .protocol import EvalPairs, wilson_interval

__all__ = ["RandomBlockPolicy", "PairLabel", "evaluate_planning", "goal_states_for_pairs", "start_outcomes",
           "write_episode_media"]

log = logging.getLogger(__name__)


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


def goal_states_for_pairs(env_name: str, pairs: EvalPairs) -> torch.Tensor:
    """The success target of each pair's goal row (``env.goal_state_from_state``), float64 [P, G]."""
    import gymnasium as gym

    import aniso_envs  # noqa: F401  (registers the ids)

    env = gym.make(resolve_env_id(env_name), resolution=16).unwrapped
    try:
        goals = [env.goal_state_from_state(row.numpy().astype(np.float64)) for row in pairs.goal_full_state]
    finally:
        env.close()
    return torch.as_tensor(np.stack(goals), dtype=torch.float64)


def start_outcomes(env_name: str, start_states, goal_full_states) -> tuple[np.ndarray, np.ndarray]:
    """Each pair before any action: its normalised outcome, float64 [P] (1 = success boundary, lower is
    better), and whether the env's success test already holds, bool [P].

    ``start_states`` / ``goal_full_states``: full simulator states [P, S] of the start and goal rows (the
    dataset's ``"state"``). A pair solved at the start is one whose success test holds before the first
    action: and a policy that leaves the scene alone succeeds (in Cube, where the block rests
    during much of the data policy's cycle, that is a quarter of the rows with 25 more steps; it is what
    a random policy's success rate is made of). The comparison reports success on the other pairs too.

    Example:
        >>> import numpy as np
        >>> s = np.array([[50.0, 50.0, 60.0, 60.0], [50.0, 50.0, 60.0, 60.0]])  # TwoRoom: agent xy, target xy
        >>> g = np.array([[55.0, 50.0, 0.0, 0.0], [150.0, 50.0, 0.0, 0.0]])      # goal rows: agents 5 / 100 px away
        >>> outcome, solved = start_outcomes("tworoom", s, g)                   # threshold 16 px
        >>> outcome.round(3).tolist(), solved.tolist()
        ([0.312, 6.25], [True, False])
    """
    import gymnasium as gym

    import aniso_envs  # noqa: F401  (registers the ids)

    start = np.asarray(start_states, dtype=np.float64)
    goal = np.asarray(goal_full_states, dtype=np.float64)
    if start.ndim != 2 or start.shape != goal.shape:
        raise ValueError(f"start_states and goal_full_states must both be [P, S], got {start.shape} and {goal.shape}")
    env = gym.make(resolve_env_id(env_name), resolution=16).unwrapped
    try:
        achieved = np.stack([env.goal_state_from_state(row) for row in start])
        desired = np.stack([env.goal_state_from_state(row) for row in goal])
        outcome = np.asarray(env.compute_outcome(achieved, desired), dtype=np.float64).reshape(len(start))
        solved = np.asarray(env.compute_success(achieved, desired), dtype=bool).reshape(len(start))
        return outcome, solved
    finally:
        env.close()


class PairLabel(Transform):
    """Write the index of the evaluation pair each episode runs (int64 ``[1]`` under ``key``), at reset and on steps.

    ``pair_ids`` [P_e] are the pairs of this env in the order of its :class:`~aniso_rl.envs.transforms.GoalInjector`'s
    goals. Both cycle one entry per reset of the env (every transform of a ``TransformedEnv`` takes part in
    each of its resets), so the label is the pair whose start and goal the injector reset the env to, also
    when a batched env resets once more than its collector asks for. Put it on the same single env.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from aniso_rl.envs.factory import make_env
        >>> env = TransformedEnv(make_env("tworoom", resolution=16), PairLabel(torch.tensor([4, 7])))
        >>> [int(env.reset()[keys.EVAL_PAIR]) for _ in range(3)]
        [4, 7, 4]
    """

    def __init__(self, pair_ids: torch.Tensor, key=keys.EVAL_PAIR):
        super().__init__(in_keys=[], out_keys=[key])
        self.pair_ids = torch.as_tensor(pair_ids, dtype=torch.int64).flatten()
        if not self.pair_ids.numel():
            raise ValueError("PairLabel needs at least one pair id")
        self.key, self._cursor, self._current = key, 0, None

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        self._current = self.pair_ids[self._cursor % self.pair_ids.numel()].reshape(1)
        self._cursor += 1
        return self._write(tensordict_reset)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._write(next_tensordict)

    def _write(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._current is None:
            raise RuntimeError("PairLabel: step before reset")
        tensordict.set(self.key, self._current.to(tensordict.device))
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.key] = Unbounded((*observation_spec.shape, 1), dtype=torch.int64,
                                               device=observation_spec.device)
        return observation_spec


def _eval_env(env_name, resolution, frameskip, action_mean, action_std, image_size, goals, pair_ids, primer,
              max_blocks):
    # Module-level (picklable) so ParallelEnv workers can build it.
    base = make_env(env_name, resolution=resolution)
    env = make_planning_env(base, frameskip=frameskip, action_mean=action_mean, action_std=action_std,
                            image_size=image_size, goals=goals, primer=primer,
                            substep_keys=(keys.PIXELS, "outcome"))
    env.append_transform(PairLabel(pair_ids))
    env.append_transform(StepCounter(max_steps=max_blocks))
    return env


# ParallelEnv workers: spawn, always. A forked child of a process that has rendered with MuJoCo (EGL)
# hangs at its first render, and torchrl 0.15's ParallelEnv forks whenever the user set the global
# start method to "fork" (its own default is spawn): a recipe that drew a frame first would stall.
WORKER_START_METHOD = "spawn"


def batched_eval_env(num_envs: int, env_fns, *, parallel: bool):
    """``ParallelEnv`` (``parallel`` and ``num_envs > 1``; workers started with spawn) or ``SerialEnv``."""
    if parallel and num_envs > 1:
        return ParallelEnv(num_envs, env_fns, mp_start_method=WORKER_START_METHOD)
    return SerialEnv(num_envs, env_fns)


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
    device: str | torch.device | None = None,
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
        num_envs: E envs stepping in parallel (``ParallelEnv``, workers started with spawn, if ``parallel``
            else ``SerialEnv``).
        primer: the planner's ``make_primer()`` (carries its plan state between steps).
        plans_per_episode: for the seconds-per-plan figure (default 1).
        device: where the policy runs (a planner: its world model's device); ``None``: the device of the
            policy's first parameter (the CPU for a policy without any, e.g. :class:`RandomBlockPolicy`).
            The envs always step on the CPU and the episodes are stored there: on a GPU the collector
            moves each step's observations to the policy and its action blocks back.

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
    goal_states = goal_states_for_pairs(env_name, pairs)
    fns = []
    for i in range(num_envs):
        idx = torch.arange(i, p, num_envs)  # env i's pairs, in the order its GoalInjector cycles through them
        goals = {"pixels": pairs.goal_pixels[idx], "goal_state": goal_states[idx], "state": pairs.start_state[idx]}
        fns.append(functools.partial(_eval_env, env_name, resolution, frameskip, action_mean, action_std, image_size,
                                     goals, idx, primer, blocks))
    batched = batched_eval_env(num_envs, fns, parallel=parallel)
    # One batch = one episode of every env (E x blocks frames): a progress bar over episode rounds. Rounds
    # continue until every pair has been run (a batched env may reset once more than the collector, which
    # moves its cycle on by one pair: two spare rounds); a pair run twice keeps its first episode.
    policy_device = torch.device(device) if device is not None else (
        module_device(policy) if isinstance(policy, nn.Module) else torch.device("cpu"))
    t0 = time.perf_counter()
    max_rounds = math.ceil(p / num_envs) + 2
    # env_device: the simulators and the pixel transforms are CPU code (a GPU env_device would have the
    # collector cast the batched env, its workers and its goal frames to the GPU).
    collector = Collector(batched, policy, frames_per_batch=num_envs * blocks,
                          total_frames=num_envs * blocks * max_rounds, policy_device=policy_device,
                          env_device="cpu", storing_device="cpu")
    episodes: list[TensorDictBase | None] = [None] * p
    bar = tqdm(total=p, desc=f"evaluate {env_name}", disable=not progress, dynamic_ncols=True)
    try:
        for batch in collector:
            batch = batch.cpu()  # [E, blocks]: one episode per env
            for ep, pair in zip(batch.unbind(0), batch[keys.EVAL_PAIR][:, 0, 0].tolist()):
                if episodes[pair] is None:
                    episodes[pair] = ep
                    bar.update(1)
            if all(ep is not None for ep in episodes):
                break
    finally:
        bar.close()
        collector.shutdown()
    seconds = time.perf_counter() - t0
    missing = [i for i, ep in enumerate(episodes) if ep is None]
    if missing:
        raise RuntimeError(f"pairs {missing} were never evaluated")
    a_dim = episodes[0]["action"].shape[-1] // frameskip
    out = {
        "success": torch.zeros(p, dtype=torch.bool), "first_success_step": torch.full((p,), -1, dtype=torch.int64),
        "final_outcome": torch.zeros(p), "min_outcome": torch.zeros(p),
        "raw_actions": torch.zeros(p, budget, a_dim), "outcomes": torch.zeros(p, budget),
        "frames": torch.zeros(p, budget + 1, *pairs.goal_pixels.shape[1:], dtype=torch.uint8),
    }
    mean = torch.as_tensor(action_mean, dtype=torch.float32)
    std = torch.as_tensor(action_std, dtype=torch.float32)
    for pair, ep in enumerate(episodes):
        injected = ep[keys.GOAL_STATE][0]  # a cheap check of the label: the injector set exactly this target
        if not torch.equal(injected, goal_states[pair].to(injected.dtype)):
            raise RuntimeError(f"the episode labelled pair {pair} ran another goal: PairLabel and GoalInjector "
                               "are out of step")
        outcome = ep[("next", *keys.SUBSTEP_OUTCOME)].reshape(budget).float()
        succ = outcome < 1.0  # outcome < 1 is the success test (docs/environments.md, 1 = boundary)
        flag = ep["next", "is_success"].reshape(-1)
        out["success"][pair] = bool(flag.any()) or bool(succ.any())
        hits = succ.nonzero()
        out["first_success_step"][pair] = int(hits[0, 0]) + 1 if hits.numel() else -1
        out["final_outcome"][pair], out["min_outcome"][pair] = outcome[-1], outcome.min()
        out["outcomes"][pair] = outcome
        out["raw_actions"][pair] = (ep["action"].reshape(blocks, frameskip, a_dim) * std + mean).reshape(budget, a_dim)
        out["frames"][pair, 0] = pairs.start_pixels[pair]  # reset to the start state: the same frame
        out["frames"][pair, 1:] = ep[("next", *keys.SUBSTEP_PIXELS)].reshape(budget, *pairs.goal_pixels.shape[1:])
    n_plans = p * (plans_per_episode if plans_per_episode is not None else 1)
    out["seconds"] = seconds
    out["seconds_per_plan"] = seconds / max(1, n_plans)
    return out


# episodes.mp4: H.264 (yuv420p) plays in browsers and in W&B; OpenCV's "mp4v" (MPEG-4 Part 2) does not.
VIDEO_MIN_HEIGHT = 192  # px of each image after upscaling: room for the labels (a 32 px frame is scaled x6)
VIDEO_HOLD_SECONDS = 1.0  # the last frame of each episode, with its outcome, stays this long
_FONT, _FONT_SCALE, _LINE = 0, 0.45, 16  # cv2.FONT_HERSHEY_SIMPLEX: ~9 px capitals, one text line per 16 px
_WHITE, _GREEN, _RED, _BAR = (255, 255, 255), (80, 220, 80), (240, 80, 80), (32, 32, 32)


def _video_frame(frame: np.ndarray, goal: np.ndarray, scale: int, *, title: str, step: str, status: str,
                 status_color) -> np.ndarray:
    """uint8 [3 * _LINE + 6 + H * scale (rounded up to even), 2 * W * scale + 2, 3] RGB: a dark bar with
    the ``title``, the ``step`` and the ``status`` lines and the "current" / "goal" captions, above the
    frame and the goal side by side (nearest-neighbour ``scale`` x, a 2 px dark line between them)."""
    import cv2

    up = [cv2.resize(x, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST) for x in (frame, goal)]
    both = np.concatenate([up[0], np.full((up[0].shape[0], 2, 3), _BAR, np.uint8), up[1]], axis=1)
    height, width = both.shape[:2]
    bar = np.empty((3 * _LINE + 6, width, 3), np.uint8)
    bar[:] = _BAR
    cv2.putText(bar, title, (4, _LINE - 3), _FONT, _FONT_SCALE, _WHITE, 1, cv2.LINE_AA)
    cv2.putText(bar, step, (4, 2 * _LINE - 3), _FONT, _FONT_SCALE, _WHITE, 1, cv2.LINE_AA)
    if status:
        (tw, _), _ = cv2.getTextSize(status, _FONT, _FONT_SCALE, 1)
        cv2.putText(bar, status, (max(4, width - tw - 4), 2 * _LINE - 3), _FONT, _FONT_SCALE, status_color, 1,
                    cv2.LINE_AA)
    for caption, center in (("current", width // 4), ("goal", 3 * width // 4)):
        (tw, _), _ = cv2.getTextSize(caption, _FONT, _FONT_SCALE, 1)
        cv2.putText(bar, caption, (center - tw // 2, 3 * _LINE), _FONT, _FONT_SCALE, _WHITE, 1, cv2.LINE_AA)
    out = np.concatenate([bar, both], axis=0)
    if out.shape[0] % 2:  # yuv420p halves the chroma planes: even dimensions (the width, 2 W scale + 2, is)
        out = np.concatenate([out, np.zeros((1, width, 3), np.uint8)], axis=0)
    return out


def _episode_video_frames(result: dict, pairs: EvalPairs, n: int, scale: int, hold: int, env_name: str | None):
    """The labelled RGB frames of ``episodes.mp4``: each of the first ``n`` episodes frame by frame, then
    its last frame ``hold`` more times with the outcome."""
    frames = result["frames"][:n].numpy()
    budget = frames.shape[1] - 1
    for i in range(n):
        goal = pairs.goal_pixels[i].numpy()
        first = int(result["first_success_step"][i])
        success = bool(result["success"][i])
        title = f"pair {i} (episode {int(pairs.episodes[i])})"
        title = f"{env_name} | {title}" if env_name else title
        for t, frame in enumerate(frames[i]):
            reached = success and 0 <= first <= t
            yield _video_frame(frame, goal, scale, title=title, step=f"step {t} / {budget}",
                               status=f"success at step {first}" if reached else "", status_color=_GREEN)
        outcome = (f"success at step {first}" if first >= 0 else "success") if success else "failure"
        last = _video_frame(frames[i, -1], goal, scale, title=title, step=f"step {budget} / {budget}", status=outcome,
                            status_color=_GREEN if success else _RED)
        for _ in range(hold):
            yield last


def _write_h264(path: Path, frames, fps: int) -> bool:
    """Encode RGB frames as H.264 (libx264, yuv420p, moov atom first) with imageio-ffmpeg's ffmpeg; False
    (nothing written) when imageio-ffmpeg is not installed."""
    try:
        import imageio_ffmpeg
    except ImportError:
        return False
    writer = None
    try:
        for frame in frames:
            if writer is None:
                # crf 18: visually lossless for these flat renders; faststart: playable while it downloads
                writer = imageio_ffmpeg.write_frames(
                    str(path), (frame.shape[1], frame.shape[0]), fps=fps, codec="libx264", pix_fmt_in="rgb24",
                    pix_fmt_out="yuv420p", quality=None, macro_block_size=2,
                    output_params=["-crf", "18", "-movflags", "+faststart"])
                writer.send(None)
            writer.send(np.ascontiguousarray(frame))
    finally:
        if writer is not None:
            writer.close()
    return True


def write_episode_media(result: dict, pairs: EvalPairs, out_dir: str | Path, num_episodes: int = 3, fps: int = 10,
                        upscale: int | None = None, env_name: str | None = None) -> list[Path]:
    """``episodes.png`` and ``episodes.mp4`` of the first ``num_episodes`` episodes.

    The PNG (:func:`~aniso_rl.eval.plots.plot_episode_strips`): one row per episode, frames every 5 raw
    steps then the goal column (titled "goal"), each row labelled with its pair index (as in
    ``evaluation.json``'s ``per_pair``), dataset episode, success / failure and first success step.

    The MP4, H.264 (yuv420p, even dimensions, ``+faststart``: browsers and W&B play it) at ``fps`` frames
    per second: each frame beside the goal (nearest-neighbour ``upscale`` x; ``None``: the smallest factor
    giving ``VIDEO_MIN_HEIGHT`` = 192 px), under a bar with ``env_name``, the pair and its episode, the raw
    step ``t / budget``, "success at step k" (green) from the first success on, and the captions
    "current" | "goal"; each episode's last frame then stays ``VIDEO_HOLD_SECONDS`` (1 s) with its outcome
    ("success at step k" green, "failure" red). ``N (T + 1 + fps)`` frames for N episodes of T raw steps.
    Without imageio-ffmpeg (``pip install imageio-ffmpeg``) the same frames go through OpenCV's MPEG-4
    Part 2 ("mp4v", which browsers do not play), with a warning.
    """
    import cv2

    from . import plots

    if upscale is not None and (int(upscale) != upscale or upscale < 1):
        raise ValueError(f"upscale must be an integer >= 1 (None: automatic), got {upscale!r}")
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
        h = result["frames"].shape[2]
        scale = int(upscale) if upscale is not None else max(1, -(-VIDEO_MIN_HEIGHT // h))
        hold = max(1, round(VIDEO_HOLD_SECONDS * fps))
        path = out_dir / "episodes.mp4"
        frames = _episode_video_frames(result, pairs, n, scale, hold, env_name)
        if not _write_h264(path, frames, fps):
            log.warning("imageio-ffmpeg is not installed: %s is MPEG-4 Part 2 (mp4v), which browsers and W&B do not "
                        "play; pip install imageio-ffmpeg for H.264", path)
            writer = None
            for frame in frames:
                if writer is None:
                    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                                             (frame.shape[1], frame.shape[0]))
                writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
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
