"""The random baseline of the protocol is TorchRL's RandomPolicy over the block spec, seeded on its own stream."""

from functools import partial

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import Bounded
from torchrl.envs import SerialEnv
from torchrl.envs.utils import RandomPolicy

from aniso_rl.envs.factory import make_env
from aniso_rl.envs.transforms import make_planning_env
from aniso_rl.eval import EvalPairs, RandomBlockPolicy, evaluate_planning

MEAN, STD = torch.tensor([0.1, -0.1]), torch.tensor([0.5, 0.25])


def _pairs():
    start = torch.tensor([[40.0, 150.0, 80.0, 150.0], [40.0, 60.0, 80.0, 60.0]], dtype=torch.float64)
    pixels = torch.zeros(2, 32, 32, 3, dtype=torch.uint8)
    return EvalPairs(start_rows=torch.tensor([0, 100]), goal_rows=torch.tensor([25, 125]), start_state=start,
                     goal_full_state=start.clone(), goal_pixels=pixels, start_pixels=pixels,
                     episodes=torch.tensor([0, 1]))


def _evaluate(policy):
    return evaluate_planning(policy, _pairs(), env_name="tworoom", resolution=32, image_size=32, action_mean=MEAN,
                             action_std=STD, budget=50, num_envs=2, parallel=False, progress=False)


def test_a_collector_gives_it_the_block_spec_and_it_stays_inside():
    envs = SerialEnv(2, [partial(make_planning_env, make_env("tworoom", resolution=32, seed=s), action_mean=MEAN,
                                 action_std=STD, image_size=32) for s in (0, 1)])
    policy = RandomBlockPolicy(seed=0)
    assert isinstance(policy, RandomPolicy) and policy.action_spec is None
    collector = Collector(envs, policy, frames_per_batch=8, total_frames=8)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    assert batch["action"].shape == (2, 4, 10)
    block = envs.action_spec_unbatched
    assert block.is_in(batch["action"])
    # the normalised block bounds are the raw [-1, 1] through (raw - mean) / std, per raw dim
    assert torch.allclose(block.space.low, ((-1 - MEAN) / STD).repeat(5))


def test_seeded_reproducible_whatever_the_global_rng_does_and_uniform_in_the_raw_range():
    first = _evaluate(RandomBlockPolicy(seed=0))
    torch.manual_seed(123)
    torch.rand(1000)  # other users of the global RNG in between change nothing
    again = _evaluate(RandomBlockPolicy(seed=0))
    assert torch.equal(first["raw_actions"], again["raw_actions"])
    assert not torch.equal(first["raw_actions"], _evaluate(RandomBlockPolicy(seed=1))["raw_actions"])
    # 2 pairs x 50 raw steps x 2 dims = 200 draws, uniform on [-1, 1] (the env's range): all inside,
    # and P(no draw above 0.9 in one dim) = 0.95^100 ~ 0.6 %
    raw = first["raw_actions"]
    assert raw.abs().max() <= 1.0 + 1e-6  # float32 z-score round trip
    assert (raw.amax(dim=(0, 1)) > 0.9).all() and (raw.amin(dim=(0, 1)) < -0.9).all()


def test_it_leaves_the_global_rng_alone():
    policy = RandomBlockPolicy(Bounded(-torch.ones(4), torch.ones(4), (4,)), seed=0)
    state = torch.get_rng_state()
    a, b = policy(TensorDict())["action"], policy(TensorDict())["action"]
    assert torch.equal(torch.get_rng_state(), state)
    assert not torch.equal(a, b)  # the policy's own stream advances
