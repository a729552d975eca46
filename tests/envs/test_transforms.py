"""Planner-as-actor transforms on TwoRoom: pixels, goal injection, block expansion, rollout and Collector."""

import pickle
from functools import partial

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import Compose, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from aniso_rl.envs.factory import make_env
from aniso_rl.envs.pixels import to_model_pixels
from aniso_rl.envs.transforms import (
    ActionBlockExpander, GoalInjector, ModelPixels, denormalize_blocks, make_planning_env, normalize_blocks,
)
from aniso_rl.planners import LatentCEMPlanner

MEAN, STD = torch.tensor([0.1, -0.1]), torch.tensor([0.5, 0.5])
STEP_PX, SUCCESS_PX = 5.0, 16.0  # TwoRoom: agent += 5 px * action; success within 16 px


def _tworoom(start, goal_state, *, terminate_on_success=False, substep_keys=("proprio",)):
    goals = {"pixels": torch.zeros(1, 32, 32, 3, dtype=torch.uint8), "goal_state": torch.tensor([goal_state]),
             "state": torch.tensor([[*start, *goal_state]])}
    base = make_env("tworoom", resolution=32, terminate_on_success=terminate_on_success)
    expander = ActionBlockExpander(5, MEAN, STD, substep_keys=substep_keys)
    return TransformedEnv(base, Compose(GoalInjector(goals), expander), auto_unwrap=True)


def _block(raw):
    return normalize_blocks(torch.tensor(raw, dtype=torch.float32), MEAN, STD)


def test_block_normalisation_round_trip_and_layout():
    raw = torch.randn(3, 5, 2)
    blocks = normalize_blocks(raw, MEAN, STD)
    assert blocks.shape == (3, 10)
    # float32 z-score round trip: 2-3 ulp of |raw| <= 4; allclose's default rtol 1e-5 x |raw| covers it
    assert torch.allclose(denormalize_blocks(blocks, MEAN, STD, 5), raw, atol=1e-6)
    # Per-block-dim statistics [F*A] give the same map.
    assert torch.allclose(denormalize_blocks(blocks, MEAN.repeat(5), STD.repeat(5), 5), raw, atol=1e-6)
    assert torch.allclose(blocks[:, 2:4], (raw[:, 1] - MEAN) / STD)  # block = [a_0, a_1, ...]


def test_block_runs_frameskip_raw_steps_in_order_denormalised():
    start, goal = (50.0, 150.0), (180.0, 180.0)
    env = _tworoom(start, goal)
    td = env.reset()
    assert td["proprio"].tolist() == list(start) and td["block_steps"].item() == 0
    raw = [[1.0, 0.0], [0.0, 1.0], [-0.5, 0.5], [0.2, 0.2], [0.0, -1.0]]
    out = env.step(td.set("action", _block(raw)))["next"]
    path = torch.tensor(start, dtype=torch.float64) + STEP_PX * torch.tensor(raw, dtype=torch.float64).cumsum(0)
    # actions through the float32 round trip (<= 1e-7 each) x 5 px: <= 5e-6 px, + rtol 1e-5 x ~150 px
    assert torch.allclose(out["substeps", "proprio"], path, atol=1e-5)
    assert torch.allclose(out["proprio"], path[-1], atol=1e-5)
    assert out["block_steps"].item() == 5
    # The reward of the block is the sum of the raw rewards (TwoRoom: -distance / 16 px).
    expected = -(path - torch.tensor(goal, dtype=torch.float64)).norm(dim=-1).sum() / SUCCESS_PX
    assert out["reward"].item() == pytest.approx(expected.item(), rel=1e-5)


def test_block_spec_maps_the_raw_bounds_to_normalised_space():
    spec = _tworoom((50.0, 150.0), (180.0, 180.0)).action_spec
    assert spec.shape == (10,)
    assert torch.allclose(spec.space.low, ((-1 - MEAN) / STD).repeat(5))
    assert torch.allclose(spec.space.high, ((1 - MEAN) / STD).repeat(5))


