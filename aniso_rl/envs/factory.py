"""Build TorchRL envs for the aniso_envs environments (and any gymnasium id with the same contract).

The gymnasium envs already put rendered pixels in their observation dict, so the TorchRL env is a plain
``GymEnv`` (``from_pixels=False``) with two fixes:

* TorchRL renames an observation entry called ``"state"`` to ``"observation"`` (its convention for the
  single vector observation); a ``RenameTransform`` restores our key ``"state"`` (keys.STATE).
* gymnasium's ``info`` is dropped by TorchRL unless an info reader is set. The aniso_envs envs report
  numpy values (a 0-d bool array / ``np.float64``, envs/base.py), so TorchRL's own
  ``default_info_dict_reader(["is_success", "outcome"])`` reads them, with a fixed spec (:func:`info_spec`:
  bool and float64 ``[]``) so that rollouts stack them without spec inference. Other gymnasium ids go
  through :class:`GoalInfoReader` (same keys and spec), which also takes Python ``bool`` / ``float`` and
  missing keys: the stock reader calls ``.dtype`` on every value and has no NaN default.

The env is a :class:`GymGoalEnv`, a ``TransformedEnv`` subclass, so the usual
``TransformedEnv(make_env(...), transform)`` does not print torchrl 0.15's "Nested TransformedEnvs are
automatically unwrapped" warning: torchrl unwraps (and warns about) only an exact ``TransformedEnv`` inside
another, and nests this one (the outer env's ``base_env`` is the ``GymGoalEnv``; both behave the same).
``env.append_transform(transform)`` adds a transform to the env itself, without a second layer.
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data import Composite, Unbounded
from torchrl.envs import EnvBase, GymEnv, RenameTransform, TransformedEnv
from torchrl.envs.gym_like import BaseInfoDictReader, default_info_dict_reader

__all__ = ["make_env", "resolve_env_id", "short_env_name", "GoalInfoReader", "GymGoalEnv", "info_spec", "INFO_KEYS"]

INFO_KEYS = ("is_success", "outcome")  # what the protocol reads from ``info`` (envs/base.py contract)


def _env_ids() -> dict[str, str]:
    import aniso_envs  # registers the ids of aniso_envs.spec.ENV_SPECS with gymnasium (lazy entry points, cheap)

    return dict(aniso_envs.ENV_IDS)


def resolve_env_id(env_name: str) -> str:
    """Map a short name (``"tworoom"``, case-insensitive) to its gymnasium id; other ids pass through.

    Any registered gymnasium id, or gymnasium's ``"module:EnvId"`` form (which imports ``module`` first;
    that is how a spawned worker gets a registration made outside ``aniso_envs``), is returned as is.

    Examples:
        >>> resolve_env_id("tworoom")
        'aniso_envs/TwoRoom-v0'
        >>> resolve_env_id("aniso_envs/PushT-v0")
        'aniso_envs/PushT-v0'
    """
    ids = _env_ids()
    return ids.get(env_name.lower(), env_name)


def short_env_name(env_name: str) -> str:
    """The short name (``"tworoom"``) of an aniso_envs id or short name; other ids are returned unchanged.

    Examples:
        >>> short_env_name("aniso_envs/Reacher-v0")
        'reacher'
    """
    ids = _env_ids()
    if env_name.lower() in ids:
        return env_name.lower()
    for short, env_id in ids.items():
        if env_id == env_name:
            return short
    return env_name


def info_spec() -> Composite:
    """The spec of the info entries: ``"is_success"`` bool ``[]``, ``"outcome"`` float64 ``[]`` (the envs' dtypes)."""
    return Composite(is_success=Unbounded((), dtype=torch.bool), outcome=Unbounded((), dtype=torch.float64), shape=())


def _is_aniso_envs_id(env_id: str) -> bool:
    """An id of the aniso_envs envs (also in gymnasium's ``"module:EnvId"`` form)."""
    return env_id.split(":")[-1] in set(_env_ids().values())


class GoalInfoReader(BaseInfoDictReader):
    """Copies ``info["is_success"]`` (bool ``[]``) and ``info["outcome"]`` (float64 ``[]``) into the step.

    The reader of gymnasium ids outside aniso_envs (:func:`make_env` gives the aniso_envs envs TorchRL's
    ``default_info_dict_reader``, same keys and spec): torchrl's reader calls ``.dtype`` on every value
    and fails on the Python ``bool`` / ``float`` that many envs report; missing keys give ``False`` / NaN
    (the stock reader would write 0.0, an outcome deep inside the success region).
    """

    def __init__(self) -> None:
        self._info_spec = info_spec()

    def __call__(self, info_dict: dict[str, Any], tensordict):
        tensordict.set("is_success", torch.tensor(bool(info_dict.get("is_success", False))))
        tensordict.set("outcome", torch.tensor(float(info_dict.get("outcome", float("nan"))), dtype=torch.float64))
        return tensordict

    @property
    def info_spec(self) -> Composite:
        return self._info_spec


def _info_reader(env_id: str) -> BaseInfoDictReader:
    if _is_aniso_envs_id(env_id):
        return default_info_dict_reader(list(INFO_KEYS), spec=info_spec())
    return GoalInfoReader()


class GymGoalEnv(TransformedEnv):
    """The env :func:`make_env` returns: a ``GymEnv`` with the ``"observation"`` -> ``"state"`` rename.

    A subclass only so that torchrl 0.15 does not take ``TransformedEnv(make_env(...), t)`` for an
    accidental nesting: it auto-unwraps, with a ``UserWarning`` in every such pipeline, only when the inner
    env is exactly a ``TransformedEnv``. Wrapped, this env stays a layer of the outer one (same outputs).

    ``rand_action`` is ``EnvBase``'s (sample the env's own action spec), what ``TransformedEnv``'s does
    here (``GymEnv`` keeps ``EnvBase``'s): an outer ``TransformedEnv`` whose transforms change the action
    (e.g. :class:`~aniso_rl.envs.transforms.ActionBlockExpander`) refuses to delegate to an inner env that
    overrides ``rand_action``, and then samples its own spec instead.
    """

    rand_action = EnvBase.rand_action


def make_env(
    env_name: str,
    resolution: int | None = 64,
    seed: int | None = None,
    device: str | torch.device = "cpu",
    **env_kwargs: Any,
) -> GymGoalEnv:
    """A TorchRL env for ``env_name`` rendering ``resolution`` x ``resolution`` pixels.

    Output keys (unbatched env): ``"pixels"`` uint8 ``[H, W, 3]``, ``"state"`` / ``"proprio"`` /
    ``"goal_state"`` float64 vectors, ``"is_success"`` bool ``[]``, ``"outcome"`` float64 ``[]``, and the
    usual ``"done"`` / ``"terminated"`` / ``"truncated"`` ``[1]``; action ``"action"`` ``[A]``.

    Args:
        env_name: short name (``"tworoom"``, ``"pusht"``, ``"reacher"``, ``"cube"``), an ``aniso_envs/...``
            id, or any gymnasium id with the same observation contract.
        resolution: image side in pixels, passed to the env constructor; ``None`` keeps its default.
        seed: if given, seeds the env (``env.set_seed``); per-episode seeds go to ``env.reset(seed=...)``.
        device: device of the TorchRL env's outputs.
        **env_kwargs: forwarded to ``gymnasium.make`` (env constructor options, ``max_episode_steps``).

    Returns:
        a :class:`GymGoalEnv` (a ``TransformedEnv``): add transforms with ``env.append_transform(t)`` or
        wrap it, ``TransformedEnv(env, t)`` (no nested-TransformedEnv warning).

    Examples:
        >>> env = make_env("tworoom", resolution=64, seed=0)  # doctest: +SKIP
        >>> td = env.rollout(10)  # doctest: +SKIP
        >>> td["pixels"].shape  # doctest: +SKIP
        torch.Size([10, 64, 64, 3])
    """
    env_id = resolve_env_id(env_name)
    if resolution is not None:
        env_kwargs["resolution"] = int(resolution)
    base = GymEnv(env_id, device=device, **env_kwargs)
    base.set_info_dict_reader(_info_reader(env_id))
    env = GymGoalEnv(base, RenameTransform(["observation"], ["state"], create_copy=False))
    if seed is not None:
        env.set_seed(int(seed))
    return env
