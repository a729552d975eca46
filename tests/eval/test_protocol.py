"""The LeWM evaluation protocol: pairs from dataset rows (+25 steps, same episode), budget, "ever" success."""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from aniso_rl.data import collect_dataset
from aniso_rl.data.replay import split_episodes
from aniso_rl.eval import (EvalPairs, evaluate_planning, goal_states_for_pairs, sample_eval_pairs, start_outcomes,
                           wilson_interval)


@pytest.fixture(scope="module")
def tworoom_dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "tworoom"
    return collect_dataset("tworoom", path, episodes=12, resolution=32, workers=1, seed=0, progress=False,
                           backend="gymnasium")


def test_pairs_are_25_steps_apart_in_the_same_held_out_episode(tworoom_dataset):
    ds = tworoom_dataset
    pairs = sample_eval_pairs(ds, num_pairs=10, goal_offset=25, seed=3, split="val", val_fraction=0.25)
    assert len(pairs) == 10
    assert torch.equal(pairs.goal_rows - pairs.start_rows, torch.full((10,), 25))
    assert torch.equal(ds.rows["episode"][pairs.goal_rows], ds.rows["episode"][pairs.start_rows])
    assert torch.equal(ds.rows["step"][pairs.goal_rows] - ds.rows["step"][pairs.start_rows], torch.full((10,), 25))
    # The goal image is the recorded frame, the goal state its row's state.
    assert torch.equal(pairs.goal_pixels, ds.pixels[:][pairs.goal_rows])
    assert torch.equal(pairs.goal_full_state, ds.rows["state"][pairs.goal_rows])
    _, val = split_episodes(ds.episode_bounds()[0], 0.25, 0)
    assert bool(torch.isin(pairs.episodes, val).all())
    # Seeded: same seed, same pairs; LeWM's behaviour (training episodes) on request.
    again = sample_eval_pairs(ds, num_pairs=10, goal_offset=25, seed=3, split="val", val_fraction=0.25)
    assert torch.equal(again.start_rows, pairs.start_rows)
    train_pairs = sample_eval_pairs(ds, num_pairs=10, seed=3, split="train", val_fraction=0.25)
    assert not bool(torch.isin(train_pairs.episodes, val).any())


def test_goal_state_comes_from_the_goal_row(tworoom_dataset):
    pairs = sample_eval_pairs(tworoom_dataset, num_pairs=4, seed=0, split="all")
    goals = goal_states_for_pairs("tworoom", pairs)
    assert torch.allclose(goals, pairs.goal_full_state[:, :2].double())  # TwoRoom: the agent position


def test_start_outcomes_flag_pairs_the_success_test_already_accepts():
    import gymnasium as gym

    import aniso_envs  # noqa: F401

    # Cube: a goal row whose block rests 3 cm from the start's (inside 0.04 m) and one 5 cm away (outside),
    # whatever the hand does in between (position-only success).
    env = gym.make("aniso_envs/Cube-v0", resolution=16).unwrapped
    env.reset(seed=0)
    start = env.get_state()
    adr = env._cube_qposadr
    near, far, hand_moved = start.copy(), start.copy(), start.copy()
    near[adr] += 0.03
    far[adr + 1] += 0.05
    hand_moved[0] += 0.05
    env.close()
    outcome, solved = start_outcomes("cube", np.stack([start] * 3), np.stack([near, far, hand_moved]))
    np.testing.assert_allclose(outcome, [0.75, 1.25, 0.0], atol=1e-9)
    assert solved.tolist() == [True, False, True]
    with pytest.raises(ValueError, match=r"\[P, S\]"):
        start_outcomes("cube", start[None], np.stack([start, start]))


def test_wilson_interval_known_values():
    assert wilson_interval(0, 50)[0] == pytest.approx(0.0, abs=1e-12)  # cancellation of O(0.04) terms: ~1e-17
    lo, hi = wilson_interval(25, 50)
    assert lo == pytest.approx(0.3664, abs=1e-4) and hi == pytest.approx(0.6336, abs=1e-4)  # 4-decimal references
    with pytest.raises(ValueError):
        wilson_interval(51, 50)


