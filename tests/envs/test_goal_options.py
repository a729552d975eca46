"""GoalInjector chooses the start and the target through gymnasium's reset options, never by mutating the env."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.envs import TransformedEnv

from aniso_rl.envs.factory import make_env, resolve_env_id
from aniso_rl.envs.transforms import GoalInjector


def _goals(name, seed=3):
    """A start state and a success target of another episode of the env (a dataset-like pair)."""
    env = gym.make(resolve_env_id(name), resolution=32).unwrapped
    start, _ = env.reset(seed=seed)
    other, _ = env.reset(seed=seed + 1)
    env.close()
    goal_state = env.goal_state_from_state(other["state"])
    return {"pixels": torch.zeros(1, 32, 32, 3, dtype=torch.uint8), "goal_state": torch.as_tensor(goal_state)[None],
            "state": torch.as_tensor(start["state"])[None]}


def test_goal_injector_resets_with_options_and_never_mutates_the_env(monkeypatch):
    goals = _goals("tworoom")
    env = TransformedEnv(make_env("tworoom", resolution=32, seed=0), GoalInjector(goals), auto_unwrap=True)
    gym_env = env.base_env._env.unwrapped
    calls, inside_reset = [], [False]
    reset = gym_env.reset

    def spy_reset(*, seed=None, options=None):
        calls.append(options)
        inside_reset[0] = True
        try:
            return reset(seed=seed, options=options)
        finally:
            inside_reset[0] = False

    def refuse(original):
        def setter(*args, **kwargs):  # the env's own reset may use its setters; nobody else may
            if not inside_reset[0]:
                raise AssertionError("GoalInjector mutated the env instead of passing reset options")
            return original(*args, **kwargs)
        return setter

    monkeypatch.setattr(gym_env, "reset", spy_reset)
    monkeypatch.setattr(gym_env, "set_state", refuse(gym_env.set_state))
    monkeypatch.setattr(gym_env, "set_goal_state", refuse(gym_env.set_goal_state))
    td = env.reset()
    options = calls[-1]
    assert sorted(options) == ["goal_state", "state"]
    assert np.array_equal(options["state"], goals["state"][0].numpy())
    assert np.array_equal(options["goal_state"], goals["goal_state"][0].numpy())
    # TwoRoom's state is [agent xy, target xy]: the start's agent, the injected target
    assert td["state"].tolist() == goals["state"][0, :2].tolist() + goals["goal_state"][0].tolist()
    assert td["goal_state"].tolist() == goals["goal_state"][0].tolist()
    assert ("goal", "state") not in td.keys(True)  # one goal-state key: "goal_state"


@pytest.mark.parametrize("name", ["tworoom", "pusht", "reacher", "cube"])
def test_the_reset_is_the_envs_own_for_the_injected_start_and_target(name):
    goals = _goals(name)
    env = TransformedEnv(make_env(name, resolution=32, seed=0), GoalInjector(goals), auto_unwrap=True)
    td = env.reset()
    ref = gym.make(resolve_env_id(name), resolution=32).unwrapped
    obs, info = ref.reset(seed=0, options={"state": goals["state"][0].numpy(), "goal_state": goals["goal_state"][0].numpy()})
    for key in ("state", "proprio", "goal_state", "achieved_goal", "desired_goal"):
        assert torch.equal(td[key], torch.as_tensor(obs[key])), key
    assert td["is_success"].item() == bool(info["is_success"])
    assert td["outcome"].item() == float(info["outcome"])  # the env's float64, read by the stock reader
    if name != "cube":  # Cube draws its target's yaw from the env's RNG: the frame depends on the seed stream
        assert torch.equal(td["pixels"], torch.as_tensor(obs["pixels"]))
    ref.close()
    env.close()
