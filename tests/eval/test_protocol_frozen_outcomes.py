"""evaluate_planning gives every pair the outcome it had before the pair index was written at reset.

The expectations below were produced by the earlier implementation (f98aaf3: each episode's pair found by
``cdist`` between its first state + goal and every pair's) on the session's smoke dataset (TwoRoom, 12
episodes, 32 px, seed 3072), 5 pairs (seed 0, split "all"), with an untrained smoke world model (seed 0)
planning with CEM 16 / 4 / 2 iterations and with the seeded random policy, on 2 and 3 envs in one
``SerialEnv`` (5 pairs over 2 or 3 envs: uneven shares, so the envs cycle back to their first pair).
Integers and flags are compared exactly; floats to 1e-5 relative (float32 outcomes and sums of float32
actions: another CPU's rounding may differ in the last bits; a pair run with another pair's actions
differs at the first digit).
"""

import pytest
import torch

from aniso_rl.data import load_dataset
from aniso_rl.eval import (CEMConfig, EvaluationConfig, RandomBlockPolicy, evaluate_planning, make_planner,
                           sample_eval_pairs)
from aniso_rl.training import make_world_model

START_ROWS = [62, 705, 733, 847, 851]

FROZEN = {
    "cem": {
        "first_success_step": [1, 5, 1, 2, 10],
        "final_outcome": [3.184243679046631, 1.3499349355697632, 0.7072758078575134, 0.6034435629844666,
                          0.6037630438804626],
        "min_outcome": [0.8694624304771423, 0.8370305299758911, 0.05472319945693016, 0.08884964138269424,
                        0.11561908572912216],
        "action_sum": [-12.762759050354362, -9.258135445415974, 3.062557488679886, -3.2621939964592457,
                       -7.8633904731832445],
        "action_abs_sum": [53.37922670133412, 46.76433750987053, 50.93817878514528, 46.52126020565629,
                           49.87200487917289],
        "frames_sum": [35384780.0, 35374545.0, 35382978.0, 35386042.0, 35376760.0],
    },
    "random": {
        "first_success_step": [1, 35, 1, 14, 6],
        "final_outcome": [2.164799928665161, 0.7179179787635803, 2.961501121520996, 3.014695882797241,
                          2.734585762023926],
        "min_outcome": [0.47948184609413147, 0.5384054780006409, 0.08754964172840118, 0.7314609885215759,
                        0.9192203879356384],
        "action_sum": [-5.2106270380318165, -3.6412988556548953, 11.428588438779116, -1.0635972609743476,
                       -8.777466491330415],
        "action_abs_sum": [48.522413317114115, 52.116380295716226, 50.10851266607642, 52.203733504749835,
                           50.945263356436044],
        "frames_sum": [35375410.0, 35373601.0, 35383986.0, 35391218.0, 35384522.0],
    },
    "random3": {
        "first_success_step": [1, 2, 1, 1, 42],
        "final_outcome": [2.6353018283843994, 3.753546714782715, 0.5566392540931702, 2.9870188236236572,
                          1.8583629131317139],
        "min_outcome": [0.7377877235412598, 0.6668845415115356, 0.08218197524547577, 0.8745289444923401,
                        0.7522896528244019],
        "action_sum": [-7.662896049208939, -9.504106251522899, 6.474180565215647, 1.7201749868690968,
                       1.3998682494275272],
        "action_abs_sum": [48.390982021577656, 45.13186281360686, 51.57558583561331, 54.56688395515084,
                           54.093135819304734],
        "frames_sum": [35374428.0, 35377180.0, 35398192.0, 35396830.0, 35374844.0],
    },
}


@pytest.fixture(scope="module")
def setting(smoke_data):
    ds = load_dataset(smoke_data)
    pairs = sample_eval_pairs(ds, 5, 25, seed=0, split="all")
    assert pairs.start_rows.tolist() == START_ROWS  # the same dataset and pairs as when the values were frozen
    torch.manual_seed(0)
    return ds, pairs, make_world_model("smoke", action_dim=2).eval()


@pytest.mark.parametrize("name, num_envs", [("cem", 2), ("random", 2), ("random3", 3)])
def test_per_pair_outcomes_match_the_earlier_pair_matching(setting, name, num_envs):
    ds, pairs, model = setting
    if name == "cem":
        config = EvaluationConfig(seed=0, precision="fp32", cem=CEMConfig(num_candidates=16, top_k=4, optim_steps=2,
                                                                          planning_horizon=5, replan_every=5))
        policy = make_planner(model, config)
        extra = {"primer": policy.make_primer()}
        # The collector of the frozen implementation ran, and discarded, one plan of all envs at construction
        # (since 9fff92f it runs none): that plan drew 2 iterations x [envs, 16, 5, 10] normals from the
        # planner's own generator, whatever the latents. Drawing them here restores the planner's stream, so
        # the values frozen then still apply.
        d = model.latent_dim
        policy.plan(torch.zeros(num_envs, d), torch.zeros(num_envs, d))
    else:
        policy, extra = RandomBlockPolicy(seed=0), {}
    res = evaluate_planning(policy, pairs, env_name="tworoom", resolution=32, image_size=32, action_mean=ds.action_mean,
                            action_std=ds.action_std, frameskip=5, budget=50, num_envs=num_envs, parallel=False,
                            progress=False, **extra)
    frozen = FROZEN[name]
    assert res["success"].tolist() == [True] * 5
    assert res["first_success_step"].tolist() == frozen["first_success_step"]
    got = {"final_outcome": res["final_outcome"].tolist(), "min_outcome": res["min_outcome"].tolist(),
           "action_sum": res["raw_actions"].double().sum((1, 2)).tolist(),
           "action_abs_sum": res["raw_actions"].double().abs().sum((1, 2)).tolist(),
           "frames_sum": res["frames"].double().sum((1, 2, 3, 4)).tolist()}
    for key, values in got.items():
        assert values == pytest.approx(frozen[key], rel=1e-5), key
