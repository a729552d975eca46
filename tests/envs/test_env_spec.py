"""The env specs (aniso_envs.spec) and the readers of them: every registered id has a spec and vice versa,
the accepted spellings, the unknown-name error, and that each reader returns what its own table /
if-chain returned before the specs (the literal values below were copied from that code)."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.envs.registration import registry

import aniso_envs
from aniso_envs.policies import make_policy
from aniso_envs.spec import ENV_SPECS, EnvSpec, UnknownEnvError, env_spec, find_env_spec

ROOT = Path(__file__).resolve().parents[2]

# before the specs: envs/__init__.py's ENV_IDS and _SPECS (id -> entry point, time limit, kwargs)
OLD_ENV_IDS = {
    "tworoom": "aniso_envs/TwoRoom-v0",
    "pusht": "aniso_envs/PushT-v0",
    "reacher": "aniso_envs/Reacher-v0",
    "cube": "aniso_envs/Cube-v0",
    "pointmaze": "aniso_envs/PointMaze-UMaze-v0",
    "pointmaze_medium": "aniso_envs/PointMaze-Medium-v0",
}
OLD_REGISTRATION = {
    "aniso_envs/TwoRoom-v0": ("aniso_envs.tworoom:TwoRoomEnv", 100, {}),
    "aniso_envs/PushT-v0": ("aniso_envs.pusht:PushTEnv", 300, {}),
    "aniso_envs/Reacher-v0": ("aniso_envs.reacher:ReacherEnv", 200, {}),
    "aniso_envs/Cube-v0": ("aniso_envs.cube:CubeEnv", 200, {}),
    "aniso_envs/PointMaze-UMaze-v0": ("aniso_envs.pointmaze:PointMazeEnv", 300, {"maze": "umaze"}),
    "aniso_envs/PointMaze-Medium-v0": ("aniso_envs.pointmaze:PointMazeEnv", 600, {"maze": "medium"}),
}
# envs/policies.py's if-chain: name -> (policy class, fixed kwargs)
OLD_POLICIES = {
    "tworoom": ("aniso_envs.policies:TwoRoomExpertPolicy", {}),
    "pusht": ("aniso_envs.policies:PushTPushingPolicy", {}),
    "reacher": ("aniso_envs._mujoco_policies:ReacherRandomPolicy", {}),
    "cube": ("aniso_envs._mujoco_policies:CubeOraclePolicy", {}),
    "pointmaze": ("aniso_envs._maze_policy:MazeWaypointPolicy", {"maze": "umaze"}),
    "pointmaze_medium": ("aniso_envs._maze_policy:MazeWaypointPolicy", {"maze": "medium"}),
}
# aniso_rl/eval/ranking_cases.py's DIAGNOSTIC_HORIZONS
OLD_HORIZONS = {"tworoom": 20, "reacher": 25, "pusht": 25, "cube": 15, "pointmaze": 20, "pointmaze_medium": 20}
# aniso_rl/data/collection.py's REFERENCE_ENV_KWARGS (every other env: {})
OLD_REFERENCE_KWARGS = {"tworoom": {"terminate_on_success": True}}
# aniso_rl/planners/simulator.py's _NO_PIXELS_OPTION; recipes/local_cost_geometry.py's invert_y (== "pusht")
OLD_NO_PIXELS_OPTION = ("tworoom", "pusht")
OLD_INVERT_Y = {"pusht"}


def test_every_registered_id_has_a_spec_and_vice_versa():
    registered = {env_id for env_id in registry if env_id.startswith("aniso_envs/")}
    assert registered == {spec.env_id for spec in ENV_SPECS.values()}
    for name, spec in ENV_SPECS.items():
        assert isinstance(spec, EnvSpec) and spec.name == name
        gym_spec = registry[spec.env_id]
        assert (gym_spec.entry_point, gym_spec.max_episode_steps, gym_spec.kwargs) == (
            spec.entry_point, spec.max_episode_steps, dict(spec.env_kwargs))


def test_registration_and_env_ids_unchanged():
    assert aniso_envs.ENV_IDS == OLD_ENV_IDS and list(aniso_envs.ENV_IDS) == list(OLD_ENV_IDS)
    for env_id, (entry, steps, kwargs) in OLD_REGISTRATION.items():
        gym_spec = registry[env_id]
        assert (gym_spec.entry_point, gym_spec.max_episode_steps, gym_spec.kwargs) == (entry, steps, kwargs)


def test_spec_is_frozen():
    spec = env_spec("tworoom")
    with pytest.raises(AttributeError):
        spec.name = "x"  # type: ignore[misc]
    with pytest.raises(TypeError):
        spec.reference_env_kwargs["terminate_on_success"] = False  # type: ignore[index]


@pytest.mark.parametrize("spelling, name", [
    ("tworoom", "tworoom"), ("TwoRoom", "tworoom"), ("TWOROOM", "tworoom"), ("aniso_envs/TwoRoom-v0", "tworoom"),
    ("aniso_envs:aniso_envs/TwoRoom-v0", "tworoom"), ("aniso_envs/tworoom-v0", "tworoom"), ("TwoRoom-v0", "tworoom"),
    ("PushT", "pusht"), ("aniso_envs/PushT-v0", "pusht"), ("aniso_envs/Reacher-v0", "reacher"), ("Cube", "cube"),
    ("pointmaze", "pointmaze"), ("pointmaze_umaze", "pointmaze"), ("PointMaze-UMaze-v0", "pointmaze"),
    ("aniso_envs/PointMaze-UMaze-v0", "pointmaze"), ("pointmaze_medium", "pointmaze_medium"),
    ("aniso_envs/PointMaze-Medium-v0", "pointmaze_medium"),
])
def test_spellings_resolve(spelling, name):
    assert env_spec(spelling).name == name
    assert find_env_spec(spelling) is ENV_SPECS[name]


@pytest.mark.parametrize("name", ["pong", "", "aniso_fake/Point-v0", "tests.data.fake_env:aniso_fake/Point-v0"])
def test_unknown_name_names_the_known_envs(name):
    assert find_env_spec(name) is None
    with pytest.raises(UnknownEnvError, match="unknown env") as err:
        env_spec(name)
    assert isinstance(err.value, KeyError) and isinstance(err.value, ValueError)
    assert all(known in str(err.value) for known in OLD_ENV_IDS)


def test_factory_names_unchanged():
    from aniso_rl.data import canonical_env_name
    from aniso_rl.envs import resolve_env_id, short_env_name

    for name, env_id in OLD_ENV_IDS.items():
        assert resolve_env_id(name) == resolve_env_id(name.upper()) == resolve_env_id(env_id) == env_id
        assert short_env_name(env_id) == short_env_name(name) == canonical_env_name(env_id) == name
    # other ids pass through, as before
    assert resolve_env_id("CartPole-v1") == short_env_name("CartPole-v1") == "CartPole-v1"
    assert canonical_env_name("tests.data.fake_env:aniso_fake/Point-v0") == "aniso_fake/point-v0"


@pytest.mark.parametrize("name", list(OLD_POLICIES))
def test_make_policy_unchanged(name):
    target, fixed = OLD_POLICIES[name]
    assert ENV_SPECS[name].policy == target and dict(ENV_SPECS[name].policy_kwargs) == fixed
    module, _, cls_name = target.partition(":")
    space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
    for spelling in (name, OLD_ENV_IDS[name]):
        policy = make_policy(spelling, space, seed=3)
        assert type(policy).__module__ == module and type(policy).__name__ == cls_name


def test_make_policy_same_actions_as_the_class():
    from aniso_envs.policies import PushTPushingPolicy, TwoRoomExpertPolicy

    for name, cls in (("tworoom", TwoRoomExpertPolicy), ("pusht", PushTPushingPolicy)):
        env = gym.make(OLD_ENV_IDS[name], resolution=16)
        obs, _ = env.reset(seed=0)
        a, b = make_policy(name, env.action_space, seed=7), cls(env.action_space, seed=7)
        a.reset(obs), b.reset(obs)
        for _ in range(5):
            np.testing.assert_array_equal(a(obs), b(obs))
        env.close()


def test_ranking_horizons_unchanged():
    from aniso_rl.eval import DIAGNOSTIC_HORIZONS

    assert DIAGNOSTIC_HORIZONS == OLD_HORIZONS


def test_reference_env_kwargs_unchanged():
    from aniso_rl.data import reference_env_kwargs
    from aniso_rl.data.collection import REFERENCE_ENV_KWARGS

    assert REFERENCE_ENV_KWARGS == OLD_REFERENCE_KWARGS
    for name, env_id in OLD_ENV_IDS.items():
        expected = OLD_REFERENCE_KWARGS.get(name, {})
        assert reference_env_kwargs(name) == reference_env_kwargs(env_id) == expected
    assert reference_env_kwargs("CartPole-v1") == {}
    reference_env_kwargs("tworoom")["terminate_on_success"] = False  # a copy: the spec is untouched
    assert reference_env_kwargs("tworoom") == {"terminate_on_success": True}


def test_simulator_pixels_option_unchanged():
    from aniso_rl.planners import simulator

    assert simulator._NO_PIXELS_OPTION == OLD_NO_PIXELS_OPTION


def test_local_cost_geometry_hooks_unchanged(recipes):
    module = recipes.module("local_cost_geometry")
    for name in OLD_ENV_IDS:
        assert module.invert_y(name) is (name in OLD_INVERT_Y)
    assert module.invert_y("CartPole-v1") is False
    # the envs with a geometry hook are those whose class has the movable-object API
    for name, spec in ENV_SPECS.items():
        assert (spec.local_cost_geometry is not None) == (getattr(spec.env_class(), "object_xy", None) is not None)


def test_tuned_configs_exist():
    from aniso_rl.planners import CEM_BUDGETS

    tuned = {spec.tuned_config for spec in ENV_SPECS.values() if spec.tuned_config is not None}
    files = {p.stem for p in (ROOT / "recipes" / "configs" / "tuned").glob("*.yaml")}
    assert tuned == files
    assert tuned <= set(CEM_BUDGETS)
    for spec in ENV_SPECS.values():
        assert (ROOT / "recipes" / "configs" / "env" / f"{spec.name}.yaml").is_file()
