"""SimulatorRollout: a candidate's rollout is the env stepped from the same state with the same raw actions,
its two scores are the env's goal distance and the encoded end frame, and planners read its start states
from their TensorDict."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from aniso_rl.envs.factory import resolve_env_id
from aniso_rl.envs.pixels import to_model_pixels
from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.planners import (LatentCEMPlanner, SimulatorOutcomeCost, SimulatorRollout, TerminalGoalCost)

RES = 32
# env, raw action dim R (the smoke model's block is F x R, F = 5)
ENVS = [("tworoom", 2), ("pusht", 2), ("reacher", 2), ("cube", 5)]


def _model(raw_dim: int) -> LeWorldModel:
    torch.manual_seed(0)
    return LeWorldModel(world_model_config("smoke", image_size=RES, action_dim=5 * raw_dim)).eval()


def _start(env_name: str, seed: int):
    env = gym.make(resolve_env_id(env_name), resolution=RES).unwrapped
    env.reset(seed=seed)
    for a in np.random.default_rng(seed).uniform(-1, 1, (7, *env.action_space.shape)):
        env.step(a)  # a start in motion (PushT / Reacher velocities are part of the state)
    state, goal = env.get_state(), env.get_goal_state()
    env.close()
    return state, goal


def _fresh_run(env_name: str, state, raw_actions):
    env = gym.make(resolve_env_id(env_name), resolution=RES).unwrapped
    env.set_state(state)
    for a in raw_actions:
        env.step(a)
    return env


@pytest.mark.parametrize("env_name,raw_dim", ENVS)
def test_candidate_equals_a_fresh_env_stepped_with_the_same_raw_actions(env_name, raw_dim):
    model = _model(raw_dim)
    mean = torch.linspace(-0.2, 0.1, raw_dim)
    std = torch.linspace(0.3, 0.5, raw_dim)
    sim = SimulatorRollout(model, env_name, resolution=RES, action_mean=mean, action_std=std, frameskip=5)
    (s0, g0), (s1, g1) = _start(env_name, 0), _start(env_name, 1)
    sim.set_start(np.stack([s0, s1]), np.stack([g0, g1]))
    gen = torch.Generator().manual_seed(0)
    cand = torch.randn(2, 3, 2, 5 * raw_dim, generator=gen).clamp(-2, 2)  # B 2, N 3, H 2
    pred = sim.rollout(torch.zeros(2, 1, model.latent_dim), cand)
    assert pred.shape == (2, 3, 1, 1) and sim.env_steps == 2 * 3 * 2 * 5
    for i, (s, g) in enumerate(((s0, g0), (s1, g1))):
        for j in range(3):
            raw = (cand[i, j].view(10, raw_dim) * std + mean).double().numpy()  # [H * F, R]: block b runs F raw steps
            env = _fresh_run(env_name, s, raw)
            expected = env.compute_outcome(env.goal_state_from_state(env.get_state()), g)
            # float32 like the latents it stands in for: the outcome rounded once, nothing else
            assert torch.equal(pred[i, j, 0, 0], torch.tensor(float(expected), dtype=torch.float32))
            if (i, j) == (1, 2):  # the last candidate run: the simulator's env is where the fresh one is
                assert np.array_equal(sim.env.get_state(), env.get_state())
            env.close()
    sim.close()


def test_a_candidate_end_state_is_bit_identical_to_a_fresh_env():
    """The float32 return above rounds the outcome: the end state itself is exact (float64)."""
    model = _model(2)
    sim = SimulatorRollout(model, "tworoom", resolution=RES, frameskip=5)
    s, g = _start("tworoom", 3)
    raw = np.random.default_rng(0).uniform(-1, 1, (25, 2))
    end = sim.run(s, raw)
    assert np.array_equal(end, _fresh_run("tworoom", s, raw).get_state())


@pytest.mark.parametrize("env_name", ["tworoom", "reacher"])  # Reacher's copy is built with pixels=False
def test_latent_mode_returns_the_encoded_end_frame_and_the_cost_is_its_goal_distance(env_name):
    model = _model(2)
    sim = SimulatorRollout(model, env_name, resolution=RES, frameskip=5, mode="latent")
    s, _ = _start(env_name, 2)
    sim.set_start(s[None])  # no target needed: the goal is a latent
    cand = torch.randn(1, 2, 3, 10, generator=torch.Generator().manual_seed(1))
    pred = sim.rollout(torch.zeros(1, 1, model.latent_dim), cand)
    assert pred.shape == (1, 2, 1, model.latent_dim)
    goal = torch.randn(1, model.latent_dim, generator=torch.Generator().manual_seed(2))
    cost = TerminalGoalCost()(pred, goal)
    frames = torch.stack([torch.from_numpy(_fresh_run(env_name, s, cand[0, j].view(15, 2).double().numpy()).render())
                          for j in range(2)])
    with torch.inference_mode():  # one batch of both frames, as the simulator encodes them (bit-equal results)
        z = model.encode(to_model_pixels(frames, size=RES))
    assert torch.equal(pred[0, :, 0], z)
    assert torch.equal(cost[0], (z - goal).pow(2).sum(-1))


def test_outcome_search_moves_the_agent_to_a_nearby_target():
    """Closed form: TwoRoom moves the agent by STEP_PX x action per raw step (no wall nearby), so a target
    40 px to the right is reachable in 2 blocks; CEM on the true distance ends inside the 16 px boundary."""
    model = _model(2)
    sim = SimulatorRollout(model, "tworoom", resolution=RES, frameskip=5)
    sim.set_start(torch.tensor([[40.0, 60.0, 0.0, 0.0]]), goal_state=torch.tensor([[80.0, 60.0]]))
    planner = LatentCEMPlanner.from_world_model(sim, SimulatorOutcomeCost(), num_candidates=32, top_k=4,
                                                optim_steps=3, planning_horizon=2, seed=0)
    start = sim.rollout(torch.zeros(1, 1, 32), torch.zeros(1, 1, 2, 10))[0, 0, 0, 0]  # doing nothing
    assert float(start) == pytest.approx(40.0 / 16.0)
    mean, _, best = planner.plan(torch.zeros(1, 32), torch.zeros(1, 32))
    end = sim.rollout(torch.zeros(1, 1, 32), mean[:, None])[0, 0, 0, 0]
    assert float(best) < 1.0 and float(end) < 1.0  # the best elite, and the refitted plan, inside the boundary


def test_planner_forward_hands_the_rows_states_to_the_simulator():
    model = _model(2)
    sim = SimulatorRollout(model, "tworoom", resolution=RES, frameskip=5)
    planner = LatentCEMPlanner.from_world_model(sim, SimulatorOutcomeCost(), num_candidates=8, top_k=2,
                                                optim_steps=1, planning_horizon=2, seed=0)
    states = torch.tensor([[40.0, 60.0, 0.0, 0.0], [150.0, 150.0, 0.0, 0.0]], dtype=torch.float64)
    goals = torch.tensor([[80.0, 60.0], [150.0, 120.0]], dtype=torch.float64)
    td = TensorDict({"pixels": torch.zeros(2, 3, RES, RES), ("goal", "pixels"): torch.zeros(2, 3, RES, RES),
                     "state": states, "goal_state": goals}, [2])
    out = planner(td)
    assert np.array_equal(sim._start, states.numpy()) and np.array_equal(sim._goal, goals.numpy())
    assert out["action"].shape == (2, 10)
    # a replan of row 1 only hands the simulator that row
    td = out.clone()
    td.set(("planner", "remaining"), torch.tensor([[1], [0]]))
    td.set("state", states.flip(0))
    planner(td)
    assert np.array_equal(sim._start, states[:1].numpy())


def test_refusals():
    model = _model(2)
    with pytest.raises(ValueError, match="mode"):
        SimulatorRollout(model, "tworoom", resolution=RES, mode="true")
    sim = SimulatorRollout(model, "tworoom", resolution=RES)
    with pytest.raises(RuntimeError, match="no start states"):
        sim.rollout(torch.zeros(1, 1, 32), torch.zeros(1, 1, 2, 10))
    with pytest.raises(ValueError, match="goal_state"):
        sim.set_start(np.zeros((1, 4)))
    sim.set_start(np.zeros((1, 4)), np.zeros((1, 2)))
    with pytest.raises(TypeError, match="not differentiable"):
        sim.rollout(torch.zeros(1, 1, 32), torch.zeros(1, 1, 2, 10, requires_grad=True))
    with pytest.raises(ValueError, match="rows of candidates"):
        sim.rollout(torch.zeros(2, 1, 32), torch.zeros(2, 1, 2, 10))
    with pytest.raises(KeyError, match="state"):
        sim.prepare_plan(TensorDict({}, []))
    with pytest.raises(ValueError, match="latent cost"):
        SimulatorOutcomeCost()(torch.zeros(1, 2, 1, 32), torch.zeros(1, 32))
    with pytest.raises(ValueError, match="takes raw actions"):
        SimulatorRollout(_model(5), "tworoom", resolution=RES)  # a Cube-sized block on TwoRoom


def _planning_env_continuation(env_name: str, start: np.ndarray, goal_state: np.ndarray, blocks: torch.Tensor):
    """The planning env's "state" after block 0 (what a replanning planner reads) and its state after the
    next blocks; the simulator runs those blocks from the former."""
    from aniso_rl.envs import make_env
    from aniso_rl.envs.transforms import make_planning_env

    probe = gym.make(resolve_env_id(env_name), resolution=RES).unwrapped
    goal_px = torch.from_numpy(probe.set_state(start)["pixels"])[None]
    probe.close()
    goals = {"pixels": goal_px, "goal_state": torch.as_tensor(goal_state)[None], "state": torch.as_tensor(start)[None]}
    env = make_planning_env(make_env(env_name, resolution=RES), frameskip=5, image_size=RES, goals=goals)
    td = env.reset()
    td = env.step(td.set("action", blocks[0]))["next"]
    mid = td["state"].numpy().copy()
    for block in blocks[1:]:
        td = env.step(td.set("action", block))["next"]
    env.close()
    return mid, td["state"].numpy()


@pytest.mark.parametrize("env_name,start,bound", [
    ("tworoom", [40.0, 60.0, 0.0, 0.0], 0.0),
    # PushT with the agent pushing the block: set_state rebuilds the pymunk space (contacts settle again in
    # its settling step), so a restored copy drifts from the original: 3e-14 px here, 0.03 - 0.07 world px
    # over 25 raw steps of sustained pushing (5 random pushes measured); the success boundary is 20 px
    ("pusht", [200.0, 256.0, 256.0, 256.0, 0.0, 0.0, 0.0], 0.5),
])
def test_the_planning_envs_state_observation_restores_the_simulator(env_name, start, bound):
    """A replanning simulator search starts from the TensorDict's "state": running the remaining blocks
    from it lands where the planning env itself goes (exactly on TwoRoom)."""
    sim = SimulatorRollout(_model(2), env_name, resolution=RES, frameskip=5)
    gen = torch.Generator().manual_seed(0)
    blocks = (torch.tensor([0.3, 0.0]).repeat(5) + 0.2 * torch.randn(6, 10, generator=gen)).clamp(-1, 1)
    start = np.array(start)
    with_goal = gym.make(resolve_env_id(env_name), resolution=RES).unwrapped
    goal_state = with_goal.goal_state_from_state(start)
    with_goal.close()
    mid, end = _planning_env_continuation(env_name, start, goal_state, blocks)
    simulated = sim.run(mid, sim.raw_actions(blocks[1:]).reshape(-1, 2))
    assert np.abs(simulated - end).max() <= bound
    if env_name == "pusht":
        assert not np.array_equal(mid[2:5], start[2:5])  # the block did move: the contact case was tested
