"""planning_decomposition: the three planners on the same smoke pairs (TwoRoom, 32 px, the smoke checkpoint),
aligned per-pair outcomes, the true-cost search solving the pairs, determinism under the seed."""

from __future__ import annotations

import pytest
import torch

from aniso_rl.data import load_dataset
from aniso_rl.eval import DECOMPOSITION_PLANNERS, planning_decomposition, sample_eval_pairs, start_outcomes
from aniso_rl.planners import CEMBudget
from aniso_rl.training.model_file import load_world_model

# 24 candidates x 3 iterations x 25 raw steps = 1800 TwoRoom steps per plan (~0.25 s), 2 plans per pair
CEM = CEMBudget(num_candidates=24, top_k=4, optim_steps=3, planning_horizon=5, replan_every=5)


@pytest.fixture(scope="module")
def setup(smoke_data, smoke_checkpoint):
    model, record = load_world_model(smoke_checkpoint)
    pairs = sample_eval_pairs(load_dataset(smoke_data), 4, 25, seed=0, split="all")
    kw = dict(env_name="tworoom", resolution=32, action_mean=record.action_mean, action_std=record.action_std,
              frameskip=record.frameskip, cem=CEM, seed=0, budget=50)
    return model, pairs, kw


@pytest.fixture(scope="module")
def decomposition(setup):
    model, pairs, kw = setup
    return planning_decomposition(model, pairs, **kw)


def test_three_aligned_per_pair_outcomes_on_the_same_pairs(setup, decomposition):
    _, pairs, _ = setup
    out = decomposition
    assert out["planners"] == list(DECOMPOSITION_PLANNERS)
    assert torch.equal(out["start_rows"], pairs.start_rows) and torch.equal(out["goal_rows"], pairs.goal_rows)
    for name in DECOMPOSITION_PLANNERS:
        assert out["success"][name].shape == (4,) and out["success"][name].dtype == torch.bool
        # success is "outcome < 1 at some raw step": the same episodes' min outcome says so
        assert torch.equal(out["success"][name], out["min_outcome"][name] < 1.0)
        assert torch.equal(out["success"][name], out["first_success_step"][name] >= 0)
    # the simulator planners paid H x F raw steps per candidate; the latent one none
    per_plan = CEM.num_candidates * CEM.optim_steps * CEM.planning_horizon * 5
    steps = out["simulator_steps"]
    assert steps["latent"] == 0
    for name in ("simulator_outcome", "simulator_latent"):
        plans = steps[name] / per_plan
        # one plan per 5 blocks: 2 per episode, fewer where the episode... never fewer (no early end): exactly 8
        assert plans == 2 * len(pairs), (name, plans)


def test_true_cost_search_solves_the_reachable_pairs(setup, decomposition):
    """The goal row is 25 data steps after the start and the episode has 50 raw steps: every pair is
    reachable. CEM on the env's own distance (24 x 3 candidates per plan) solves each of the 4, and at
    least as many as the latent rollout (the same search on an untrained smoke model)."""
    _, pairs, _ = setup
    success = decomposition["success"]
    outcome, solved_at_start = start_outcomes("tworoom", pairs.start_state, pairs.goal_full_state)
    assert int(success["simulator_outcome"].sum()) == 4, (outcome, decomposition["min_outcome"])
    assert int(success["simulator_outcome"].sum()) >= int(success["latent"].sum())
    # and goes deep inside the 16 px boundary of each (measured: 0.01 - 0.17 of it), also on the two
    # pairs that start just outside it (outcomes 1.17 and 1.02)
    assert bool((decomposition["min_outcome"]["simulator_outcome"] < 0.5).all())
    assert not solved_at_start.all()


def test_deterministic_under_the_seed(setup, decomposition):
    model, pairs, kw = setup
    again = planning_decomposition(model, pairs, **kw, planners=["simulator_latent", "simulator_outcome"])
    for name in ("simulator_outcome", "simulator_latent"):
        assert torch.equal(again["results"][name]["raw_actions"], decomposition["results"][name]["raw_actions"])
        assert torch.equal(again["success"][name], decomposition["success"][name])


def test_refusals(setup):
    model, pairs, kw = setup
    with pytest.raises(ValueError, match="planners"):
        planning_decomposition(model, pairs, **kw, planners=["oracle"])
    with pytest.raises(TypeError, match="CEMBudget"):
        planning_decomposition(model, pairs, **{**kw, "cem": {"num_candidates": 4}})


def _far_pairs():
    """Two TwoRoom pairs with the goal 50 and 72 px from the start in the same room (the success boundary is
    16 px; 5 px per raw step at full action, 25 raw steps per plan): reachable, not solved by standing still."""
    import gymnasium as gym

    from aniso_rl.envs.factory import resolve_env_id
    from aniso_rl.eval import EvalPairs

    start = torch.tensor([[30.0, 150.0, 0.0, 0.0], [150.0, 100.0, 0.0, 0.0]], dtype=torch.float64)
    goal = torch.tensor([[80.0, 150.0, 0.0, 0.0], [190.0, 160.0, 0.0, 0.0]], dtype=torch.float64)
    env = gym.make(resolve_env_id("tworoom"), resolution=32).unwrapped
    frames = lambda states: torch.stack([torch.from_numpy(env.set_state(s.numpy())["pixels"]) for s in states])
    pairs = EvalPairs(start_rows=torch.tensor([0, 100]), goal_rows=torch.tensor([25, 125]), start_state=start,
                      goal_full_state=goal, goal_pixels=frames(goal), start_pixels=frames(start),
                      episodes=torch.tensor([0, 1]))
    env.close()
    return pairs


def test_true_cost_search_solves_far_pairs(setup):
    model, _, kw = setup
    pairs = _far_pairs()
    outcome, solved = start_outcomes("tworoom", pairs.start_state, pairs.goal_full_state)
    assert outcome.tolist() == pytest.approx([50 / 16, 72.11102550927978 / 16]) and not solved.any()
    # 24 x 3 candidates per plan leave the 72 px pair at 1.64 (26 px); 64 x 5 solve both
    cem = CEMBudget(num_candidates=64, top_k=8, optim_steps=5, planning_horizon=5, replan_every=5)
    out = planning_decomposition(model, pairs, **{**kw, "cem": cem}, planners=["simulator_outcome"])
    assert out["success"]["simulator_outcome"].tolist() == [True, True]


def test_the_env_distance_search_does_not_use_the_model(setup, decomposition):
    """(i) scores candidates with the simulator's own goal distance: another model (untrained, other weights)
    plans exactly the same actions, so one (i) run serves both kappas."""
    from aniso_rl.modules import LeWorldModel

    model, pairs, kw = setup
    torch.manual_seed(123)
    other = LeWorldModel(model.config).eval()
    assert not torch.equal(next(other.parameters()), next(model.parameters()))
    again = planning_decomposition(other, pairs, **kw, planners=["simulator_outcome"])
    assert torch.equal(again["results"]["simulator_outcome"]["raw_actions"],
                       decomposition["results"]["simulator_outcome"]["raw_actions"])


def test_pairs_subset(setup):
    _, pairs, _ = setup
    sub = pairs.subset(torch.tensor([2, 0]))
    assert torch.equal(sub.start_rows, pairs.start_rows[[2, 0]]) and torch.equal(sub.goal_pixels, pairs.goal_pixels[[2, 0]])
    assert len(sub) == 2
    with pytest.raises(IndexError, match="pair positions"):
        pairs.subset(torch.tensor([4]))