def test_block_stops_at_done_and_success_is_ever():
    # Success (done, with terminate_on_success) after the 2nd raw step of 5: the block stops there.
    env = _tworoom((50.0, 150.0), (75.0, 150.0), terminate_on_success=True)
    out = env.step(env.reset().set("action", _block([[1.0, 0.0]] * 5)))["next"]
    assert out["block_steps"].item() == 2 and out["done"].item() and out["is_success"].item()
    assert out["proprio"].tolist() == [60.0, 150.0]
    # Without termination: inside the success radius after steps 1-2, outside at the end of the block.
    env = _tworoom((50.0, 150.0), (70.0, 150.0))
    out = env.step(env.reset().set("action", _block([[1.0, 0.0]] * 2 + [[-1.0, 0.0]] * 3)))["next"]
    assert out["outcome"].item() > 1.0  # not a success at the last raw step ...
    assert out["is_success"].item()  # ... but it held at some step of the block


def test_goal_injector_cycles_goals_and_sets_the_success_target():
    pixels = torch.randint(0, 256, (2, 32, 32, 3), dtype=torch.uint8)
    goals = {"pixels": pixels, "goal_state": torch.tensor([[50.0, 150.0], [180.0, 40.0]]),
             "state": torch.tensor([[50.0, 150.0, 100.0, 100.0], [30.0, 30.0, 100.0, 100.0]])}
    env = TransformedEnv(make_env("tworoom", resolution=32), GoalInjector(goals), auto_unwrap=True)
    for i in (0, 1, 0):
        td = env.reset()
        assert torch.equal(td["goal", "pixels"], pixels[i])
        assert td["goal_state"].tolist() == goals["goal_state"][i].tolist()
        assert ("goal", "state") not in td.keys(True)  # one goal-state key: "goal_state"
        assert td["proprio"].tolist() == goals["state"][i, :2].tolist()
        # the state observation is re-read after the target changed: agent xy, then the injected target
        assert td["state"].tolist() == goals["state"][i, :2].tolist() + goals["goal_state"][i].tolist()
        # goal 0 is the start position itself: the env's success test uses the injected target.
        assert td["is_success"].item() == (i == 0)
    nxt = env.step(td.set("action", torch.zeros(2)))["next"]
    assert torch.equal(nxt["goal", "pixels"], pixels[0]) and nxt["is_success"].item()
    assert nxt["goal_state"].tolist() == goals["goal_state"][0].tolist()


def test_goal_injector_defaults_to_the_envs_own_goal_and_model_pixels_convert():
    env = TransformedEnv(make_env("tworoom", resolution=32, seed=0),
                         Compose(GoalInjector(), ModelPixels(size=16)), auto_unwrap=True)
    td = env.reset()
    gym_env = env.base_env._env.unwrapped
    goal_image = torch.as_tensor(gym_env.render_goal())
    assert torch.allclose(td["goal", "pixels"], to_model_pixels(goal_image, size=16))
    assert td["goal_state"].tolist() == gym_env.get_goal_state().tolist()
    assert td["pixels"].shape == (3, 16, 16) and td["pixels"].dtype == torch.float32
    assert env.observation_spec["goal", "pixels"].shape == (3, 16, 16)
    check_env_specs(env)


def _planner(model, action_spec, budget, **kwargs):
    return LatentCEMPlanner.from_world_model(model, action_spec=action_spec, **{**budget, **kwargs})


def _planning_env(seed, primer=None, max_steps=100):
    return make_planning_env(make_env("tworoom", resolution=32, seed=seed, max_episode_steps=max_steps),
                             action_mean=MEAN, action_std=STD, image_size=32, primer=primer)


def test_planner_as_the_policy_of_env_rollout(smoke_model, smoke_cem):
    spec = _planning_env(0).action_spec_unbatched
    planner = _planner(smoke_model, spec, smoke_cem, replan_every=2)
    env = _planning_env(0, planner.make_primer())
    check_env_specs(env)
    td = env.rollout(4, planner)
    assert td["planner", "remaining"].squeeze(-1).tolist() == [1, 0, 1, 0]
    plan = td["planner", "mean"]
    assert torch.equal(plan[1], plan[0]) and not torch.equal(plan[2], plan[1])  # replanned after 2 blocks
    assert torch.equal(td["action"][1], spec.project(plan[0][1]))  # block 1 of the plan, in order
    assert spec.is_in(td["action"])


