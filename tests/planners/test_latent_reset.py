"""LatentStateFromPixels: TorchRL's stock CEMPlanner / MPPIPlanner over the latent env drive a Collector on TwoRoom."""

from functools import partial

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.envs import SerialEnv
from torchrl.modules import CEMPlanner, MPPIPlanner
from torchrl.objectives.value import TDLambdaEstimator

from aniso_rl.envs.factory import make_env
from aniso_rl.envs.transforms import make_planning_env
from aniso_rl.keys import LATENT_EMBEDDINGS, LATENT_LENGTH, LATENT_STEP
from aniso_rl.planners import LatentStateFromPixels, LatentWorldModelEnv

MEAN, STD = torch.tensor([0.1, -0.1]), torch.tensor([0.5, 0.5])
BUDGET = {"planning_horizon": 3, "optim_steps": 2, "num_candidates": 8, "top_k": 3}


def _planning_env(seed, max_steps=100):
    return make_planning_env(make_env("tworoom", resolution=32, seed=seed, max_episode_steps=max_steps),
                             action_mean=MEAN, action_std=STD, image_size=32)


def _stock_planner(kind, latent_env):
    if kind == "cem":
        return CEMPlanner(latent_env, **BUDGET)
    value = TensorDictModule(torch.nn.Linear(latent_env.latent_dim, 1), in_keys=["embedding"], out_keys=["state_value"])
    return MPPIPlanner(latent_env, TDLambdaEstimator(gamma=1.0, lmbda=1.0, value_network=value), temperature=1.0,
                       **BUDGET)


def _collect(envs, policy, frames):
    collector = Collector(envs, policy, frames_per_batch=frames, total_frames=frames)
    try:
        return next(iter(collector))
    finally:
        collector.shutdown()


@pytest.mark.parametrize("kind", ["cem", "mppi"])
def test_stock_planner_after_the_reset_module_drives_a_collector_on_tworoom(smoke_model, kind):
    spec = _planning_env(0).action_spec_unbatched
    latent_env = LatentWorldModelEnv(smoke_model, planning_horizon=3, action_spec=spec)
    planner = _stock_planner(kind, latent_env)
    # Alone, the planner rolls the latent env out (auto_reset=False) from a state nobody wrote.
    with pytest.raises(KeyError, match="latent"):
        _collect(_planning_env(0), planner, 2)

    policy = TensorDictSequential(LatentStateFromPixels(latent_env), planner)
    envs = SerialEnv(2, [partial(_planning_env, 0), partial(_planning_env, 1)])
    batch = _collect(envs, policy, 4)
    assert batch.shape == (2, 2)
    assert spec.is_in(batch["action"]) and batch["action"].shape == (2, 2, 10)
    assert batch["next", "block_steps"].squeeze(-1).tolist() == [[5, 5]] * 2  # every block ran 5 raw steps
    # The state each plan started from: the encoded frame and goal, a fresh window of one latent.
    with torch.no_grad():
        z, g = smoke_model.encode(batch["pixels"]), smoke_model.encode(batch["goal", "pixels"])
    # the same encoder on the same frames, batched [2, 2] vs flat [4]: float rounding only (0 on an AMX Xeon;
    # up to 2.7e-6 at |values| <= 3.3 on an AVX2-only EPYC, whose conv kernels block by batch size)
    torch.testing.assert_close(batch["embedding"], z, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(batch["goal", "embedding"], g, rtol=1e-5, atol=1e-5)
    assert torch.equal(batch[LATENT_EMBEDDINGS][..., -1, :], batch["embedding"])
    assert (batch[LATENT_LENGTH] == 1).all() and (batch[LATENT_STEP] == 0).all()


def test_the_written_state_is_the_latent_envs_reset_on_the_encoded_pixels(smoke_model):
    latent_env = LatentWorldModelEnv(smoke_model, planning_horizon=3)
    module = LatentStateFromPixels(latent_env)
    assert module.in_keys == ["pixels", ("goal", "pixels")]
    assert module.out_keys == ["embedding", ("goal", "embedding"), ("latent", "embeddings"), ("latent", "actions"),
                               ("latent", "length"), ("latent", "step")]
    td = TensorDict({"pixels": torch.randn(2, 3, 3, 32, 32), ("goal", "pixels"): torch.randn(2, 3, 3, 32, 32)}, [2, 3])
    smoke_model.train()  # encoded in eval mode, the mode restored afterwards
    out = module(td.clone())
    assert smoke_model.training
    smoke_model.eval()
    with torch.no_grad():
        expected = latent_env.reset(TensorDict({"embedding": smoke_model.encode(td["pixels"]),
                                                ("goal", "embedding"): smoke_model.encode(td["goal", "pixels"])},
                                               [2, 3]))
    for key in module.out_keys:
        # one encoder, [6] flat vs [2, 3]: measured 0 difference
        assert torch.allclose(out[key].float(), expected[key].float(), atol=1e-6), key
    assert not out["embedding"].requires_grad


def test_uint8_pixels_are_refused(smoke_model):
    module = LatentStateFromPixels(LatentWorldModelEnv(smoke_model))
    td = TensorDict({"pixels": torch.zeros(1, 32, 32, 3, dtype=torch.uint8),
                     ("goal", "pixels"): torch.zeros(1, 32, 32, 3, dtype=torch.uint8)}, [1])
    with pytest.raises(TypeError, match="ModelPixels"):
        module(td)
    with pytest.raises(TypeError, match="LatentWorldModelEnv"):
        LatentStateFromPixels(smoke_model)
