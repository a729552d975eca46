"""The LatentWorldModel protocol: every world model of the library (and the tests' small ones) implements it,
every planner plans on any implementation (an nn.Module or a plain object) and on each registered world model,
and a non-conforming object is a TypeError naming what it lacks where a world model is taken."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from aniso_rl.envs import LatentWorldModelEnv
from aniso_rl.modules import (WORLD_MODELS, FrozenEncoderWorldModel, LatentWorldModel, LeWorldModel,
                              world_model_config)
from aniso_rl.modules.protocol import LATENT_WORLD_MODEL_MEMBERS
from aniso_rl.planners import PLANNERS, LatentCEMPlanner, SimulatorRollout, make_latent_planner, planner_options
from aniso_rl.planners.registry import _NoModel

# A small budget per planner (only the options it has).
SMALL = {"planning_horizon": 3, "optim_steps": 2, "num_candidates": 16, "top_k": 4, "num_restarts": 2, "grad_steps": 1,
         "grad_restarts": 2}


def _small(name: str) -> dict:
    return {k: v for k, v in SMALL.items() if k in planner_options(name)}


class PlainShift:
    """A world model that is no nn.Module: z_{t+1} = z_t + a_t (D = A = 2), 'pixels' [.., 3, 2, 2]."""

    latent_dim, history, action_dim, image_size = 2, 1, 2, 2

    def encode(self, pixels):
        return pixels.flatten(-3)[..., :2]

    def rollout(self, embeddings, actions, context_actions=None, *, use_cache=True, compute_dtype=None):
        z = embeddings[:, -1, None, None, :] if actions.ndim == 4 else embeddings[:, -1, None, :]
        return z + actions.cumsum(-2)


def _without(member: str):
    """PlainShift's class minus one protocol member."""
    attrs = {m: getattr(PlainShift, m) for m in LATENT_WORLD_MODEL_MEMBERS if m != member}
    return type(f"No_{member}", (), attrs)()


def test_every_world_model_implements_the_protocol(linear_model, smoke_model):
    cfg = world_model_config("smoke")
    models = [smoke_model, FrozenEncoderWorldModel(cfg), linear_model, _NoModel(),
              PlainShift(), SimulatorRollout(smoke_model, "tworoom", resolution=32)]
    models += [cls(cls.config_class(**vars(cfg))) for cls in WORLD_MODELS.values()]
    for model in models:
        assert isinstance(model, LatentWorldModel), type(model).__name__
    model = models[0]
    assert (model.latent_dim, model.history, model.action_dim, model.image_size) == (
        cfg.latent_dim, cfg.history, cfg.action_dim, cfg.image_size)


@pytest.mark.parametrize("member", LATENT_WORLD_MODEL_MEMBERS)
def test_each_member_is_required(member):
    broken = _without(member)
    assert not isinstance(broken, LatentWorldModel)
    for build in (lambda: LatentWorldModelEnv(broken), lambda: LatentCEMPlanner.from_world_model(broken),
                  lambda: make_latent_planner("mppi", broken), lambda: SimulatorRollout(broken, "tworoom", resolution=32)):
        with pytest.raises(TypeError, match=rf"must implement aniso_rl.modules.LatentWorldModel .*; No_{member} "
                                            rf"lacks {member}$"):
            build()


def test_a_non_conforming_object_names_every_missing_member():
    with pytest.raises(TypeError, match=r"LatentCEMPlanner.from_world_model: the world model must implement "
                                        r"aniso_rl.modules.LatentWorldModel .*; Linear lacks encode, rollout, "
                                        r"latent_dim, history, action_dim, image_size"):
        LatentCEMPlanner.from_world_model(torch.nn.Linear(2, 2))


@pytest.mark.parametrize("name", list(PLANNERS))
def test_every_planner_plans_on_the_small_real_implementation(name, linear_model):
    z0, goal, _ = linear_model.problem(batch=2)
    planner = make_latent_planner(name, linear_model, seed=0, **_small(name))
    mean, std, cost = planner.plan(z0, goal)
    assert mean.shape == (2, 3, 2) and cost.shape == (2,) and bool(torch.isfinite(cost).all())
    assert linear_model.rollout_calls  # the planner's cost path is the protocol's rollout


@pytest.mark.parametrize("name", list(PLANNERS))
def test_every_planner_plans_on_a_plain_object_through_the_tensordict_path(name):
    planner = make_latent_planner(name, PlainShift(), seed=0, **_small(name))
    pixels = torch.zeros(2, 3, 2, 2)
    goal = torch.zeros(2, 3, 2, 2)
    goal[:, 0, 0, :] = 0.5  # the goal latent (0.5, 0.5): encode reads the first two values
    td = planner(TensorDict({"pixels": pixels, ("goal", "pixels"): goal}, [2]))
    assert td["action"].shape == (2, 2) and bool(torch.isfinite(td["planner", "cost"]).all())


@pytest.mark.parametrize("cls", list(WORLD_MODELS.values()), ids=list(WORLD_MODELS))
@pytest.mark.parametrize("name", list(PLANNERS))
def test_every_planner_plans_on_every_registered_world_model(name, cls):
    torch.manual_seed(0)
    model = cls(cls.config_class(**vars(world_model_config("smoke")))).eval()
    planner = make_latent_planner(name, model, seed=0, **_small(name))
    frames = torch.randn(2, 3, 32, 32)
    td = planner(TensorDict({"pixels": frames, ("goal", "pixels"): frames.flip(0)}, [2]))
    assert td["action"].shape == (2, model.action_dim) and bool(torch.isfinite(td["planner", "cost"]).all())
    assert type(planner.world_model) is cls and not any(p.grad is not None for p in model.parameters())


def test_lewm_rollout_is_the_protocols_rollout(smoke_model):
    """LeWorldModel's keywords are the protocol's: the cache and the compute dtype change no shape."""
    z = torch.randn(2, 1, smoke_model.latent_dim)
    u = torch.randn(2, 4, 3, smoke_model.action_dim)
    with torch.inference_mode():
        cached = smoke_model.rollout(z, u)
        assert torch.allclose(smoke_model.rollout(z, u, use_cache=False), cached, atol=1e-5)
        assert smoke_model.rollout(z, u, compute_dtype=torch.bfloat16).shape == cached.shape == (2, 4, 3, 32)
    assert isinstance(LeWorldModel(world_model_config("smoke")), LatentWorldModel)
