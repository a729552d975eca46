"""The planners by name: PLANNERS, planner_options (read from the constructors), make_latent_planner and
PlannerConfig (every option resolved and validated without a model)."""

import inspect

import pytest

from aniso_rl.planners import (PLANNERS, LatentCEMGradPlanner, LatentCEMPlanner, LatentGradientPlanner,
                               LatentICEMPlanner, LatentMPCPlanner, LatentMPPIPlanner, PlannerConfig, make_latent_planner,
                               planner_class, planner_options)

SHARED = {"planning_horizon": 5, "replan_every": None, "init_std": 1.0, "clamp_candidates": True}
OWN = {
    "cem": {"optim_steps": 30, "num_candidates": 300, "top_k": 30, "keep_mean": True},
    "icem": {"optim_steps": 10, "num_candidates": 300, "top_k": 30, "noise_beta": 2.0, "population_decay": 1.25,
             "keep_elites": 0.3, "momentum": 0.1, "keep_mean": True},
    "mppi": {"optim_steps": 30, "num_candidates": 300, "temperature": 1.0, "keep_mean": True, "update_std": True},
    "grad": {"optim_steps": 50, "num_restarts": 8, "lr": 0.1},
    "cem_grad": {"optim_steps": 30, "num_candidates": 300, "top_k": 30, "grad_steps": 10, "grad_restarts": 4,
                 "lr": 0.05, "keep_mean": True},
}


def test_the_registry_names_the_five_planners_and_is_read_only():
    assert dict(PLANNERS) == {"cem": LatentCEMPlanner, "icem": LatentICEMPlanner, "mppi": LatentMPPIPlanner,
                              "grad": LatentGradientPlanner, "cem_grad": LatentCEMGradPlanner}
    with pytest.raises(TypeError):
        PLANNERS["mine"] = LatentCEMPlanner
    with pytest.raises(ValueError, match=r"unknown planner 'CEM'; planners: \['cem', 'icem'"):
        planner_class("CEM")


@pytest.mark.parametrize("name", list(OWN))
def test_options_are_the_constructors_keywords_with_their_defaults(name):
    assert planner_options(name) == {**OWN[name], **SHARED}
    # every option is a keyword of the class or of a base it passes **kwargs on to
    params = set()
    mro = PLANNERS[name].__mro__
    for klass in mro[: mro.index(LatentMPCPlanner) + 1]:
        params |= set(inspect.signature(klass.__init__).parameters)
    assert set(planner_options(name)) <= params


@pytest.mark.parametrize("name", list(OWN))
def test_make_latent_planner_builds_the_class_with_the_options(smoke_model, name):
    own = {k: v for k, v in {"optim_steps": 2, "num_candidates": 16, "top_k": 4, "num_restarts": 3,
                             "temperature": 0.5, "noise_beta": 1.0, "grad_steps": 2, "grad_restarts": 3}.items()
           if k in OWN[name]}
    planner = make_latent_planner(name, smoke_model, planning_horizon=3, replan_every=2, seed=7, precision="fp32",
                                  **own)
    assert type(planner) is PLANNERS[name]
    assert (planner.planning_horizon, planner.replan_every, planner.seed) == (3, 2, 7)
    assert {k: getattr(planner, k) for k in own} == own
    config = PlannerConfig(name, {"planning_horizon": 3, "replan_every": 2, **own})
    built = config.build(smoke_model, seed=7)
    assert type(built) is PLANNERS[name] and {k: getattr(built, k) for k in config.options} == config.options


def test_unknown_names_and_options_are_refused_naming_the_known_ones(smoke_model):
    with pytest.raises(ValueError, match="unknown planner 'pso'"):
        make_latent_planner("pso", smoke_model)
    with pytest.raises(TypeError, match=r"planner 'grad' \(LatentGradientPlanner\) has no option 'num_candidates'; "
                                        r"its options: planning_horizon, optim_steps, num_restarts, lr"):
        make_latent_planner("grad", smoke_model, num_candidates=8)
    with pytest.raises(TypeError, match="planner 'grad' .*has no option 'top_k', 'temperature'"):
        PlannerConfig("grad", {"top_k": 4, "temperature": 1.0})


def test_a_config_resolves_every_option_and_equals_the_same_planner_spelled_out():
    short = PlannerConfig("cem", {"num_candidates": 16, "top_k": 4, "optim_steps": 2})
    assert short.options == {"planning_horizon": 5, "optim_steps": 2, "num_candidates": 16, "top_k": 4,
                             "keep_mean": True, "replan_every": 5, "init_std": 1.0, "clamp_candidates": True}
    assert PlannerConfig.from_dict(short.as_dict()) == short and hash(PlannerConfig.from_dict(short.as_dict())) == hash(short)
    assert PlannerConfig("cem", {"planning_horizon": 3}).options["replan_every"] == 3  # None: the whole plan
    assert PlannerConfig("icem") != PlannerConfig("cem")


@pytest.mark.parametrize("name, options, error, message", [
    ("cem", {"top_k": 1}, ValueError, r"2 <= top_k <= num_candidates"),
    ("cem", {"num_candidates": 2.5}, TypeError, "num_candidates must be an integer, got 2.5"),
    ("icem", {"momentum": 1.0}, ValueError, r"momentum must be in \[0, 1\)"),
    ("mppi", {"update_std": "false"}, TypeError, "planner option update_std must be true or false, got 'false'"),
    ("grad", {"lr": -1.0}, ValueError, "lr must be > 0.0"),
    ("cem_grad", {"top_k": 2, "grad_restarts": 4}, ValueError, r"grad_restarts must be <= top_k \+ 1 = 3"),
    ("cem", {"planning_horizon": 0}, ValueError, "planning_horizon must be >= 1"),
    ("cem", {"init_std": 0.0}, ValueError, "init_std must be > 0.0"),
])
def test_bad_values_are_refused_when_the_config_is_made(name, options, error, message):
    with pytest.raises(error, match=message):
        PlannerConfig(name, options)
