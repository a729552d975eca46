"""The latent-cost ordering protocol (paper App. "Latent-cost ordering diagnostic")."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from aniso_rl.eval import (
    MIN_CANDIDATES,
    Candidate,
    action_blocks,
    build_case,
    build_cases,
    candidate_from_rollout,
    compare_checkpoints,
    encoded_costs,
    execute_candidate,
    ordering_accuracies,
    paired_bootstrap_gap,
    pairwise_ordering_accuracy,
    predicted_costs,
)
from aniso_rl.modules import LatentWorldModel

from ._synthetic import LinearWorldModel, PointEnv, position_pixels


def brute_force_accuracy(costs, outcomes):
    """The definition, pair by pair (the reference for the vectorised version)."""
    score, pairs = 0.0, 0
    for i, j in itertools.combinations(range(len(costs)), 2):
        if outcomes[i] == outcomes[j]:
            continue
        pairs += 1
        if costs[i] == costs[j]:
            score += 0.5
        elif (costs[i] < costs[j]) == (outcomes[i] < outcomes[j]):
            score += 1.0
    return score / pairs if pairs else math.nan


# ---- the accuracy --------------------------------------------------------------------------------------
def test_cost_equal_to_outcome_is_exactly_one_and_its_negation_zero():
    rng = np.random.default_rng(0)
    o = rng.normal(size=200)
    assert pairwise_ordering_accuracy(o, o) == 1.0
    assert pairwise_ordering_accuracy(np.exp(o), o) == 1.0  # any increasing map
    assert pairwise_ordering_accuracy(-o, o) == 0.0


def test_constant_cost_is_exactly_one_half():
    o = np.random.default_rng(1).normal(size=57)
    assert pairwise_ordering_accuracy(np.full(57, 3.0), o) == 0.5


def test_random_cost_is_one_half_within_kendall_tolerance():
    # Under independence, acc = (1 + tau) / 2 with Var(tau) = 2 (2n + 5) / (9 n (n - 1)) (Kendall);
    # the mean over C cases has sd 0.5 sqrt(Var / C): n = 40, C = 200 -> sd = 0.0039. Allow 5 sd.
    rng = np.random.default_rng(2)
    n, cases = 40, 200
    accs = [pairwise_ordering_accuracy(rng.normal(size=n), rng.normal(size=n)) for _ in range(cases)]
    sd = 0.5 * math.sqrt(2 * (2 * n + 5) / (9 * n * (n - 1)) / cases)
    assert abs(np.mean(accs) - 0.5) < 5 * sd
    assert np.std(accs) > 0.02  # but each case is not 0.5: the cost really is random


def test_equal_outcome_pairs_are_excluded():
    # Pair (0, 1) has equal outcomes: if it counted, the discordant costs would give 2/3.
    assert pairwise_ordering_accuracy(np.array([1.0, 0.0, 2.0]), np.array([0.0, 0.0, 1.0])) == 1.0


def test_equal_costs_count_one_half():
    # pairs: (0,1) cost tie -> 1/2, (0,2) and (1,2) agree -> (0.5 + 2) / 3
    assert pairwise_ordering_accuracy(np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 2.0])) == pytest.approx(2.5 / 3)


def test_no_pair_with_different_outcomes_gives_nan():
    assert math.isnan(pairwise_ordering_accuracy(np.arange(5.0), np.ones(5)))


@pytest.mark.parametrize("block_size", [1, 7, 1024])
def test_vectorised_matches_the_pairwise_definition_with_ties(block_size):
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(2, 40))
        costs = rng.integers(0, 5, size=n).astype(float)  # many ties in both
        outcomes = rng.integers(0, 4, size=n).astype(float)
        got = pairwise_ordering_accuracy(costs, outcomes, block_size=block_size)
        want = brute_force_accuracy(costs, outcomes)
        assert (math.isnan(got) and math.isnan(want)) or got == pytest.approx(want, abs=1e-12)


def test_tolerances_widen_ties():
    o = np.array([0.0, 1e-9, 1.0])
    c = np.array([5.0, 0.0, 6.0])
    assert pairwise_ordering_accuracy(c, o) == pytest.approx(2 / 3)  # (0,1) discordant
    assert pairwise_ordering_accuracy(c, o, outcome_atol=1e-6) == 1.0  # (0,1) excluded
    assert pairwise_ordering_accuracy(np.array([0.0, 1e-9, 1.0]), np.arange(3.0), cost_atol=1e-6) == pytest.approx(2.5 / 3)


def test_big_case_is_fast_and_exact():
    o = np.random.default_rng(4).normal(size=4000)
    assert pairwise_ordering_accuracy(o, o, block_size=512) == 1.0


def test_bad_input():
    with pytest.raises(ValueError):
        pairwise_ordering_accuracy(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError):
        pairwise_ordering_accuracy(np.array([0.0, np.nan]), np.array([0.0, 1.0]))


def test_accuracy_is_averaged_over_cases_not_pairs():
    small, _ = build_case("a", None, None, [Candidate(np.zeros((1, 2)), float(i), "d") for i in range(8)])
    big, _ = build_case("b", None, None, [Candidate(np.zeros((1, 2)), float(i), "d") for i in range(100)])
    accs = ordering_accuracies([small, big], lambda case: case.outcomes if case.case_id == "a" else -case.outcomes)
    assert accs.tolist() == [1.0, 0.0]
    assert accs.mean() == 0.5  # pair-weighted it would be 28 / (28 + 4950)


# ---- building cases -------------------------------------------------------------------------------------
def _cands(outcomes, source="dataset", horizon=4):
    return [Candidate(np.zeros((horizon, 2)), float(o), source) for o in outcomes]


def test_cases_with_fewer_than_eight_candidates_are_discarded():
    case, why = build_case(0, None, None, _cands(range(MIN_CANDIDATES - 1)))
    assert case is None and why == "too_few_candidates"
    case, why = build_case(0, None, None, _cands(range(MIN_CANDIDATES)))
    assert why == "ok" and case.num_candidates == 8


def test_cases_with_a_single_outcome_are_discarded():
    case, why = build_case(0, None, None, _cands([0.7] * 12))
    assert case is None and why == "single_outcome"


def test_sequences_of_the_compared_checkpoints_are_excluded_before_counting():
    cands = _cands(range(6)) + _cands([0.1, 0.2], "eval/lewm") + _cands([0.3, 0.4], "eval/aniso") + _cands([9], "eval/other")
    case, why = build_case(0, None, None, cands, exclude_sources={"eval/lewm", "eval/aniso"})
    assert case is None and why == "too_few_candidates"  # 7 remain
    case, why = build_case(0, None, None, cands + _cands([5.5]), exclude_sources={"eval/lewm", "eval/aniso"})
    assert why == "ok"
    assert set(case.sources) == {"dataset", "eval/other"}
    assert case.num_candidates == 8
    # exclusion can leave a single outcome
    only = _cands([1.0] * 8) + _cands([0.0], "eval/lewm")
    assert build_case(0, None, None, only, exclude_sources=["eval/lewm"])[1] == "single_outcome"


def test_build_cases_counts_and_mixed_horizons_are_rejected():
    pairs = [
        {"case_id": 0, "candidates": _cands(range(10))},
        {"case_id": 1, "candidates": _cands(range(3))},
        {"case_id": 2, "candidates": _cands([2.0] * 9)},
    ]
    cases, counts = build_cases(pairs)
    assert [c.case_id for c in cases] == ["0"]
    assert counts == {"ok": 1, "too_few_candidates": 1, "single_outcome": 1}
    with pytest.raises(ValueError, match="horizons"):
        build_case(0, None, None, _cands(range(8)) + _cands([9], horizon=5))


def test_rollout_candidate_is_read_at_the_horizon_not_at_its_best():
    outcomes = np.array([3.0, 0.5, 2.0, 2.5, 4.0])
    pixels = np.arange(5)[:, None, None, None] * np.ones((5, 2, 2, 3), dtype=np.uint8)
    c = candidate_from_rollout(np.arange(10.0).reshape(5, 2), outcomes, horizon=3, source="eval/x", next_pixels=pixels)
    assert c.outcome == 2.0  # after 3 steps, although 0.5 was reached at step 2
    assert c.actions.tolist() == [[0, 1], [2, 3], [4, 5]]
    assert int(c.reached_pixels[0, 0, 0]) == 2
    assert candidate_from_rollout(np.zeros((2, 2)), np.zeros(2), horizon=3, source="eval/x") is None


def test_execute_candidate_replays_from_the_start_state_and_ignores_termination():
    env = PointEnv()
    actions = np.array([[0.5, 0.0], [0.5, 0.0], [0.5, 0.0], [0.5, 0.0], [9.0, 9.0]])
    # reaches the goal (success, terminated) at step 2, then walks past it; read at H = 4
    c = execute_candidate(env, np.zeros(2), np.array([1.0, 0.0]), actions, horizon=4, source="dataset")
    assert c.outcome == pytest.approx(1.0 / 0.5)
    assert c.actions.shape == (4, 2)
    np.testing.assert_allclose(c.reached_pixels[:2, 0, 0], [2.0, 0.0])


# ---- latent costs on synthetic models ----------------------------------------------------------------------
def _point_case(rng, n=16, horizon=6, frameskip=1, source="dataset"):
    """A case of the point env: outcome = ||p_H - g|| / threshold, reached pixels encode p_H."""
    env = PointEnv()
    start, goal = rng.normal(size=2), rng.normal(size=2) * 2
    cands = [execute_candidate(env, start, goal, rng.normal(size=(horizon, 2)) * 0.5, horizon=horizon, source=source)
             for _ in range(n)]
    case, why = build_case(str(rng.integers(1 << 30)), position_pixels(start), position_pixels(goal), cands)
    assert why == "ok"
    return case


def test_isotropic_model_orders_point_outcomes_perfectly_under_both_costs():
    rng = np.random.default_rng(5)
    model = LinearWorldModel(2.0 * torch.eye(2))
    assert isinstance(model, LatentWorldModel)  # the ranking reads only the protocol's encode / rollout
    case = _point_case(rng)
    assert pairwise_ordering_accuracy(encoded_costs(model, case), case.outcomes) == 1.0
    assert pairwise_ordering_accuracy(predicted_costs(model, case), case.outcomes) == 1.0
    # exact integration: J_pred equals J_enc, up to float32 rounding of two paths (6 summed steps vs encoded
    # pixels; |z - z_g|^2 amplifies it where a candidate ends near the goal): measured <= 1.7e-6 over 300 cases
    np.testing.assert_allclose(predicted_costs(model, case), encoded_costs(model, case), rtol=1e-5)


def test_compare_checkpoints_gap_and_identical_candidate_sets():
    rng = np.random.default_rng(6)
    cases = [_point_case(rng, n=int(rng.integers(8, 30))) for _ in range(12)]
    good = LinearWorldModel(torch.eye(2))
    bad = LinearWorldModel(torch.diag(torch.tensor([1.0, 0.02])))  # nearly ignores y
    res = compare_checkpoints(cases, {"LeWM": bad, "AnisoWM": good}, env="point")
    assert res.names == ("LeWM", "AnisoWM")
    assert res.mean("enc", "AnisoWM") == 1.0 and res.mean("pred", "AnisoWM") == 1.0
    assert res.mean("enc", "LeWM") < 0.95
    assert res.gap("enc") == pytest.approx(1.0 - res.mean("enc", "LeWM"))
    row = res.row()
    assert row["cases"] == 12 and row["pred"]["gap"] > 0.05
    # both models scored the same cases, in the same order
    assert res.case_ids == [c.case_id for c in cases]
    assert all(len(v) == 12 for d in res.accuracy.values() for v in d.values())


def test_compare_refuses_cases_holding_the_compared_checkpoints_sequences():
    rng = np.random.default_rng(7)
    case = _point_case(rng, source="eval/lewm-seed0")
    m = LinearWorldModel(torch.eye(2))
    with pytest.raises(ValueError, match="generated by a compared checkpoint"):
        compare_checkpoints([case], {"LeWM": m, "AnisoWM": m}, env="p", generated_sources=["eval/lewm-seed0"])
    with pytest.raises(ValueError, match="exactly two"):
        compare_checkpoints([case], {"LeWM": m}, env="p")


def test_action_transform_blocks_and_zscores_before_the_rollout():
    rng = np.random.default_rng(8)
    case = _point_case(rng, horizon=10)
    mean, std = np.array([0.1, -0.2]), np.array([2.0, 0.5])
    # store the candidates z-scored inverse so the transform recovers the true moves
    raw = case.actions.copy()
    case.actions = raw * std + mean
    model = LinearWorldModel(torch.eye(2), frameskip=5)
    costs = predicted_costs(model, case, action_transform=lambda u: action_blocks(u, 5, mean, std))
    # + the float32 z-score round trip of 10 raw steps: measured <= 1 % of this tolerance over 300 cases
    np.testing.assert_allclose(costs, encoded_costs(model, case), rtol=1e-4, atol=1e-5)
    blocks = action_blocks(np.arange(20.0).reshape(10, 2), 5, mean=[1.0, 0.0], std=[1.0, 2.0])
    assert blocks.shape == (2, 10)
    assert blocks[0, :4].tolist() == [-1.0, 0.5, 1.0, 1.5]
    with pytest.raises(ValueError):
        action_blocks(np.zeros((7, 2)), 5)


def test_predicted_costs_on_the_real_world_model_match_a_manual_rollout_in_chunks():
    from aniso_rl.modules import LeWorldModel, world_model_config

    model = LeWorldModel(world_model_config("smoke"))
    model.train()
    cfg = model.config
    rng = np.random.default_rng(9)
    n, hb = 7, 3
    px = lambda *s: rng.integers(0, 256, size=(*s, cfg.image_size, cfg.image_size, 3), dtype=np.uint8)
    cands = [Candidate(rng.normal(size=(hb, cfg.action_dim)).astype(np.float32), float(i), "dataset", px())
             for i in range(n)]
    case, _ = build_case(0, px(), px(), cands, min_candidates=2)
    chunked = predicted_costs(model, case, batch_size=3)
    whole = predicted_costs(model, case, batch_size=100)
    assert model.training  # the caller's mode is restored
    from aniso_rl.envs.pixels import to_model_pixels

    model.eval()
    with torch.no_grad():
        z0 = model.encode(to_model_pixels(torch.as_tensor(case.start_pixels))[None])[None]
        zg = model.encode(to_model_pixels(torch.as_tensor(case.goal_pixels))[None])
        pred = model.rollout(z0, torch.as_tensor(case.actions)[None])[0, :, -1]
        want = (pred - zg).pow(2).sum(-1).double().numpy()
        z_reached = model.encode(to_model_pixels(torch.as_tensor(case.reached_pixels)))
        want_enc = (z_reached - zg).pow(2).sum(-1).double().numpy()
    # float32, other batch sizes (other kernels): measured <= 1.2e-7 (chunks), 6e-8 (manual rollout),
    # 3e-7 (encoded) relative, over 8 models x 1 and 2 threads
    np.testing.assert_allclose(chunked, whole, rtol=1e-5)
    np.testing.assert_allclose(whole, want, rtol=1e-4)
    np.testing.assert_allclose(encoded_costs(model, case, batch_size=2), want_enc, rtol=1e-4)


def test_encoded_costs_need_reached_pixels():
    case, _ = build_case(0, None, None, _cands(range(8)))
    with pytest.raises(ValueError, match="reached_pixels"):
        encoded_costs(LinearWorldModel(torch.eye(2)), case)


def test_paired_bootstrap_gap_brackets_the_mean_difference():
    rng = np.random.default_rng(10)
    a = rng.uniform(0.4, 0.7, size=40)
    b = a + 0.05 + rng.normal(scale=0.02, size=40)
    lo, hi = paired_bootstrap_gap(a, b, num_samples=4000)
    assert lo < (b - a).mean() < hi
    assert 0.03 < lo and hi < 0.07  # gap 0.05 +- SE 0.0032: both bounds ~6 SE away


def test_paired_bootstrap_gap_is_scipys_paired_percentile_bootstrap():
    import scipy.stats

    rng = np.random.default_rng(3)
    a, b = rng.uniform(size=25), rng.uniform(size=25)
    ref = scipy.stats.bootstrap((a, b), lambda x, y, axis: np.mean(y - x, axis=axis), paired=True, vectorized=True,
                                n_resamples=2000, method="percentile", rng=np.random.default_rng(7))
    assert paired_bootstrap_gap(a, b, num_samples=2000, seed=7) == tuple(map(float, ref.confidence_interval))
    with pytest.raises(ValueError, match="equal-length"):
        paired_bootstrap_gap(a, b[:-1])
    with pytest.raises(ValueError, match="confidence"):
        paired_bootstrap_gap(a, b, confidence=95)


def test_clustered_gap_counts_one_pairs_cases_of_several_seeds_once():
    """Three seeds that score the same 40 pairs identically carry one seed's information: drawing case ids (each
    with its cases of every seed) gives the one-seed interval, where resampling the 120 cases one by one would
    narrow it by sqrt(3)."""
    rng = np.random.default_rng(4)
    a = rng.uniform(0.4, 0.7, size=40)
    b = a + rng.normal(0.02, 0.05, size=40)
    ids = np.arange(40).astype(str)
    one = paired_bootstrap_gap(a, b, num_samples=4000, clusters=ids)
    three = paired_bootstrap_gap(np.tile(a, 3), np.tile(b, 3), num_samples=4000, clusters=np.tile(ids, 3))
    assert three == pytest.approx(one, abs=1e-12)
    lo, hi = paired_bootstrap_gap(np.tile(a, 3), np.tile(b, 3), num_samples=4000)
    assert (hi - lo) / (one[1] - one[0]) == pytest.approx(3 ** -0.5, abs=0.1)
    assert one[0] < (b - a).mean() < one[1]
    with pytest.raises(ValueError, match="one cluster label per case"):
        paired_bootstrap_gap(a, b, clusters=ids[:-1])


def test_ordering_gaps_pool_the_seeds_over_case_ids():
    from aniso_rl.eval.report import ordering_gaps

    rng = np.random.default_rng(5)
    a, b = rng.uniform(0.4, 0.7, size=30), rng.uniform(0.45, 0.75, size=30)
    comparison = {"names": ["LeWM", "AnisoWM"], "case_ids": [str(i) for i in range(30)],
                  "accuracy": {"enc": {"LeWM": a.tolist(), "AnisoWM": b.tolist()}}}
    one, three = ordering_gaps([comparison]), ordering_gaps([comparison] * 3)
    assert (one["cases"], three["cases"], three["seeds"]) == (30, 90, 3)
    assert three["enc"]["gap"] == pytest.approx(one["enc"]["gap"])
    assert three["enc"]["gap_ci"] == pytest.approx(one["enc"]["gap_ci"], abs=1e-12)
