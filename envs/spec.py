"""One :class:`EnvSpec` record per environment: everything the code knows about an env, in one place.

Every per-env table and name test of the repository reads these records: the gymnasium registration
(``aniso_envs.register_envs``, ``aniso_envs.ENV_IDS``), the data policy (:func:`aniso_envs.policies.make_policy`),
the reference collection options (``aniso_rl.data.reference_env_kwargs``), the ranking diagnostic's horizon
(``aniso_rl.eval.DIAGNOSTIC_HORIZONS``), the simulator planner's ``pixels=False`` option and the local cost
geometry recipe. Adding an env is one record in :data:`ENV_SPECS` (plus its module and its hydra
``recipes/configs/env/<name>.yaml``; docs/architecture.md, "Adding an env").

This module imports nothing but the standard library (the package registers itself cheaply, and
``aniso_envs`` imports nothing of ``aniso_rl``). The env classes and the policies are named by
``"module:attribute"`` strings and imported only when used (mujoco / gymnasium-robotics stay lazy).

Example:
    >>> env_spec("TwoRoom").env_id, env_spec("aniso_envs/PushT-v0").name, env_spec("pointmaze_umaze").name
    ('aniso_envs/TwoRoom-v0', 'pusht', 'pointmaze')
    >>> dict(env_spec("tworoom").reference_env_kwargs), env_spec("cube").diagnostic_horizon
    ({'terminate_on_success': True}, 15)
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

__all__ = ["EnvSpec", "LocalCostGeometry", "ENV_SPECS", "UnknownEnvError", "env_spec", "find_env_spec"]


def _frozen(mapping: Mapping[str, Any] | None) -> Mapping[str, Any]:
    return MappingProxyType(dict(mapping or {}))


def _load(target: str) -> Any:
    """Import ``"module:attribute"``."""
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


@dataclass(frozen=True)
class LocalCostGeometry:
    """The local cost geometry hook (``recipes/local_cost_geometry.py``) of an env with a movable object.

    The env itself provides the object API (``object_xy`` / ``with_object_xy`` / ``resting_state`` /
    ``object_half_width``); the spec says how the recipe draws it.

    Attributes:
        invert_y: draw the heatmaps with y pointing down (PushT's image coordinates).
    """

    invert_y: bool = False


@dataclass(frozen=True)
class EnvSpec:
    """What the repository knows about one env.

    Attributes:
        name: the short name (``"tworoom"``), the recipes' ``env=`` and the datasets' ``env_name``.
        env_id: the gymnasium id (``"aniso_envs/TwoRoom-v0"``).
        entry_point: the env class, ``"module:Class"`` (gymnasium's lazy entry point).
        max_episode_steps: gymnasium's time limit.
        success: the success test in words (docs/environments.md; the env's ``compute_success`` is the rule).
        policy: the scripted data policy, ``"module:Class"``; built as
            ``Class(action_space, seed=seed, **policy_kwargs, **user_kwargs)``.
        diagnostic_horizon: the ranking diagnostic's horizon H in env steps (paper Table ``outcome_scalars``).
        env_kwargs: constructor kwargs of the registration (``gym.make`` defaults).
        policy_kwargs: fixed kwargs of the policy (PointMaze: its maze).
        reference_env_kwargs: env options of the reference data protocol (``reference_env_kwargs``).
        aliases: further names that resolve to this env (lower-case), besides the short name and the id.
        pixels_option: the constructor takes ``pixels=False`` (MuJoCo envs: no per-step frame).
        local_cost_geometry: the local cost geometry hook, ``None`` where the env has no movable object.
        tuned_config: the tuned hydra settings (``recipes/configs/tuned/<tuned_config>.yaml``, also a
            ``aniso_rl.planners.CEM_BUDGETS`` name), ``None`` where the preset's apply.
    """

    name: str
    env_id: str
    entry_point: str
    max_episode_steps: int
    success: str
    policy: str
    diagnostic_horizon: int
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    policy_kwargs: Mapping[str, Any] = field(default_factory=dict)
    reference_env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    aliases: tuple[str, ...] = ()
    pixels_option: bool = False
    local_cost_geometry: LocalCostGeometry | None = None
    tuned_config: str | None = None

    def __post_init__(self) -> None:
        for name in ("env_kwargs", "policy_kwargs", "reference_env_kwargs"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        object.__setattr__(self, "aliases", tuple(a.lower() for a in self.aliases))

    def env_class(self) -> type:
        """The env class (imports its module)."""
        return _load(self.entry_point)

    def policy_class(self) -> Callable[..., Any]:
        """The data policy class (imports its module)."""
        return _load(self.policy)

    def make_policy(self, action_space, seed: int | None = None, **kwargs: Any) -> Any:
        """The env's data policy: ``policy_class()(action_space, seed=seed, **policy_kwargs, **kwargs)``."""
        return self.policy_class()(action_space, seed=seed, **{**self.policy_kwargs, **kwargs})


_POINTMAZE_SUCCESS = "||ball - goal|| <= 0.45 m; outcome = distance / 0.45"

#: short name -> spec, in registration order
ENV_SPECS: Mapping[str, EnvSpec] = MappingProxyType({spec.name: spec for spec in (
    EnvSpec(
        name="tworoom", env_id="aniso_envs/TwoRoom-v0", entry_point="aniso_envs.tworoom:TwoRoomEnv",
        max_episode_steps=100, success="||agent - target|| < 16 px; outcome = distance / 16",
        policy="aniso_envs.policies:TwoRoomExpertPolicy", diagnostic_horizon=20,
        # the reference episodes end early on success; the other envs run to their time limit
        reference_env_kwargs={"terminate_on_success": True},
    ),
    EnvSpec(
        name="pusht", env_id="aniso_envs/PushT-v0", entry_point="aniso_envs.pusht:PushTEnv",
        max_episode_steps=300,
        success="||(agent xy, block xy) - goal|| < 20 px and |wrapped angle error| < pi/9",
        policy="aniso_envs.policies:PushTPushingPolicy", diagnostic_horizon=25,
        local_cost_geometry=LocalCostGeometry(invert_y=True), tuned_config="pusht_cpu",
    ),
    EnvSpec(
        name="reacher", env_id="aniso_envs/Reacher-v0", entry_point="aniso_envs.reacher:ReacherEnv",
        max_episode_steps=200, success="both |qpos - goal| < 0.05 rad (raw angles); outcome = max error / 0.05",
        policy="aniso_envs._mujoco_policies:ReacherRandomPolicy", diagnostic_horizon=25,
        pixels_option=True, tuned_config="reacher_cpu",
    ),
    EnvSpec(
        name="cube", env_id="aniso_envs/Cube-v0", entry_point="aniso_envs.cube:CubeEnv",
        max_episode_steps=200, success="||cube - target|| <= 0.04 m; outcome = distance / 0.04",
        policy="aniso_envs._mujoco_policies:CubeOraclePolicy", diagnostic_horizon=15,
        pixels_option=True, local_cost_geometry=LocalCostGeometry(), tuned_config="cube_cpu",
    ),
    # PointMaze keeps gymnasium-robotics' limits (PointMaze_UMaze-v3: 300, PointMaze_Medium-v3: 600); not
    # in the paper: diagnostic horizon 20 env steps as TwoRoom (the other 2-D navigation task)
    EnvSpec(
        name="pointmaze", env_id="aniso_envs/PointMaze-UMaze-v0", entry_point="aniso_envs.pointmaze:PointMazeEnv",
        max_episode_steps=300, success=_POINTMAZE_SUCCESS, policy="aniso_envs._maze_policy:MazeWaypointPolicy",
        diagnostic_horizon=20, env_kwargs={"maze": "umaze"}, policy_kwargs={"maze": "umaze"},
        aliases=("pointmaze_umaze",), pixels_option=True,
    ),
    EnvSpec(
        name="pointmaze_medium", env_id="aniso_envs/PointMaze-Medium-v0",
        entry_point="aniso_envs.pointmaze:PointMazeEnv", max_episode_steps=600, success=_POINTMAZE_SUCCESS,
        policy="aniso_envs._maze_policy:MazeWaypointPolicy", diagnostic_horizon=20,
        env_kwargs={"maze": "medium"}, policy_kwargs={"maze": "medium"}, pixels_option=True,
    ),
)})


class UnknownEnvError(KeyError, ValueError):
    """No :class:`EnvSpec` for a name (a ``KeyError`` as a table lookup, a ``ValueError`` as a bad argument)."""

    def __str__(self) -> str:  # KeyError would print the repr of the message
        return str(self.args[0]) if self.args else ""


def _names() -> dict[str, str]:
    """Every accepted spelling (lower-case) -> short name: the short name, the aliases, the gymnasium id
    and its stem (``"tworoom-v0"``, ``"pointmaze_umaze"``: after the namespace, without ``-v<N>``,
    ``-`` read as ``_``)."""
    out: dict[str, str] = {}
    for spec in ENV_SPECS.values():
        stem = spec.env_id.lower().split("/")[-1].split("-v")[0]
        for spelling in (spec.name, *spec.aliases, spec.env_id.lower(), stem, stem.replace("-", "_")):
            out.setdefault(spelling, spec.name)
    return out


def find_env_spec(name: str) -> EnvSpec | None:
    """The spec of ``name`` or ``None``; spellings as :func:`env_spec`."""
    text = str(name).strip().rsplit(":", 1)[-1].lower()  # gymnasium's "module:EnvId"
    names = _names()
    short = names.get(text)
    if short is None:  # an id in another namespace or of another version: its stem
        stem = text.split("/")[-1].split("-v")[0]
        short = names.get(stem, names.get(stem.replace("-", "_")))
    return None if short is None else ENV_SPECS[short]


def env_spec(name: str) -> EnvSpec:
    """The :class:`EnvSpec` of an env named by its short name, an alias or its gymnasium id (any case, also
    in gymnasium's ``"module:EnvId"`` form or without the namespace, e.g. ``"PushT-v0"``).

    Raises:
        UnknownEnvError: (a ``KeyError`` and a ``ValueError``) naming the known envs.

    Example:
        >>> env_spec("aniso_envs:aniso_envs/Reacher-v0").name, env_spec("PointMaze-Medium-v0").name
        ('reacher', 'pointmaze_medium')
        >>> try:
        ...     env_spec("walker")
        ... except KeyError as err:
        ...     print(err)
        unknown env 'walker'; known envs: tworoom, pusht, reacher, cube, pointmaze, pointmaze_medium (or their gymnasium ids)
    """
    spec = find_env_spec(name)
    if spec is None:
        raise UnknownEnvError(f"unknown env {name!r}; known envs: {', '.join(ENV_SPECS)} (or their gymnasium ids)")
    return spec
