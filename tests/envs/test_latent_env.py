"""LatentWorldModelEnv: TorchRL env contract, same latents / objective as the world model, TorchRL planners."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import check_env_specs, step_mdp
from torchrl.modules import CEMPlanner, MPPIPlanner
from torchrl.objectives.value import TDLambdaEstimator

from aniso_rl.envs import LatentWorldModelEnv
from aniso_rl.keys import LATENT_LENGTH
from aniso_rl.planners import LatentCEMPlanner
from aniso_rl.planners.costs import CumulativeGoalCost, TerminalGoalCost


def _step_through(env, start, actions):
    """Step the env through actions [B, H, A]; returns predicted latents [B, H, D] and rewards [B, H]."""
    td, latents, rewards = start, [], []
    for t in range(actions.shape[1]):
        td = env.step(td.set("action", actions[:, t]))
        latents.append(td["next", "embedding"])
        rewards.append(td["next", "reward"][..., 0])
        td = step_mdp(td)
    return torch.stack(latents, 1), torch.stack(rewards, 1)


def test_env_specs(smoke_model):
    env = LatentWorldModelEnv(smoke_model)
    check_env_specs(env)
    assert not env.batch_locked
    assert env.action_spec.shape == (10,)


@pytest.mark.parametrize("cost", [TerminalGoalCost(), CumulativeGoalCost(gamma=0.7)])
def test_stepping_gives_the_model_rollout_and_minus_the_cost(smoke_model, cost):
    # H = 5 > history 3: the window slides, the case where a wrong window would show.
    env = LatentWorldModelEnv(smoke_model, cost, planning_horizon=5)
    z0, goal, actions = torch.randn(4, 32), torch.randn(4, 32), torch.randn(4, 5, 10)
    start = env.reset(TensorDict({"embedding": z0, ("goal", "embedding"): goal}, [4]))
    with torch.no_grad():
        latents, rewards = _step_through(env, start, actions)
        expected = smoke_model.rollout(z0[:, None], actions)
    # env steps (window per step) vs the cached rollout: float32 paths, 5 steps; measured <= 14 % (latents) and
    # 2 % (rewards) of these tolerances over 10 models x 1 and 2 threads
    assert torch.allclose(latents, expected, atol=1e-5), (latents - expected).abs().max()
    assert torch.allclose(rewards.sum(1), -cost(expected[:, None], goal)[:, 0], rtol=1e-5, atol=1e-5)
    if isinstance(cost, TerminalGoalCost):
        assert torch.all(rewards[:, :-1] == 0)


def test_a_train_mode_model_steps_in_eval_mode_and_keeps_its_mode(smoke_model):
    """One env's single latent through a train-mode BatchNorm raised "Expected more than 1 value per channel";
    the env steps in eval mode, as LatentCEMPlanner plans, and leaves each module's mode as it found it."""
    env = LatentWorldModelEnv(smoke_model, planning_horizon=3)
    start = env.reset(TensorDict({"embedding": torch.randn(1, 32), ("goal", "embedding"): torch.randn(1, 32)}, [1]))
    actions = torch.randn(1, 3, 10)
    with torch.no_grad():
        expected, _ = _step_through(env, start.clone(), actions)  # the model in eval mode (the fixture's)
    smoke_model.train()  # the predictor's pred_proj BatchNorm in train mode
    smoke_model.encoder.eval()  # a mixed tree: every module's own flag comes back
    stats = {k: v.clone() for k, v in smoke_model.state_dict().items() if "running" in k}
    with torch.no_grad():
        latents, _ = _step_through(env, start.clone(), actions)
    assert torch.equal(latents, expected)  # running statistics, as in eval mode
    assert smoke_model.training and smoke_model.predictor.training and not smoke_model.encoder.training
    assert all(torch.equal(smoke_model.state_dict()[k], v) for k, v in stats.items())  # not updated
    assert CEMPlanner(env, planning_horizon=3, optim_steps=2, num_candidates=8, top_k=3)(start)["action"].shape == (1, 10)
    assert smoke_model.training


