"""LatentCEMPlanner: MPC planner contract, determinism, convergence, batching, replan_every, is_init."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from aniso_rl.planners import LatentCEMPlanner, LatentWorldModelEnv
from aniso_rl.planners.costs import CumulativeGoalCost, TerminalGoalCost


def _planner(model, horizon=3, action_spec=None, **kwargs):
    env = LatentWorldModelEnv(model, planning_horizon=horizon, action_spec=action_spec)
    budget = dict(planning_horizon=horizon, optim_steps=30, num_candidates=300, top_k=30, seed=0)
    budget.update(kwargs)
    return LatentCEMPlanner(env, **budget)


def _latent_td(z0, goal, extra=None):
    return TensorDict({"embedding": z0, ("goal", "embedding"): goal, **(extra or {})}, batch_size=z0.shape[:1])


def test_action_inside_the_spec_and_other_keys_untouched(smoke_model, smoke_cem):
    spec = Bounded(-0.3, 0.3, shape=(10,))
    planner = LatentCEMPlanner.from_world_model(smoke_model, action_spec=spec, **smoke_cem, seed=0)
    td = TensorDict({"pixels": torch.randn(3, 3, 32, 32), ("goal", "pixels"): torch.randn(3, 3, 32, 32),
                     "observation": torch.randn(3, 4), ("other", "x"): torch.arange(3)}, [3])
    before = td.clone()
    out = planner(td)
    assert out["action"].shape == (3, 10)
    assert spec.is_in(out["action"])
    # Clamped candidates: the whole plan stays in the box too (unclamped N(0, 1) samples would not).
    assert out["planner", "mean"].abs().max() <= 0.3 + 1e-6  # mean of clamped float32 values: <= 0.3 + 1 ulp
    written = {"action", ("planner", "mean"), ("planner", "std"), ("planner", "remaining"), ("planner", "cost")}
    assert set(out.keys(True, True)) == set(before.keys(True, True)) | written
    for key in before.keys(True, True):
        assert torch.equal(out[key], before[key]), key
    assert not out["action"].is_inference() and not out["action"].requires_grad


def test_deterministic_with_a_seed_and_global_rng_untouched(smoke_model, smoke_cem):
    td = TensorDict({"pixels": torch.randn(2, 3, 32, 32), ("goal", "pixels"): torch.randn(2, 3, 32, 32)}, [2])
    rng = torch.get_rng_state()
    a = LatentCEMPlanner.from_world_model(smoke_model, **smoke_cem, seed=3)(td.clone())
    b = LatentCEMPlanner.from_world_model(smoke_model, **smoke_cem, seed=3)(td.clone())
    c = LatentCEMPlanner.from_world_model(smoke_model, **smoke_cem, seed=4)(td.clone())
    assert torch.equal(torch.get_rng_state(), rng)
    assert torch.equal(a["planner", "mean"], b["planner", "mean"])
    assert not torch.allclose(a["planner", "mean"], c["planner", "mean"])


def test_a_train_mode_model_plans_in_eval_mode_and_keeps_each_modules_mode(smoke_model, smoke_cem):
    td = TensorDict({"pixels": torch.randn(1, 3, 32, 32), ("goal", "pixels"): torch.randn(1, 3, 32, 32)}, [1])
    expected = LatentCEMPlanner.from_world_model(smoke_model, **smoke_cem, seed=0)(td.clone())
    smoke_model.train()  # one env: a train-mode BatchNorm would raise on its single latent
    smoke_model.encoder.eval()  # a mixed tree comes back as it was (model.train() made every module train)
    out = LatentCEMPlanner.from_world_model(smoke_model, **smoke_cem, seed=0)(td.clone())
    assert torch.equal(out["planner", "mean"], expected["planner", "mean"])
    assert smoke_model.training and smoke_model.predictor.training and not smoke_model.encoder.training


def test_converges_to_the_optimum_of_a_quadratic_cost(linear_model):
    z0, goal, best = linear_model.problem(batch=2)
    planner = _planner(linear_model)
    mean, std, cost = planner.plan(z0, goal)
    start_cost = TerminalGoalCost()(linear_model.rollout(z0[:, None], torch.zeros(2, 1, 3, 2)), goal)
    # CEM has no stopping rule (30 iterations): over planner seeds 0-19 x 1 and 2 threads it ends at
    # |mean - best| <= 5.4e-7, cost <= 2.5e-14 x start, std <= 9.2e-8 (float32 resolution), far inside
    assert torch.allclose(mean, best, atol=1e-3), (mean - best).abs().max()
    assert (cost < 1e-5 * start_cost[:, 0]).all()
    assert std.max() < 1e-2  # the distribution collapsed on the optimum


def test_one_rollout_call_per_iteration_for_all_envs(linear_model):
    z0, goal, best = linear_model.problem(batch=3)
    planner = _planner(linear_model, optim_steps=25, num_candidates=200, top_k=20)
    out = planner(_latent_td(z0, goal))
    assert linear_model.rollout_calls == [(3, 200, 3, 2)] * 25
    # Each env reached its own optimum (the batch is not mixed up).
    assert torch.allclose(out["planner", "mean"], best, atol=1e-2)  # seeds 0-19: <= 3.3e-7
    assert torch.allclose(out["action"], best[:, 0], atol=1e-2)


def test_current_mean_is_kept_as_a_candidate(linear_model):
    z0, _, _ = linear_model.problem(batch=2)
    # Goal = where the zero plan (the initial mean) leads: only candidate 0 has cost exactly 0.
    goal = linear_model.rollout(z0[:, None], torch.zeros(2, 3, 2))[:, -1]
    kept = _planner(linear_model, optim_steps=1).plan(z0, goal)[2]
    dropped = _planner(linear_model, optim_steps=1, keep_mean=False).plan(z0, goal)[2]
    # candidate 0 (the zero plan) re-runs the goal's own rollout in another batch shape: float32 rounding of
    # 3 steps x 12 products of |z| ~ 2 is <= 9e-6 per coordinate, <= 5e-10 squared and summed over 6
    # (measured 0): 1e-8, still 1e5 below the dropped-mean cost (>= 0.12 over seeds 0-19)
    assert torch.all(kept < 1e-8)
    assert torch.all(dropped > 1e-3)


def test_replan_every_executes_blocks_in_order_then_replans(linear_model, monkeypatch):
    z0, goal, _ = linear_model.problem(batch=2)
    planner = _planner(linear_model, horizon=3, replan_every=2)
    inits = []
    plan = planner.plan
    monkeypatch.setattr(planner, "plan", lambda *a, **k: (inits.append(k.get("init_mean")), plan(*a, **k))[1])
    td = planner(_latent_td(z0, goal))
    mean = td["planner", "mean"].clone()
    assert torch.equal(td["action"], mean[:, 0]) and td["planner", "remaining"].tolist() == [[1], [1]]
    calls = len(linear_model.rollout_calls)
    td = planner(td)  # second block of the same plan: no CEM at all
    assert len(linear_model.rollout_calls) == calls
    assert torch.equal(td["action"], mean[:, 1]) and td["planner", "remaining"].tolist() == [[0], [0]]
    td = planner(td)  # replan, warm-started from the unexecuted tail [block 2, 0, 0]
    assert len(linear_model.rollout_calls) == calls + 30
    expected = torch.cat([mean[:, 2:], torch.zeros(2, 2, 2)], dim=1)
    assert torch.equal(inits[0], torch.zeros(2, 3, 2)) and torch.equal(inits[1], expected)


def test_is_init_resets_the_warm_start(linear_model):
    z0, goal, _ = linear_model.problem(batch=2)
    fresh = _planner(linear_model, horizon=3)(_latent_td(z0, goal))
    garbage = {("planner", "mean"): torch.full((2, 3, 2), 100.0), ("planner", "std"): torch.full((2, 3, 2), 5.0),
               ("planner", "remaining"): torch.tensor([[2], [2]]), ("planner", "cost"): torch.zeros(2, 1),
               "is_init": torch.tensor([[True], [False]])}
    reset = _planner(linear_model, horizon=3)(_latent_td(z0, goal, garbage))
    # env 0 (is_init): the garbage warm start is dropped; it replans from mean 0 and reaches the optimum
    # a fresh planner reaches (a mean-100 warm start would not, with 30 iterations from std 1).
    # env 1: no reset, blocks left: it keeps executing its stored plan (block 1 of 3) without planning.
    assert torch.allclose(reset["planner", "mean"][0], fresh["planner", "mean"][0], atol=1e-3)  # measured 3.6e-7
    assert torch.equal(reset["action"][1], torch.full((2,), 100.0))
    assert reset["planner", "remaining"].tolist() == [[2], [1]]


def test_planning_is_stateless_and_never_calls_item(linear_model, monkeypatch):
    z0, goal, best = linear_model.problem(batch=2)
    planner = _planner(linear_model)

    def no_item(self):
        raise AssertionError("Tensor.item() called while planning")

    monkeypatch.setattr(torch.Tensor, "item", no_item)
    td = _latent_td(z0, goal)
    action = planner.planning(td)
    assert torch.allclose(action, best[:, 0], atol=1e-3)  # seeds 0-19: <= 4.8e-7
    assert set(td.keys(True, True)) == {"embedding", ("goal", "embedding")}


def test_cumulative_cost_is_swappable(linear_model):
    z0, goal, _ = linear_model.problem(batch=1)
    env = LatentWorldModelEnv(linear_model, CumulativeGoalCost(gamma=0.5), planning_horizon=3)
    mean, _, cost = LatentCEMPlanner(env, 3, 30, 300, 30).plan(z0, goal)
    pred = linear_model.rollout(z0[:, None], mean)
    expected = sum(0.5 ** (2 - t) * (pred[:, t] - goal).pow(2).sum(-1) for t in range(3))
    # the planner's cost of its mean recomputed in another batch shape: float32 rounding, measured <= 2.4e-7
    # at costs up to 1.9 (seeds 0-19) -> rel 1e-5 (~80 eps32)
    assert cost.item() == pytest.approx(expected.item(), rel=1e-5, abs=1e-6)
    # The optimum now trades intermediate distances against the terminal one: not the terminal optimum.
    assert (pred[:, -1] - goal).pow(2).sum() > 1e-4  # measured >= 0.26


def test_bad_arguments(linear_model):
    env = LatentWorldModelEnv(linear_model, planning_horizon=3)
    with pytest.raises(ValueError, match="top_k"):
        LatentCEMPlanner(env, 3, 5, num_candidates=10, top_k=11)
    with pytest.raises(ValueError, match="replan_every"):
        LatentCEMPlanner(env, 3, 5, 10, 3, replan_every=4)
    with pytest.raises(TypeError, match="LatentWorldModelEnv"):
        LatentCEMPlanner(linear_model, 3, 5, 10, 3)
    planner = LatentCEMPlanner(env, 3, 1, 10, 3)
    with pytest.raises(TypeError, match="ModelPixels"):
        planner(TensorDict({"pixels": torch.zeros(1, 4, 4, 3, dtype=torch.uint8),
                            ("goal", "embedding"): torch.zeros(1, 6)}, [1]))