class _PushRight(TensorDictModuleBase):
    """Always the raw action (+1, 0): crosses a goal 40 px to the right, then leaves it."""

    in_keys, out_keys = [], ["action"]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set("action", torch.tensor([1.0, 0.0]).repeat(5).expand(*td.batch_size, 10).clone())
        return td


def test_budget_is_respected_and_success_is_ever():
    start = torch.tensor([[40.0, 150.0, 80.0, 150.0], [40.0, 60.0, 80.0, 60.0]], dtype=torch.float64)
    pixels = torch.zeros(2, 32, 32, 3, dtype=torch.uint8)
    pairs = EvalPairs(start_rows=torch.tensor([0, 100]), goal_rows=torch.tensor([25, 125]), start_state=start,
                      goal_full_state=start.clone(), goal_pixels=pixels, start_pixels=pixels,
                      episodes=torch.tensor([0, 1]))
    # Goal = the agent at (80, y), 40 px to the right of the start: the goal row's agent position.
    pairs.goal_full_state[:, 0] = 80.0
    res = evaluate_planning(_PushRight(), pairs, env_name="tworoom", resolution=32, image_size=32,
                            action_mean=torch.zeros(2), action_std=torch.ones(2), budget=50, num_envs=2,
                            parallel=False)
    assert res["raw_actions"].shape == (2, 50, 2) and res["outcomes"].shape == (2, 50)
    assert res["frames"].shape == (2, 51, 32, 32, 3)
    assert bool(res["success"].all())
    # |40 + 5k - 80| < 16 first at k = 5 raw steps.
    assert res["first_success_step"].tolist() == [5, 5]
    # Pair 0 (y = 150, no door): the wall stops the agent at x = 99.5, 19.5 px from the goal at the
    # end, yet it counts as a success because the test held at some step.
    assert float(res["final_outcome"][0]) == pytest.approx(19.5 / 16, rel=1e-6)  # sums of 5 px steps: exact
    # Pair 1 (y = 60, the door): the agent passes through and ends far away, 50 steps x 5 px.
    assert float(res["final_outcome"][1]) == pytest.approx((min(40 + 250, 203) - 80) / 16, rel=1e-6)


# ---- pairs are drawn without replacement ------------------------------------------------------------------
def _short_episodes_dataset(tmp_path):
    from tests.data.helpers import write_dataset

    # episodes of 30 and 28 rows: 30 - 25 + 28 - 25 = 8 start rows with 25 more steps; one of 20 rows has none
    return write_dataset(tmp_path / "ds", [[30, 20, 28]])


def test_pairs_are_distinct_and_a_split_with_too_few_candidates_is_refused(tmp_path):
    ds = _short_episodes_dataset(tmp_path)
    every = sample_eval_pairs(ds, num_pairs=8, goal_offset=25, seed=0, split="all")
    assert every.start_rows.tolist() == [0, 1, 2, 3, 4, 50, 51, 52]  # all 8 candidates, once each
    with pytest.raises(ValueError, match=r"split 'all' \(val_fraction=0.05, split_seed=0\) has 8 candidate start "
                                         r"rows \(rows with 25 more steps, in 2 episodes\), fewer than num_pairs=9: "
                                         r"pairs are drawn without replacement; ask for at most 8"):
        sample_eval_pairs(ds, num_pairs=9, goal_offset=25, seed=0, split="all")
    # With enough candidates the draw is the seeded permutation's first num_pairs (unchanged).
    some = sample_eval_pairs(ds, num_pairs=5, goal_offset=25, seed=3, split="all")
    candidates = torch.tensor([0, 1, 2, 3, 4, 50, 51, 52])
    expected = candidates[torch.randperm(8, generator=torch.Generator().manual_seed(3))[:5]].sort().values
    assert torch.equal(some.start_rows, expected) and some.start_rows.unique().numel() == 5