def test_reset_on_a_context_of_real_latents(smoke_model):
    env = LatentWorldModelEnv(smoke_model, planning_horizon=4)
    z, ctx, goal, actions = torch.randn(2, 2, 32), torch.randn(2, 1, 10), torch.randn(2, 32), torch.randn(2, 4, 10)
    start = env.initial_state(z, goal, context_actions=ctx)
    assert start[LATENT_LENGTH].tolist() == [[2], [2]]
    with torch.no_grad():
        latents, _ = _step_through(env, start, actions)
        expected = smoke_model.rollout(z, actions, context_actions=ctx)
    assert torch.allclose(latents, expected, atol=1e-5)  # as above: measured <= 10 % of the tolerance


def test_rows_with_different_window_lengths(smoke_model):
    env = LatentWorldModelEnv(smoke_model)
    z0, goal, actions = torch.randn(2, 32), torch.randn(2, 32), torch.randn(2, 3, 10)
    start = env.reset(TensorDict({"embedding": z0, ("goal", "embedding"): goal}, [2]))
    with torch.no_grad():
        ahead = step_mdp(env.step(start.clone().set("action", actions[:, 0])))  # length 2
        mixed = torch.stack([start[0], ahead[1]])  # lengths 1 and 2 in one batch
        out = env.step(mixed.set("action", actions[:, 1]))["next", "embedding"]
        row0 = smoke_model.rollout(z0[:1, None], actions[:1, 1:2])[:, 0]
        row1 = smoke_model.rollout(z0[1:, None], actions[1:, :2])[:, 1]
    # mixed window lengths vs per-row rollouts: measured <= 5 % of the tolerance
    assert torch.allclose(out[0], row0[0], atol=1e-5) and torch.allclose(out[1], row1[0], atol=1e-5)


def test_ours_and_torchrl_cem_reach_the_same_optimum(linear_model):
    z0, goal, best = linear_model.problem(batch=2)
    env = LatentWorldModelEnv(linear_model, planning_horizon=3)
    ours = LatentCEMPlanner(env, planning_horizon=3, optim_steps=30, num_candidates=300, top_k=30, seed=0)
    theirs = CEMPlanner(env, planning_horizon=3, optim_steps=30, num_candidates=300, top_k=30)
    start = env.reset(TensorDict({"embedding": z0, ("goal", "embedding"): goal}, [2]))
    a_ours = ours.planning(start.clone())
    torch.manual_seed(0)  # TorchRL's planner samples from the global RNG
    a_theirs = theirs.planning(start.clone())
    # both CEMs end at float32 resolution (seeds 0-19: <= 4.8e-7 from the optimum, <= 4.2e-7 apart)
    assert torch.allclose(a_ours, best[:, 0], atol=1e-3)
    assert torch.allclose(a_theirs, best[:, 0], atol=1e-3)
    assert torch.allclose(a_ours, a_theirs, atol=2e-3)
    # As actors both write a projected action of the env's spec.
    assert theirs(start.clone())["action"].shape == ours(start.clone())["action"].shape == (2, 2)


def test_torchrl_mppi_plans_on_the_latent_env(linear_model):
    z0, goal, best = linear_model.problem(batch=2)
    env = LatentWorldModelEnv(linear_model, planning_horizon=3)
    # Zero value function, gamma = lambda = 1: the advantage at t = 0 is the return, -J.
    value = TensorDictModule(torch.nn.Linear(6, 1), in_keys=["embedding"], out_keys=["state_value"])
    torch.nn.init.zeros_(value.module.weight)
    torch.nn.init.zeros_(value.module.bias)
    mppi = MPPIPlanner(env, TDLambdaEstimator(gamma=1.0, lmbda=1.0, value_network=value), temperature=1.0,
                       planning_horizon=3, optim_steps=30, num_candidates=300, top_k=30)
    start = env.reset(TensorDict({"embedding": z0, ("goal", "embedding"): goal}, [2]))
    torch.manual_seed(0)
    assert torch.allclose(mppi.planning(start), best[:, 0], atol=1e-2)
