"""TorchRL transforms that put the latent planner in charge of an aniso_envs env.

Shape letters: F frameskip (raw steps per block), A raw action dim, F*A block dim, P goals,
H W image size, S model image size, G goal-state dim.

* :class:`ModelPixels`: uint8 ``[.., H, W, 3]`` -> float ``[.., 3, S, S]`` ImageNet-normalised (resize with
  ``interpolate``: torchvision does not import beside CPU torch 2.13, see the class), for ``"pixels"`` and
  ``("goal", "pixels")``.
* :class:`GoalInjector`: writes the goal image ``("goal", "pixels")`` and the goal's success target
  ``"goal_state"`` at every reset (from a list of goals, cycled, or the env's own goal), chooses the env's
  success target and optionally its start state through gymnasium's reset options
  (``options={"goal_state": ..., "state": ...}``, so the env reports the same ``"goal_state"``), and
  carries both keys through the steps.
* :class:`ActionBlockExpander`: the env takes one normalised block ``[F*A]`` per step; it is de-normalised
  with the dataset statistics and executed as F raw env steps (rewards summed, ``is_success`` true if it
  held after any raw step, the block cut short at ``done``).

:func:`make_planning_env` assembles them (plus ``InitTracker`` and the planner's state primer) so that a
:class:`~aniso_rl.planners.LatentCEMPlanner` runs as the policy of ``env.rollout`` or of a ``Collector`` (so do
TorchRL's ``CEMPlanner`` / ``MPPIPlanner`` after :class:`~aniso_rl.planners.LatentStateFromPixels`).
Put these transforms on each single env (inside the workers of a ``ParallelEnv`` / ``SerialEnv``): the
goal injector resets its env with options and the expander cuts a block at that env's ``done``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torch import Tensor
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded
from torchrl.envs import Compose, EnvBase, InitTracker, Transform, TransformedEnv

from .. import keys
from ..keys import BLOCK_STEPS, SUBSTEPS
from .pixels import to_model_pixels

__all__ = [
    "ModelPixels", "GoalInjector", "ActionBlockExpander",
    "denormalize_blocks", "normalize_blocks", "make_planning_env",
]


# ---- action normalisation ---------------------------------------------------------------------------
def _block_stats(stat: Tensor | Sequence[float] | None, frameskip: int, raw_dim: int, fill: float) -> Tensor:
    """Dataset statistic per raw dim ``[A]`` or per block dim ``[F*A]`` -> ``[F, A]``."""
    if stat is None:
        return torch.full((frameskip, raw_dim), fill)
    t = torch.as_tensor(stat, dtype=torch.float32).flatten()
    if t.numel() == raw_dim:
        return t.expand(frameskip, raw_dim).clone()
    if t.numel() == frameskip * raw_dim:
        return t.view(frameskip, raw_dim).clone()
    raise ValueError(f"action statistics must have {raw_dim} or {frameskip * raw_dim} entries, got {t.numel()}")


def denormalize_blocks(blocks: Tensor, mean: Tensor, std: Tensor, frameskip: int) -> Tensor:
    """Normalised blocks ``[.., F*A]`` -> raw actions ``[.., F, A]`` (``raw = block * std + mean``).

    ``mean`` / ``std`` are the dataset statistics per raw dim ``[A]`` (as the data pipeline z-scores
    raw actions before concatenating them into blocks) or per block dim ``[F*A]``.

    Example:
        >>> denormalize_blocks(torch.ones(2, 10), torch.zeros(2), torch.full((2,), 0.5), 5).shape
        torch.Size([2, 5, 2])
    """
    raw = blocks.unflatten(-1, (frameskip, -1))
    a = raw.shape[-1]
    m = _block_stats(mean, frameskip, a, 0.0).to(blocks)
    s = _block_stats(std, frameskip, a, 1.0).to(blocks)
    return raw * s + m


def normalize_blocks(raw: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """Inverse of :func:`denormalize_blocks`: raw actions ``[.., F, A]`` -> blocks ``[.., F*A]``."""
    f, a = raw.shape[-2:]
    return ((raw - _block_stats(mean, f, a, 0.0).to(raw)) / _block_stats(std, f, a, 1.0).to(raw)).flatten(-2)


# ---- pixels -----------------------------------------------------------------------------------------
class ModelPixels(Transform):
    """uint8 frames ``[.., H, W, 3]`` -> the model's float input ``[.., 3, S, S]`` (ImageNet-normalised).

    Args:
        in_keys: uint8 pixel entries (default ``"pixels"`` and ``("goal", "pixels")``).
        out_keys: where to write the float frames (default: in place, as the model path expects).
        size: S, the model's image size (``world_model.image_size``); ``None`` keeps H x W.

    Why not TorchRL's ``ToTensorImage`` + ``Resize`` + ``ObservationNorm``: ``Resize`` needs torchvision,
    and no torchvision imports beside the CPU torch 2.13.0 the project installs (checked: 0.28.0, the
    release built for torch 2.13, fails at import with ``RuntimeError: operator torchvision::nms does not
    exist``; the working pairs are a 5.5 GB CUDA torch 2.14.1 or torch 2.9.1). Ours is the same chain in
    one function (:func:`~aniso_rl.envs.pixels.to_model_pixels`: /255, bilinear antialiased resize, ImageNet
    mean/std), the one the training data path uses, so planning frames match the training frames.

    Example:
        >>> t = ModelPixels(["pixels"], size=32)
        >>> td = TensorDict({"pixels": torch.zeros(4, 64, 64, 3, dtype=torch.uint8)}, [4])
        >>> t(td)["pixels"].shape
        torch.Size([4, 3, 32, 32])
    """

    def __init__(
        self,
        in_keys: Sequence[NestedKey] = (keys.PIXELS, keys.GOAL_PIXELS),
        out_keys: Sequence[NestedKey] | None = None,
        size: int | None = None,
    ):
        in_keys = list(in_keys)
        super().__init__(in_keys=in_keys, out_keys=list(in_keys if out_keys is None else out_keys))
        self.size = None if size is None else int(size)

    def _apply_transform(self, pixels: Tensor) -> Tensor:
        return to_model_pixels(pixels, size=self.size)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            if in_key not in observation_spec.keys(True, True):
                raise KeyError(f"ModelPixels: {in_key!r} is not an observation of the env "
                               "(put GoalInjector before ModelPixels for the goal image)")
            spec = observation_spec[in_key]
            lead, (h, w, _) = spec.shape[:-3], spec.shape[-3:]
            size = (h, w) if self.size is None else (self.size, self.size)
            observation_spec[out_key] = Unbounded((*lead, 3, *size), dtype=torch.float32, device=spec.device)
        return observation_spec


# ---- goals ------------------------------------------------------------------------------------------
def _gym_env(env: EnvBase | None):
    """The unwrapped gymnasium env behind a TorchRL env (through TransformedEnv layers), or None."""
    while env is not None and hasattr(env, "base_env") and env.base_env is not env:
        env = env.base_env
    gym_env = getattr(env, "_env", None)
    return None if gym_env is None else getattr(gym_env, "unwrapped", gym_env)


class GoalInjector(Transform):
    """Write the goal image and goal state at reset, set the env's success target, carry them on steps.

    Args:
        goals: ``None`` (use the env's own goal: its ``"goal_state"`` and ``render_goal()``) or goals to
            cycle through, one per reset: a TensorDict / dict of ``"pixels"`` uint8 ``[P, H, W, 3]`` (the
            goal image, e.g. the recorded dataset frame 25 steps later), ``"goal_state"`` ``[P, G]`` (the
            success target) and optionally ``"state"`` ``[P, S]`` (the start state). Each reset then
            resets the env with ``options={"goal_state": ..., "state": ...}`` (gymnasium's reset options,
            which every aniso_envs env takes), so all its observations and ``"is_success"`` /
            ``"outcome"`` are the env's own for that start and target; the env is never mutated.
        goal_pixels_key, goal_state_key: where the goal goes (``("goal", "pixels")``, ``"goal_state"``:
            by default the goal's success target overwrites the env's own entry, which holds the same
            value for an env that honours the reset options).
        pixels_key, env_goal_state_key: the env's image and success-target observations (their specs
            are copied for the goal keys).

    With ``goals``, the env's ``reset`` must honour the ``"state"`` / ``"goal_state"`` options; without,
    it must have ``render_goal()`` (aniso_envs, read only). Put the transform on each single (unbatched)
    env.

    Example:
        >>> from aniso_rl.envs import make_env
        >>> env = TransformedEnv(make_env("tworoom", resolution=32), GoalInjector())  # doctest: +SKIP
        >>> env.reset()["goal", "pixels"].shape  # doctest: +SKIP
        torch.Size([32, 32, 3])
    """

    def __init__(
        self,
        goals: TensorDictBase | Mapping[str, Tensor] | None = None,
        *,
        goal_pixels_key: NestedKey = keys.GOAL_PIXELS,
        goal_state_key: NestedKey = keys.GOAL_STATE,
        pixels_key: NestedKey = keys.PIXELS,
        env_goal_state_key: NestedKey = keys.GOAL_STATE,
    ):
        super().__init__(in_keys=[], out_keys=[goal_pixels_key, goal_state_key])
        self.goal_pixels_key, self.goal_state_key = goal_pixels_key, goal_state_key
        self.pixels_key, self.env_goal_state_key = pixels_key, env_goal_state_key
        self.goals: TensorDictBase | None = None
        self._cursor = 0
        self._goal: tuple[Tensor, Tensor] | None = None  # the current episode's (pixels, goal state)
        if goals is not None:
            self.set_goals(goals)

    def set_goals(self, goals: TensorDictBase | Mapping[str, Tensor]) -> None:
        """Replace the goal list (restarting at its first entry at the next reset)."""
        if not isinstance(goals, TensorDictBase):
            values = {k: torch.as_tensor(np.asarray(v)) for k, v in goals.items()}
            goals = TensorDict(values, batch_size=[len(next(iter(values.values())))])
        missing = {"pixels", "goal_state"} - set(goals.keys())
        if missing or goals.batch_dims != 1 or goals.shape[0] == 0:
            raise ValueError(f"goals need 'pixels' [P, H, W, 3] and 'goal_state' [P, G] with P > 0 (missing {missing})")
        if goals.get("pixels").dtype != torch.uint8:
            raise TypeError("goal pixels must be uint8 [P, H, W, 3], as the env renders them")
        self.goals, self._cursor = goals, 0

    def _next_goal(self, td_reset: TensorDictBase) -> tuple[Tensor, Tensor, Tensor | None]:
        if self.goals is not None:
            entry = self.goals[self._cursor % self.goals.shape[0]]
            self._cursor += 1
            return entry.get("pixels"), entry.get("goal_state"), entry.get("state", None)
        gym_env = _gym_env(self.parent)
        if gym_env is None or not hasattr(gym_env, "render_goal"):
            raise RuntimeError("GoalInjector without goals needs an env with render_goal() (aniso_envs)")
        return torch.as_tensor(np.ascontiguousarray(gym_env.render_goal())), td_reset.get(self.env_goal_state_key), None

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if tensordict_reset.batch_dims:
            raise RuntimeError("GoalInjector works on single (unbatched) envs: apply it inside each worker")
        pixels, goal_state, start_state = self._next_goal(tensordict_reset)
        if self.goals is not None:
            # gymnasium's way to choose an episode: reset the env again with options (every aniso_envs env
            # takes {"state", "goal_state"}; envs/*.py reset). The reset's observations and info (pixels,
            # state, is_success, outcome) then hold for the injected target, as the env computed them.
            # A transform cannot hand options to the reset that TorchRL already ran, hence a second one.
            # Cheaper than the set_state / set_goal_state / re-render it replaces (best of 3 x 100 resets,
            # 64 px, plain reset / that path / this one): TwoRoom 0.34 / 0.99 / 0.81 ms, PushT 0.66 / 1.82 /
            # 1.59 ms, Cube 1.67 / 3.92 / 2.28 ms; an episode runs 10 blocks x 5 raw steps of 0.3 - 1.3 ms.
            options = {"goal_state": goal_state.cpu().numpy()}
            if start_state is not None:
                options["state"] = start_state.cpu().numpy()
            tensordict_reset = self.parent.reset(options=options)
        device = tensordict_reset.device
        spec = self.parent.observation_spec[self.env_goal_state_key]
        # Kept here (not read back from the td, where later transforms may have converted the image).
        self._goal = (pixels.to(device), torch.as_tensor(goal_state).to(device=device, dtype=spec.dtype))
        return self._write_goal(tensordict_reset)

    def _write_goal(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._goal is None:
            raise RuntimeError("GoalInjector: step before reset")
        tensordict.set(self.goal_pixels_key, self._goal[0])
        tensordict.set(self.goal_state_key, self._goal[1])
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._write_goal(next_tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for src, dst in ((self.pixels_key, self.goal_pixels_key), (self.env_goal_state_key, self.goal_state_key)):
            if src not in observation_spec.keys(True, True):
                raise KeyError(f"GoalInjector: the env has no {src!r} observation to model {dst!r} on")
            observation_spec[dst] = observation_spec[src].clone()
        return observation_spec


# ---- action blocks ----------------------------------------------------------------------------------
class ActionBlockExpander(Transform):
    """Execute one normalised action block ``[F*A]`` as F raw env steps.

    Args:
        frameskip: F, raw steps per block (LeWM: 5).
        action_mean, action_std: dataset statistics, ``[A]`` or ``[F*A]`` (default 0 / 1: blocks are
            raw actions). The block ``b`` runs raw actions ``b.view(F, A) * std + mean``.
        action_key: the env's action entry (raw ``[A]`` inside, block ``[F*A]`` outside).
        any_keys: boolean entries OR-ed over the raw steps (default ``"is_success"``: the success test
            "held at any step" of the protocol survives blocking).
        substep_keys: entries also stacked over the raw steps under ``("substeps", key)`` ``[F, ...]``
            (e.g. ``"pixels"`` for videos; padded with the last value when a block is cut short).

    Also writes ``"block_steps"`` (int64 ``[1]``, raw steps actually run); rewards are summed; a block
    stops at the first ``done`` (termination or truncation) of the env.

    The block spec is ``Bounded`` when the raw spec is (bounds mapped to normalised space), so a planner's
    projection keeps raw actions inside the env's range. Like TorchRL's ``FrameSkipTransform`` it re-runs
    its parent (the base env and the transforms before it) for each raw step, so the transforms before it
    must be step-wise (key renames, :class:`GoalInjector`) with no inverse of their own.

    Why not torchrl 0.15's ``MultiAction`` (+ an affine de-normalisation), checked on TwoRoom: its action
    spec is the chunk ``[-1, A]`` (dynamic length; ``rand()`` draws one raw step ``[1, 2]``), not a fixed
    ``[F*A]`` block, so neither the planners (candidates ``[N, H, *action_spec.shape]``,
    ``LatentWorldModelEnv`` checks ``(A,)``) nor ``RandomPolicy`` can use it; its ``"is_success"`` is the
    last raw step's (``False`` after a block that was inside the goal at raw steps 1-2, where the protocol
    counts a success), and ``stack_observations=True``, the only way to see the raw steps, stacks every
    observation F times (pixels and goal pixels included) with no key selection, ragged after a ``done``;
    it reports no count of the raw steps run. Its summed reward (``reward_aggregation="sum"``) matches ours.

    Example:
        >>> from aniso_rl.envs import make_env
        >>> env = TransformedEnv(make_env("tworoom", resolution=32), ActionBlockExpander(5))  # doctest: +SKIP
        >>> env.action_spec.shape  # doctest: +SKIP
        torch.Size([10])
    """

    def __init__(
        self,
        frameskip: int = 5,
        action_mean: Tensor | Sequence[float] | None = None,
        action_std: Tensor | Sequence[float] | None = None,
        *,
        action_key: NestedKey = keys.ACTION,
        any_keys: Sequence[NestedKey] = ("is_success",),
        substep_keys: Sequence[NestedKey] = (),
    ):
        if frameskip < 1:
            raise ValueError(f"frameskip must be >= 1, got {frameskip}")
        super().__init__(in_keys=[], out_keys=[BLOCK_STEPS] + [(SUBSTEPS, *_tuple(k)) for k in substep_keys],
                         in_keys_inv=[action_key], out_keys_inv=[action_key])
        self.frameskip, self.action_key = int(frameskip), action_key
        self.any_keys, self.substep_keys = list(any_keys), list(substep_keys)
        self._mean = None if action_mean is None else torch.as_tensor(action_mean, dtype=torch.float32)
        self._std = None if action_std is None else torch.as_tensor(action_std, dtype=torch.float32)
        if self._std is not None and bool((self._std <= 0).any()):
            raise ValueError("action_std must be positive")
        self._raw_key = "_raw_action_block"  # private: lives only in the td handed to the base env

    def raw_actions(self, blocks: Tensor) -> Tensor:
        """Blocks ``[.., F*A]`` -> raw actions ``[.., F, A]``."""
        mean = torch.zeros(1) if self._mean is None else self._mean
        std = torch.ones(1) if self._std is None else self._std
        f, a = self.frameskip, blocks.shape[-1] // self.frameskip
        mean = mean.expand(a) if mean.numel() == 1 else mean
        std = std.expand(a) if std.numel() == 1 else std
        return denormalize_blocks(blocks, mean, std, f)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        block = tensordict.get(self.action_key)
        raw = self.raw_actions(block)
        tensordict.set(self._raw_key, raw)
        tensordict.set(self.action_key, raw[..., 0, :])
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        parent = self.parent
        if parent is None:
            raise RuntimeError("ActionBlockExpander must be used inside a TransformedEnv")
        if next_tensordict.batch_dims:
            raise RuntimeError("ActionBlockExpander works on single (unbatched) envs: apply it inside each worker")
        raw = tensordict.get(self._raw_key)
        reward_key = parent.reward_key
        done_key = "done"
        reward = next_tensordict.get(reward_key, None)
        flags = {k: next_tensordict.get(k) for k in self.any_keys if k in next_tensordict.keys(True)}
        stacks = {k: [next_tensordict.get(k)] for k in self.substep_keys}
        steps = torch.ones((*next_tensordict.batch_size, 1), dtype=torch.int64, device=next_tensordict.device)
        for k in range(1, self.frameskip):
            if bool(next_tensordict.get(done_key).any()):
                break
            td_k = tensordict.exclude(self._raw_key).set(self.action_key, raw[..., k, :])
            next_tensordict = parent._step(td_k)
            steps = steps + 1
            if reward is not None:
                reward = reward + next_tensordict.get(reward_key)
            for key in flags:
                flags[key] = flags[key] | next_tensordict.get(key)
            for key in stacks:
                stacks[key].append(next_tensordict.get(key))
        if reward is not None:
            next_tensordict.set(reward_key, reward)
        for key, value in flags.items():
            next_tensordict.set(key, value)
        for key, values in stacks.items():
            values = values + [values[-1]] * (self.frameskip - len(values))
            next_tensordict.set((SUBSTEPS, *_tuple(key)), torch.stack(values, dim=0))
        next_tensordict.set(BLOCK_STEPS, steps)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        # The same entries as after a step: no raw step run yet, the reset frame repeated F times.
        lead = tensordict_reset.batch_size
        tensordict_reset.set(BLOCK_STEPS, torch.zeros((*lead, 1), dtype=torch.int64, device=tensordict_reset.device))
        for key in self.substep_keys:
            value = tensordict_reset.get(key)
            stacked = value.unsqueeze(len(lead)).expand(*lead, self.frameskip, *value.shape[len(lead):])
            tensordict_reset.set((SUBSTEPS, *_tuple(key)), stacked.clone())
        return tensordict_reset

    def transform_action_spec(self, action_spec: Composite) -> Composite:
        raw = action_spec[self.action_key]
        action_spec[self.action_key] = self._block_spec(raw)
        return action_spec

    def _block_spec(self, raw: TensorSpec) -> TensorSpec:
        lead, a = raw.shape[:-1], raw.shape[-1]
        shape = (*lead, self.frameskip * a)
        if isinstance(raw, Bounded):
            mean = _block_stats(self._mean, self.frameskip, a, 0.0).flatten().to(raw.device)
            std = _block_stats(self._std, self.frameskip, a, 1.0).flatten().to(raw.device)
            # block layout is [a_0, a_1, .., a_{F-1}] (view(F, A)): tile the raw bounds F times
            low = (torch.cat([raw.space.low.to(torch.float32)] * self.frameskip, -1) - mean) / std
            high = (torch.cat([raw.space.high.to(torch.float32)] * self.frameskip, -1) - mean) / std
            return Bounded(low.expand(shape), high.expand(shape), shape, dtype=raw.dtype, device=raw.device)
        return Unbounded(shape, dtype=raw.dtype, device=raw.device)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        lead = observation_spec.shape
        observation_spec[BLOCK_STEPS] = Unbounded((*lead, 1), dtype=torch.int64, device=observation_spec.device)
        for key in self.substep_keys:
            spec = observation_spec[key]
            stacked = spec.unsqueeze(len(lead)).expand(*lead, self.frameskip, *spec.shape[len(lead):])
            observation_spec[(SUBSTEPS, *_tuple(key))] = stacked.clone()
        return observation_spec


def _tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


# ---- assembly -----------------------------------------------------------------------------------------
def make_planning_env(
    env: EnvBase,
    *,
    frameskip: int = 5,
    action_mean: Tensor | Sequence[float] | None = None,
    action_std: Tensor | Sequence[float] | None = None,
    image_size: int | None = None,
    goals: TensorDictBase | Mapping[str, Tensor] | None = None,
    primer: Transform | None = None,
    substep_keys: Sequence[NestedKey] = (),
) -> TransformedEnv:
    """Wrap a single env (e.g. :func:`~aniso_rl.envs.make_env`) for planning with a latent planner.

    Transforms, in order: :class:`GoalInjector`, :class:`ActionBlockExpander` (steps take normalised
    blocks), :class:`ModelPixels` (``"pixels"`` and ``("goal", "pixels")`` to the model's
    ``image_size``), ``InitTracker`` (``"is_init"``) and ``primer`` (the planner's state primer,
    ``planner.make_primer()``; light enough to send to ``ParallelEnv`` workers, unlike the planner).

    Example:
        >>> from aniso_rl.envs import make_env
        >>> env = make_planning_env(make_env("tworoom", resolution=64), image_size=64)  # doctest: +SKIP
        >>> td = env.rollout(3, planner)  # with primer=planner.make_primer() # doctest: +SKIP
    """
    transforms = [
        GoalInjector(goals),
        ActionBlockExpander(frameskip, action_mean, action_std, substep_keys=substep_keys),
        ModelPixels((keys.PIXELS, keys.GOAL_PIXELS), size=image_size),
        InitTracker(),
    ]
    if primer is not None:
        transforms.append(primer.clone())  # a transform has one parent: one copy per env
    return TransformedEnv(env, Compose(*transforms), auto_unwrap=True)
