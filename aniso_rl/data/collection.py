"""Offline data collection: scripted policies in TorchRL envs, sharded over worker processes.

Each episode ``e`` gets its own env and policy seeds derived from ``(seed, e)`` only, so the dataset does
not depend on the number of workers, the shard size or on being resumed. Episodes are grouped into
shards of ``episodes_per_shard``; worker processes take shards from a queue and write each one
atomically (:func:`aniso_rl.data.storage.write_shard`); the parent finalises the dataset once every
shard exists (see storage.py for the layout and the crash/resume guarantees).

Backends (same rows, byte for byte; tests/data/test_collection.py checks it): both build an episode's
rows with one function, :func:`episode_rows`; they differ only in how the env is stepped.

* ``"torchrl"`` (default): an episode is one ``env.rollout`` of a :class:`ScriptedPolicyModule` in the
  TorchRL env of :func:`aniso_rl.envs.make_env`, from ``env.reset(seed=...)``. ``env.rollout`` rather
  than a ``Collector``: a collector resets envs itself and cannot give every episode a seed of its own,
  which is what makes the data reproducible and shard-independent.
* ``"gymnasium"``: the same episode stepped directly on the gymnasium env. TorchRL's per-step
  bookkeeping costs ~0.5-1 ms, 3-7x the step+render time of TwoRoom and PushT at 64 px (see
  benchmarks/results/collection.json), so this is the fast path for large datasets of cheap envs.
"""

from __future__ import annotations

import importlib
import logging
import math
import multiprocessing as mp
import os
import queue
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor

from aniso_envs.spec import ENV_SPECS
from aniso_rl.data.lifeline import die_with_parent, make_lifeline
from aniso_rl.data.frames import PixelStorage
from aniso_rl.data.storage import (
    OfflineDataset, finalize_dataset, load_dataset, plan_storage_entry, prepare_dataset_dir, write_shard,
)
from aniso_rl.envs.factory import make_env, resolve_env_id, short_env_name
from aniso_rl.folder_lock import FolderLock
from aniso_rl.validation import as_bool, check_int, check_resolution

logger = logging.getLogger(__name__)

__all__ = [
    "collect_dataset",
    "ScriptedPolicyModule",
    "episode_seeds",
    "reference_env_kwargs",
    "collect_episode",
    "collect_episode_gym",
    "episode_rows",
    "DEFAULT_POLICY",
]

DEFAULT_POLICY = "aniso_envs.policies:make_policy"
# Episode rules of the reference datasets that are env options (docs/environments.md), read from the env
# specs (aniso_envs.spec): TwoRoom episodes are <= 100 steps and end early on success; the other envs run
# to their time limit.
REFERENCE_ENV_KWARGS: dict[str, dict[str, Any]] = {
    name: dict(spec.reference_env_kwargs) for name, spec in ENV_SPECS.items() if spec.reference_env_kwargs
}
OBS_KEYS = ("pixels", "state", "proprio", "goal_state")
ROW_KEYS = OBS_KEYS + ("is_success",)


def reference_env_kwargs(env_name: str) -> dict[str, Any]:
    """Env options that reproduce the reference data protocol of ``env_name`` (pass as ``env_kwargs``).

    Examples:
        >>> reference_env_kwargs("tworoom"), reference_env_kwargs("aniso_envs/Reacher-v0")
        ({'terminate_on_success': True}, {})
    """
    spec = ENV_SPECS.get(short_env_name(env_name))
    return {} if spec is None else dict(spec.reference_env_kwargs)


def episode_seeds(seed: int, episode: int) -> tuple[int, int]:
    """``(env_seed, policy_seed)`` of episode ``episode``: a function of ``(seed, episode)`` only.

    Examples:
        >>> episode_seeds(0, 3) == episode_seeds(0, 3) != episode_seeds(1, 3)
        True
    """
    env_seed, policy_seed = np.random.SeedSequence([int(seed), int(episode)]).generate_state(2)
    return int(env_seed), int(policy_seed)