def test_planner_drives_a_collector_over_two_envs(smoke_model, smoke_cem):
    spec = _planning_env(0).action_spec_unbatched
    planner = _planner(smoke_model, spec, smoke_cem, replan_every=3)
    primer = planner.make_primer()
    # 10 raw steps = 2 blocks per episode: the reset (is_init) forces a replan before 3 blocks ran.
    envs = SerialEnv(2, [partial(_planning_env, 0, primer, 10), partial(_planning_env, 1, primer, 10)])
    collector = Collector(envs, planner, frames_per_batch=8, total_frames=8)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    assert batch.shape == (2, 4)
    assert batch["is_init"].squeeze(-1).tolist() == [[True, False, True, False]] * 2
    assert batch["planner", "remaining"].squeeze(-1).tolist() == [[2, 1, 2, 1]] * 2
    assert batch["block_steps"][:, 1:].squeeze(-1).tolist() == [[5, 0, 5]] * 2  # 0 = the reset frame
    assert spec.is_in(batch["action"])
    # Independent envs (different starts and goals) got different plans from one batched call.
    assert not torch.allclose(batch["planner", "mean"][0, 0], batch["planner", "mean"][1, 0])
    assert torch.equal(batch["action"][:, 1], batch["planner", "mean"][:, 0, 1].clamp(spec.space.low, spec.space.high))


def test_a_planner_a_collector_ran_pickles_and_plans_the_same_actions(smoke_model, smoke_cem):
    # torchrl 0.15's Collector registers itself in the policy's env (a weakref, which does not pickle):
    # through the planner's attribute forwarding, that is the planner's latent env.
    spec = _planning_env(0).action_spec_unbatched
    planner = _planner(smoke_model, spec, smoke_cem)
    primer = planner.make_primer()
    envs = SerialEnv(2, [partial(_planning_env, 0, primer, 10), partial(_planning_env, 1, primer, 10)])
    collector = Collector(envs, planner, frames_per_batch=4, total_frames=4)
    try:
        batch = next(iter(collector))
        assert planner.env.collector is collector  # registered while the collector lives
        copy = pickle.loads(pickle.dumps(planner))
    finally:
        collector.shutdown()
    assert copy.env.collector is None  # a copy belongs to no collector
    td = batch[:, -1]["next"].exclude("planner").clone()  # the last frames: a fresh plan for both envs
    mine, theirs = planner(td.clone()), copy(td.clone())  # the same generator state: the same samples
    assert torch.equal(mine["action"], theirs["action"]) and torch.equal(mine["planner", "mean"],
                                                                          theirs["planner", "mean"])


def test_a_collector_runs_no_plan_before_its_first_step(smoke_model, smoke_cem, monkeypatch):
    # torchrl 0.15's Collector runs the policy once at construction when the env already declares every
    # key of the policy's spec: the primer leaves the cost (an output, not state) to the planner's spec.
    spec = _planning_env(0).action_spec_unbatched
    planner = _planner(smoke_model, spec, smoke_cem)
    calls = []
    plan = planner.plan
    monkeypatch.setattr(planner, "plan", lambda *a, **k: calls.append(len(calls)) or plan(*a, **k))
    primer = planner.make_primer()
    envs = SerialEnv(2, [partial(_planning_env, 0, primer, 10), partial(_planning_env, 1, primer, 10)])
    collector = Collector(envs, planner, frames_per_batch=4, total_frames=4)
    try:
        assert calls == []
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    assert calls == [0]  # one plan for both envs at the first step; the second block executes it
    assert batch["planner", "cost"].shape == (2, 2, 1)
    assert torch.equal(batch["planner", "cost"][:, 0], batch["planner", "cost"][:, 1])  # carried, not replanned
    assert (batch["planner", "cost"] != 0).all()


@pytest.mark.slow
def test_planner_drives_a_collector_over_a_parallel_env(smoke_model, smoke_cem):
    from torchrl.envs import ParallelEnv

    spec = _planning_env(0).action_spec_unbatched
    planner = _planner(smoke_model, spec, smoke_cem)
    primer = planner.make_primer()
    # Lambdas (pickled by value) over library functions only: the workers need not import the tests.
    fns = [lambda s=s: make_planning_env(make_env("tworoom", resolution=32, seed=s), image_size=32, primer=primer)
           for s in (0, 1)]
    collector = Collector(ParallelEnv(2, fns), planner, frames_per_batch=12, total_frames=12)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    assert batch.shape == (2, 6)
    # Default replan_every: all 5 blocks of a plan, then a replan at the 6th block.
    assert batch["planner", "remaining"].squeeze(-1).tolist() == [[4, 3, 2, 1, 0, 4]] * 2
    assert spec.is_in(batch["action"])