class ScriptedPolicyModule(TensorDictModuleBase):
    """A numpy scripted policy (``obs dict -> action array``) as a TorchRL policy module.

    Reads ``obs_keys`` from the (unbatched) TensorDict, hands them to the policy as numpy arrays (the
    gymnasium observation dict of the env), and writes ``action_key`` with ``action_shape``.
    (No attribute may be named ``spec``: TorchRL collectors would take it for an output spec.)

    Args:
        policy: object with ``reset(obs_dict)`` and ``__call__(obs_dict) -> np.ndarray [A]``.
        action_shape: shape of the action entry, e.g. ``(2,)``.
        obs_keys: keys handed to the policy (missing ones are skipped).
        action_key: output key.
        action_dtype: dtype of the written action.

    Examples:
        >>> import numpy as np, torch
        >>> from tensordict import TensorDict
        >>> class Zero:
        ...     def reset(self, obs): pass
        ...     def __call__(self, obs): return np.zeros(2)
        >>> module = ScriptedPolicyModule(Zero(), action_shape=(2,))
        >>> module(TensorDict({"state": torch.zeros(4)}))["action"]
        tensor([0., 0.])
    """

    def __init__(
        self,
        policy: Any,
        action_shape: Sequence[int],
        obs_keys: Sequence[str] = OBS_KEYS,
        action_key: str = "action",
        action_dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        self.policy = policy
        self.in_keys = list(obs_keys)
        self.out_keys = [action_key]
        self.action_key = action_key
        self.action_shape = tuple(action_shape)
        self.action_dtype = action_dtype

    def _obs(self, td: TensorDictBase) -> dict[str, np.ndarray]:
        return {k: td.get(k).cpu().numpy() for k in self.in_keys if k in td.keys()}

    def reset(self, td: TensorDictBase) -> None:
        self.policy.reset(self._obs(td))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        action = torch.as_tensor(np.asarray(self.policy(self._obs(td))), dtype=self.action_dtype)
        td.set(self.action_key, action.reshape(self.action_shape).to(td.device or "cpu"))
        return td


def _resolve_policy_factory(policy: str | Callable) -> tuple[Callable, str]:
    if callable(policy):
        return policy, f"{getattr(policy, '__module__', '?')}:{getattr(policy, '__qualname__', repr(policy))}"
    if not isinstance(policy, str) or ":" not in policy:
        raise ValueError(f"policy must be a callable or a 'module:function' string, got {policy!r}")
    module, attr = policy.split(":", 1)
    factory = importlib.import_module(module)
    for part in attr.split("."):
        factory = getattr(factory, part)
    return factory, policy


def episode_rows(observations: TensorDictBase, actions: Tensor, episode: int) -> TensorDict:
    """An episode's rows ``[L + 1]`` in the storage layout (storage.py), both backends' one row builder.

    Args:
        observations: ``[L + 1]`` rows of ``o_0 .. o_L`` (the keys of ``ROW_KEYS`` it has; ``pixels``
            required), ``is_success`` the success flag of each observation.
        actions: ``[L, A]``, ``a_t`` taken from ``o_t``.
        episode: the episode index written in every row.

    Returns:
        Row ``t < L`` holds ``o_t`` and ``a_t``; row ``L`` holds the final observation and a NaN action;
        ``episode`` and ``step`` (int64) columns.

    Examples:
        >>> obs = TensorDict({"pixels": torch.zeros(3, 4, 4, 3, dtype=torch.uint8),
        ...                   "is_success": torch.tensor([False, False, True])}, [3])
        >>> rows = episode_rows(obs, torch.ones(2, 2), episode=5)
        >>> rows["action"][:, 0].tolist(), rows["step"].tolist(), rows["episode"].tolist()
        ([1.0, 1.0, nan], [0, 1, 2], [5, 5, 5])
    """
    if "pixels" not in observations.keys():
        raise KeyError(f"the env's observations have no 'pixels' entry (got {list(observations.keys())})")
    n = observations.shape[0]
    if actions.shape[0] != n - 1:
        raise ValueError(f"{n} observations need {n - 1} actions, got {actions.shape[0]}")
    rows = TensorDict({k: observations.get(k) for k in ROW_KEYS if k in observations.keys()}, batch_size=[n])
    nan_action = torch.full((1, *actions.shape[1:]), float("nan"))
    rows.set("action", torch.cat([actions.float(), nan_action]))
    rows.set("episode", torch.full((n,), int(episode), dtype=torch.int64))
    rows.set("step", torch.arange(n, dtype=torch.int64))
    return rows


def collect_episode(
    env, policy_factory: Callable, policy_env_name: str, episode: int, seed: int, max_steps: int
) -> TensorDict:
    """Run one seeded episode in a TorchRL env (the ``"torchrl"`` backend: one ``env.rollout``); returns
    its rows ``[L + 1]`` (:func:`episode_rows`)."""
    env_seed, policy_seed = episode_seeds(seed, episode)
    td = env.reset(seed=env_seed)
    gym_env = env.base_env._env  # the gymnasium env: scripted policies take its action_space
    action_shape = tuple(env.action_spec.shape)
    module = ScriptedPolicyModule(policy_factory(policy_env_name, gym_env.action_space, policy_seed), action_shape)
    module.reset(td)
    traj = env.rollout(max_steps, module, auto_reset=False, tensordict=td, break_when_any_done=True)
    keys = [k for k in ROW_KEYS if k in traj.keys()]
    observations = torch.cat([traj.select(*keys), traj[-1]["next"].select(*keys).unsqueeze(0)])
    return episode_rows(observations, traj["action"], episode)


def collect_episode_gym(
    env, policy_factory: Callable, policy_env_name: str, episode: int, seed: int, max_steps: int
) -> TensorDict:
    """:func:`collect_episode` stepped directly on a gymnasium env (the ``"gymnasium"`` backend); the
    same rows (:func:`episode_rows`)."""
    env_seed, policy_seed = episode_seeds(seed, episode)
    obs, info = env.reset(seed=env_seed)
    policy = policy_factory(policy_env_name, env.action_space, policy_seed)
    policy.reset(obs)
    action_shape = tuple(env.action_space.shape)
    frames: list[dict[str, np.ndarray]] = []
    successes: list[bool] = []
    actions: list[np.ndarray] = []
    for _ in range(max_steps):
        # float32 first: it is what the TorchRL backend stores and hands to the env
        action = np.asarray(policy(obs), dtype=np.float32).reshape(action_shape)
        frames.append({k: np.asarray(obs[k]) for k in OBS_KEYS if k in obs})
        successes.append(bool(info.get("is_success", False)))
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    frames.append({k: np.asarray(obs[k]) for k in OBS_KEYS if k in obs})
    successes.append(bool(info.get("is_success", False)))
    if "pixels" not in frames[0]:
        raise KeyError(f"the env's observations have no 'pixels' entry (got {list(obs)})")
    observations = TensorDict({k: torch.from_numpy(np.stack([f[k] for f in frames])) for k in frames[0]},
                              batch_size=[len(frames)])
    observations.set("is_success", torch.tensor(successes))
    return episode_rows(observations, torch.from_numpy(np.stack(actions)), episode)


BACKENDS = ("torchrl", "gymnasium")


@dataclass
class _Config:
    out_dir: str
    env_id: str
    policy_env_name: str
    resolution: int
    seed: int
    policy: Any
    max_steps: int | None
    backend: str = "torchrl"
    env_kwargs: dict = field(default_factory=dict)
    pixel_storage: PixelStorage | None = None


@dataclass
class _Shard:
    index: int
    first_episode: int
    num_episodes: int


class _ShardRunner:
    """Holds one env (built once per process) and turns shards into shard directories."""

    def __init__(self, cfg: _Config):
        self.cfg = cfg
        kwargs = dict(cfg.env_kwargs)
        resolve_env_id(cfg.env_id)  # imports aniso_envs: a spawned worker has no registrations yet
        if cfg.max_steps is not None:
            kwargs["max_episode_steps"] = int(cfg.max_steps)  # the env's own TimeLimit truncates
        if cfg.backend == "torchrl":
            self.env = make_env(cfg.env_id, resolution=cfg.resolution, **kwargs)
            gym_env = self.env.base_env._env
            self.collect = collect_episode
        else:
            import gymnasium as gym

            self.env = gym_env = gym.make(cfg.env_id, resolution=cfg.resolution, **kwargs)
            self.collect = collect_episode_gym
        self.factory, _ = _resolve_policy_factory(cfg.policy)
        limit = cfg.max_steps
        if limit is None:
            limit = getattr(getattr(gym_env, "spec", None), "max_episode_steps", None)
        if limit is None:
            raise ValueError(f"{cfg.env_id} has no episode time limit: pass max_steps")
        self.limit = int(limit)

    def run(self, shard: _Shard, on_episode: Callable[[int], None], should_stop: Callable[[], bool]) -> None:
        parts = []
        for e in range(shard.first_episode, shard.first_episode + shard.num_episodes):
            if should_stop():
                raise RuntimeError("parent process is gone")
            rows = self.collect(self.env, self.factory, self.cfg.policy_env_name, e, self.cfg.seed, self.limit)
            parts.append(rows)
            on_episode(rows.shape[0])
        write_shard(self.cfg.out_dir, shard.index, torch.cat(parts), pixel_storage=self.cfg.pixel_storage)

    def close(self) -> None:
        self.env.close()


def _worker_main(cfg: _Config, tasks, results, lifeline) -> None:
    die_with_parent(lifeline)  # first: a parent killed while this worker imports must not orphan it
    torch.set_num_threads(1)  # one process per core: intra-op threads would only fight each other
    parent = os.getppid()  # the fork server (lifeline.py): a backstop, the lifeline is what fires
    runner = None
    try:
        runner = _ShardRunner(cfg)
        while True:
            shard = tasks.get()
            if shard is None:
                break
            runner.run(shard, lambda n: results.put(("episode", n)), lambda: os.getppid() != parent)
            results.put(("shard", shard.index))
    except BaseException:  # report everything, including KeyboardInterrupt, then exit non-zero
        results.put(("error", traceback.format_exc()))
        raise SystemExit(1)
    finally:
        if runner is not None:
            runner.close()


def collect_dataset(
    env_name: str,
    out_dir: str | os.PathLike,
    episodes: int,
    resolution: int = 64,
    workers: int = 1,
    seed: int = 0,
    policy: str | Callable = DEFAULT_POLICY,
    max_steps: int | None = None,
    progress: bool = True,
    episodes_per_shard: int | None = None,
    overwrite: bool = False,
    env_kwargs: dict[str, Any] | None = None,
    backend: str = "torchrl",
    verify: bool = True,
    pixel_storage: PixelStorage | str | None = None,
) -> OfflineDataset:
    """Collect ``episodes`` scripted episodes of ``env_name`` into a dataset directory at ``out_dir``.

    Resumable: rerunning with the same arguments (``workers`` and ``progress`` may differ) keeps the
    finished shards and collects the rest; a complete dataset with the same arguments is returned as is.

    Args:
        env_name: ``"tworoom"`` / ``"pusht"`` / ``"reacher"`` / ``"cube"``, an ``aniso_envs/...`` id, or
            any gymnasium id (``"module:Id"`` to import its registering module in the workers).
        out_dir: dataset directory (created).
        episodes: number of episodes (an integer >= 1).
        resolution: image side in pixels (an integer >= ``MIN_RESOLUTION`` = 16, validation.py).
        workers: processes (forkserver / spawn; ``1`` runs in this process). They exit when this
            process dies, even by ``kill -9`` (lifeline.py).
        seed: base seed (>= 0); episode ``e`` uses :func:`episode_seeds` ``(seed, e)``.
        policy: ``make_policy(env_name, action_space, seed)`` factory, or its ``"module:function"`` path
            (must be importable by spawned workers when ``workers > 1``).
        max_steps: at most this many actions per episode, >= 1 (default: the env's registered time limit).
        progress: show a tqdm bar (episodes, frames/s).
        episodes_per_shard: resume granularity, >= 1 (default ``ceil(episodes / 16)``, at most 50).
        overwrite: replace a dataset written with different arguments instead of raising.
        env_kwargs: extra ``gymnasium.make`` keyword arguments (:func:`reference_env_kwargs` gives the
            reference data protocol's, e.g. TwoRoom episodes ending on success).
        backend: ``"torchrl"`` (TorchRL env + ``env.rollout``) or ``"gymnasium"`` (direct stepping,
            3-7x faster on cheap envs); both write the same rows, so a run may resume with the other.
        verify: when the dataset is already complete, check its checksums on load
            (:func:`~aniso_rl.data.storage.verify_dataset`); a fresh dataset was just hashed.
        pixel_storage: how frames are stored: ``None`` / ``"zstd"`` (compressed chunks, frames.py),
            ``"raw"`` (a uint8 memmap), or a :class:`~aniso_rl.data.frames.PixelStorage`. A complete
            dataset on disk is used in whatever storage it has.

    Returns:
        the loaded :class:`~aniso_rl.data.storage.OfflineDataset`.

    Raises:
        TypeError, ValueError: an argument that cannot give a trainable dataset (non-integer or < 1
            ``episodes`` / ``workers`` / ``max_steps`` / ``episodes_per_shard``, ``resolution`` below
            ``MIN_RESOLUTION``, unknown ``backend``, bad ``policy``), before any work; the message
            names the argument.
        OSError: the disk is full (at a shard or at finalize: a Python error with the sizes, never a
            ``Bus error``; the finished shards are kept for a rerun).

    Examples:
        >>> ds = collect_dataset("tworoom", "data/tworoom_64", episodes=100, workers=2)  # doctest: +SKIP
        >>> ds.num_episodes  # doctest: +SKIP
        100
    """
    # every argument first (validation.py): a bad one must not cost a collection
    episodes = check_int("episodes", episodes, 1)
    workers = check_int("workers", workers, 1)
    seed = check_int("seed", seed, 0)
    resolution = check_resolution("resolution", resolution)
    # max_steps < 1 would give episodes of 2 frames and no action, marked COMPLETE
    max_steps = check_int("max_steps", max_steps, 1, allow_none=True)
    episodes_per_shard = check_int("episodes_per_shard", episodes_per_shard, 1, allow_none=True)
    progress, overwrite, verify = (as_bool(name, value) for name, value in
                                   (("progress", progress), ("overwrite", overwrite), ("verify", verify)))
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    pixel_storage = PixelStorage.parse(pixel_storage)
    env_id = resolve_env_id(env_name)
    _, policy_name = _resolve_policy_factory(policy)
    if episodes_per_shard is None:
        episodes_per_shard = max(1, min(50, math.ceil(episodes / 16)))
    env_kwargs = dict(env_kwargs or {})
    plan = {
        "kind": "collection",
        "env_id": env_id,
        "resolution": int(resolution),
        "seed": int(seed),
        "episodes": int(episodes),
        "episodes_per_shard": int(episodes_per_shard),
        "policy": policy_name,
        "max_steps": max_steps,
        "env_kwargs": env_kwargs,
        **plan_storage_entry(pixel_storage),
    }
    # One collection per folder (two would interleave shards and race on finalize): refused at once,
    # naming the holder's pid; the kernel drops the lock if this process dies.
    with FolderLock(out_dir, f"collection of {env_id}"):
        return _collect_locked(out_dir, plan, overwrite=overwrite, verify=verify, episodes=episodes,
                               episodes_per_shard=episodes_per_shard, env_id=env_id, resolution=resolution,
                               seed=seed, policy=policy, policy_name=policy_name, max_steps=max_steps,
                               backend=backend, env_kwargs=env_kwargs, workers=workers, progress=progress,
                               pixel_storage=pixel_storage)


def _collect_locked(out_dir, plan, *, overwrite, verify, episodes, episodes_per_shard, env_id, resolution, seed,
                    policy, policy_name, max_steps, backend, env_kwargs, workers, progress,
                    pixel_storage) -> OfflineDataset:
    done = prepare_dataset_dir(out_dir, plan, overwrite=overwrite)
    if done is None:
        logger.info("%s is already complete", out_dir)
        return load_dataset(out_dir, verify=verify)

    shards = [
        _Shard(i, first, min(episodes_per_shard, episodes - first))
        for i, first in enumerate(range(0, episodes, episodes_per_shard))
    ]
    pending = [s for s in shards if s.index not in done]
    cfg = _Config(
        out_dir=str(out_dir),
        env_id=env_id,
        policy_env_name=short_env_name(env_id),
        resolution=int(resolution),
        seed=int(seed),
        policy=policy,
        max_steps=max_steps,
        backend=backend,
        env_kwargs=env_kwargs,
        pixel_storage=pixel_storage,
    )
    from tqdm.auto import tqdm

    done_episodes = episodes - sum(s.num_episodes for s in pending)
    bar = tqdm(total=episodes, initial=done_episodes, unit="ep", disable=not progress, desc=short_env_name(env_id))
    frames = 0
    start = time.perf_counter()
    first_episode_at = None

    def on_episode(n_rows: int) -> None:
        nonlocal frames, first_episode_at
        if first_episode_at is None:
            first_episode_at = time.perf_counter()
        frames += n_rows
        bar.update(1)
        bar.set_postfix(fps=f"{frames / max(time.perf_counter() - start, 1e-9):.0f}", refresh=False)

    try:
        if workers == 1 or len(pending) <= 1:
            runner = _ShardRunner(cfg)
            try:
                for shard in pending:
                    runner.run(shard, on_episode, lambda: False)
            finally:
                runner.close()
        else:
            _run_workers(cfg, pending, min(workers, len(pending)), on_episode)
    finally:
        bar.close()
    elapsed = time.perf_counter() - start
    meta = {
        "env_name": short_env_name(env_id),
        "env_id": env_id,
        "resolution": int(resolution),
        "policy": policy_name,
        "seed": int(seed),
        "max_steps": max_steps,
        "env_kwargs": env_kwargs,
        "collection": {
            "backend": backend,
            "workers": int(workers),
            "seconds_this_run": elapsed,
            "frames_this_run": frames,
            "frames_per_second": frames / elapsed if elapsed > 0 else None,
            # worker start-up (spawn + imports) until the first episode arrives
            "startup_seconds": None if first_episode_at is None else first_episode_at - start,
            "resumed_episodes": done_episodes,
        },
    }
    return finalize_dataset(out_dir, len(shards), meta, plan=plan)


def _mp_context():
    """forkserver (spawn where it does not exist): never a plain fork of this process, whose torch /
    OpenMP / EGL state can deadlock a child. The fork server imports this module once and forks the
    workers from it: importing torch + tensordict + torchrl takes seconds per process, which spawn would
    pay once per worker."""
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload([__name__])
        return ctx
    return mp.get_context("spawn")


def _run_workers(cfg: _Config, pending: list[_Shard], workers: int, on_episode: Callable[[int], None]) -> None:
    ctx = _mp_context()
    tasks, results = ctx.Queue(), ctx.Queue()
    # only this process holds `writer`: when it dies (kill -9 included) every worker exits (lifeline.py)
    lifeline, writer = make_lifeline(ctx)
    for shard in pending:
        tasks.put(shard)
    for _ in range(workers):
        tasks.put(None)
    procs = [
        ctx.Process(target=_worker_main, args=(cfg, tasks, results, lifeline), daemon=True) for _ in range(workers)
    ]
    for p in procs:
        p.start()
    remaining = {s.index for s in pending}
    try:
        while remaining:
            try:
                kind, *payload = results.get(timeout=1.0)
            except queue.Empty:
                bad = [p.exitcode for p in procs if p.exitcode not in (None, 0)]
                if bad or all(p.exitcode == 0 for p in procs):
                    try:  # a last message may still be in flight
                        kind, *payload = results.get(timeout=1.0)
                    except queue.Empty:
                        raise RuntimeError(
                            f"collection workers exited (codes {[p.exitcode for p in procs]}) with shards "
                            f"{sorted(remaining)[:10]} unfinished"
                        ) from None
                else:
                    continue
            if kind == "episode":
                on_episode(payload[0])
            elif kind == "shard":
                remaining.discard(payload[0])
            elif kind == "error":
                raise RuntimeError(f"a collection worker failed:\n{payload[0]}")
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=10)
        writer.close()  # any worker still alive now exits through its lifeline
        lifeline.close()
