"""iCEM, MPPI, gradient and CEM + gradient planners: the contract CEM has (shapes, spec, determinism, one
rollout call per iteration, actor in env.rollout and a Collector), their optima and their closed forms."""

import copy
from functools import partial

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import Bounded
from torchrl.envs import SerialEnv
from torchrl.envs.utils import check_env_specs

from aniso_rl.envs.factory import make_env
from aniso_rl.envs.transforms import make_planning_env
from aniso_rl.planners import (LatentCEMGradPlanner, LatentCEMPlanner, LatentGradientPlanner, LatentICEMPlanner,
                               LatentMPCPlanner, LatentMPPIPlanner, LatentWorldModelEnv, TerminalGoalCost,
                               colored_noise)

# Small budgets for the smoke LeWM (H = 5 blocks of A = 10).
SMOKE = {
    "icem": (LatentICEMPlanner, dict(planning_horizon=5, optim_steps=3, num_candidates=16, top_k=4)),
    "mppi": (LatentMPPIPlanner, dict(planning_horizon=5, optim_steps=3, num_candidates=16, temperature=1.0)),
    "grad": (LatentGradientPlanner, dict(planning_horizon=5, optim_steps=3, num_restarts=4)),
    "cem_grad": (LatentCEMGradPlanner, dict(planning_horizon=5, optim_steps=2, num_candidates=16, top_k=4,
                                            grad_steps=2, grad_restarts=2)),
}
NAMES = list(SMOKE)


def _smoke_planner(name, model, **kwargs):
    cls, budget = SMOKE[name]
    return cls.from_world_model(model, **{**budget, **kwargs})


def _frames(batch, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return TensorDict({"pixels": torch.randn(batch, 3, 32, 32, generator=gen),
                       ("goal", "pixels"): torch.randn(batch, 3, 32, 32, generator=gen)}, [batch])


def _latent_td(z0, goal):
    return TensorDict({"embedding": z0, ("goal", "embedding"): goal}, batch_size=z0.shape[:1])


# ---- the contract ------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_is_an_mpc_planner_writing_its_keys_inside_the_spec(smoke_model, name):
    spec = Bounded(-0.3, 0.3, shape=(10,))
    planner = _smoke_planner(name, smoke_model, action_spec=spec, seed=0)
    assert isinstance(planner, LatentMPCPlanner)
    td = _frames(3)
    td["observation"] = torch.randn(3, 4)
    before = td.clone()
    out = planner(td)
    assert out["action"].shape == (3, 10) and out["planner", "mean"].shape == (3, 5, 10)
    assert spec.is_in(out["action"])
    assert out["planner", "mean"].abs().max() <= 0.3 + 1e-6  # candidates clamped: so is the plan (+ 1 ulp)
    written = {"action", ("planner", "mean"), ("planner", "std"), ("planner", "remaining"), ("planner", "cost")}
    written |= set(planner.carry_specs())
    assert set(out.keys(True, True)) == set(before.keys(True, True)) | written
    for key in before.keys(True, True):
        assert torch.equal(out[key], before[key]), key
    assert not out["action"].is_inference() and not out["action"].requires_grad
    assert not any(p.grad is not None for p in smoke_model.parameters())  # gradient planners: actions only


@pytest.mark.parametrize("name", NAMES)
def test_deterministic_with_a_seed_and_global_rng_untouched(smoke_model, name):
    td = _frames(2)
    rng = torch.get_rng_state()
    a = _smoke_planner(name, smoke_model, seed=3)(td.clone())
    b = _smoke_planner(name, smoke_model, seed=3)(td.clone())
    c = _smoke_planner(name, smoke_model, seed=4)(td.clone())
    assert torch.equal(torch.get_rng_state(), rng)
    assert torch.equal(a["planner", "mean"], b["planner", "mean"])
    assert torch.equal(a["planner", "cost"], b["planner", "cost"])
    assert not torch.allclose(a["planner", "mean"], c["planner", "mean"])


# Budgets of the optimum tests on the linear model (H = 3, A = 2). Measured over planner seeds 0-19
# (max over 2 problems of |plan - optimum|): iCEM 4.3e-5, grad 8.3e-7, cem_grad 4.8e-3 (CEM alone with the
# same 5 iterations: 4.5e-2), MPPI (lambda = 1) see the test.
LINEAR = {
    "icem": (LatentICEMPlanner, dict(optim_steps=30, num_candidates=300, top_k=30)),
    "mppi": (LatentMPPIPlanner, dict(optim_steps=30, num_candidates=300, temperature=1.0)),
    "grad": (LatentGradientPlanner, dict(optim_steps=300, num_restarts=4, lr=0.02)),
    "cem_grad": (LatentCEMGradPlanner, dict(optim_steps=5, num_candidates=300, top_k=30, grad_steps=20, lr=0.01)),
}


def _linear_planner(name, model, seed=0, **kwargs):
    cls, budget = LINEAR[name]
    return cls(LatentWorldModelEnv(model, planning_horizon=3), 3, **{**budget, **kwargs}, seed=seed)


@pytest.mark.parametrize("name", NAMES)
def test_one_rollout_call_per_iteration_for_all_envs(linear_model, name):
    z0, goal, _ = linear_model.problem(batch=3)
    planner = _linear_planner(name, linear_model)
    planner(_latent_td(z0, goal))
    if name == "icem":  # N_i sampled plans + the E = 9 elites kept from the iteration before
        expected = [(3, planner.population(i) + 9, 3, 2) for i in range(30)]
        assert [c[1] for c in expected[:3]] == [309, 249, 201]  # int(300 * 1.25^-i) + 9
    elif name == "mppi":
        expected = [(3, 300, 3, 2)] * 30
    elif name == "grad":
        expected = [(3, 4, 3, 2)] * 301  # 300 steps + the last iterate's evaluation
    else:  # 5 CEM iterations, then 20 steps on CEM's mean + 3 elites and the last evaluation
        expected = [(3, 300, 3, 2)] * 5 + [(3, 4, 3, 2)] * 21
    assert linear_model.rollout_calls == expected


# the tolerances asserted: >= 2.6x the maxima measured over seeds 0-19 (iCEM 4.7x, grad 10x, cem_grad 2.7x)
TOLERANCE = {"icem": 2e-4, "grad": 1e-5, "cem_grad": 2e-2}


@pytest.mark.parametrize("name", ["icem", "grad", "cem_grad"])
def test_reaches_the_optimum_of_a_quadratic_cost(linear_model, name):
    z0, goal, best = linear_model.problem(batch=2)
    mean, _, cost = _linear_planner(name, linear_model).plan(z0, goal)
    assert torch.allclose(mean, best, atol=TOLERANCE[name]), (mean - best).abs().max()
    start_cost = TerminalGoalCost()(linear_model.rollout(z0[:, None], torch.zeros(2, 1, 3, 2)), goal)[:, 0]
    assert (cost < 1e-3 * start_cost).all()


def test_mppi_approaches_the_optimum_of_a_quadratic_cost(linear_model):
    # MPPI has no elite cut: with lambda = 1 (start costs 0.36 and 5.2) the weights flatten once the costs
    # are << lambda and the weighted std stops shrinking, so it stalls near the optimum instead of meeting
    # it as CEM does: measured max |plan - optimum| <= 1.1e-1 and cost <= 1.44e-2 over seeds 0-19 (lambda = 0.5:
    # 1.3e-1, lambda = 2: 1.6e-1; lambda <= 0.03 collapses the std on the first iteration's best sample: ~1).
    z0, goal, best = linear_model.problem(batch=2)
    mean, _, cost = _linear_planner("mppi", linear_model).plan(z0, goal)
    start_cost = TerminalGoalCost()(linear_model.rollout(z0[:, None], torch.zeros(2, 1, 3, 2)), goal)[:, 0]
    assert torch.allclose(mean, best, atol=0.25), (mean - best).abs().max()
    assert (cost < 0.1 * start_cost).all()


# ---- as an actor -------------------------------------------------------------------------------------
def _planning_env(seed, primer=None, max_steps=100):
    return make_planning_env(make_env("tworoom", resolution=32, seed=seed, max_episode_steps=max_steps),
                             action_mean=torch.tensor([0.1, -0.1]), action_std=torch.tensor([0.5, 0.5]),
                             image_size=32, primer=primer)


@pytest.mark.parametrize("name", NAMES)
def test_replans_as_the_policy_of_env_rollout(smoke_model, name):
    spec = _planning_env(0).action_spec_unbatched
    planner = _smoke_planner(name, smoke_model, action_spec=spec, replan_every=2)
    env = _planning_env(0, planner.make_primer())
    check_env_specs(env)
    td = env.rollout(4, planner)
    assert td["planner", "remaining"].squeeze(-1).tolist() == [1, 0, 1, 0]
    plan = td["planner", "mean"]
    assert torch.equal(plan[1], plan[0]) and not torch.equal(plan[2], plan[1])  # replanned after 2 blocks
    assert torch.equal(td["action"][1], spec.project(plan[0][1]))  # block 1 of the plan, in order
    assert spec.is_in(td["action"])


@pytest.mark.parametrize("name", NAMES)
def test_drives_a_collector_over_two_envs(smoke_model, name):
    spec = _planning_env(0).action_spec_unbatched
    planner = _smoke_planner(name, smoke_model, action_spec=spec, replan_every=3)
    primer = planner.make_primer()
    envs = SerialEnv(2, [partial(_planning_env, 0, primer, 10), partial(_planning_env, 1, primer, 10)])
    collector = Collector(envs, planner, frames_per_batch=8, total_frames=8)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    assert batch.shape == (2, 4)
    assert batch["planner", "remaining"].squeeze(-1).tolist() == [[2, 1, 2, 1]] * 2
    assert spec.is_in(batch["action"])
    assert not torch.allclose(batch["planner", "mean"][0, 0], batch["planner", "mean"][1, 0])


# ---- iCEM --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("beta", [0.0, 1.0, 2.5])
def test_colored_noise_has_unit_variance_and_a_power_law_spectrum(beta):
    eps = colored_noise((20000, 2), 16, 3, beta, generator=torch.Generator().manual_seed(0))
    assert eps.shape == (20000, 2, 16, 3)
    series = eps.transpose(-1, -2).reshape(-1, 16).double()  # every action dim is its own series
    # unit variance by construction (the exact std of the inverse FFT): 120k samples per entry, se 0.004
    assert series.var(0).sub(1).abs().max() < 0.03
    power = torch.fft.rfft(series, dim=-1).abs().pow(2).mean(0)[1:]
    freqs = torch.fft.rfftfreq(16, dtype=torch.float64)[1:]
    slope = torch.linalg.lstsq(torch.stack([freqs.log(), torch.ones_like(freqs)], 1), power.log()[:, None]).solution[0]
    assert float(slope) == pytest.approx(-beta, abs=0.05)  # measured within 1e-3 of -beta (40k series)


def test_icem_population_decays_to_2k_and_its_kept_elites_join_the_next_iteration(linear_model):
    z0, goal, _ = linear_model.problem(batch=2)
    planner = _linear_planner("icem", linear_model, population_decay=2.0, optim_steps=6, top_k=20, keep_elites=0.25)
    assert [planner.population(i) for i in range(6)] == [300, 150, 75, 40, 40, 40] and planner.num_kept == 5
    planner.plan(z0, goal)
    assert [c[1] for c in linear_model.rollout_calls] == [305, 155, 80, 45, 45, 45]


class _RecordingModel(torch.nn.Module):
    """A linear model that keeps the candidates of every rollout call."""

    def __init__(self, inner):
        super().__init__()
        self.inner, self.seen = inner, []
        self.latent_dim, self.history = inner.latent_dim, inner.history
        self.action_dim, self.image_size = inner.action_dim, inner.image_size

    def encode(self, pixels):
        return self.inner.encode(pixels)

    def rollout(self, embeddings, actions, context_actions=None, **kwargs):
        self.seen.append(actions.clone())
        return self.inner.rollout(embeddings, actions, context_actions)


def test_icem_carries_its_shifted_elites_into_the_next_replan(linear_model):
    model = _RecordingModel(linear_model)
    z0, goal, _ = linear_model.problem(batch=2)
    planner = LatentICEMPlanner(LatentWorldModelEnv(model, planning_horizon=3), 3, optim_steps=2, num_candidates=40,
                                top_k=10, replan_every=1, seed=0)  # E = 3 kept elites
    td = planner(_latent_td(z0, goal))
    elites = td["planner", "elites"].clone()
    assert elites.shape == (2, 3, 3, 2)
    model.seen.clear()
    td = planner(td)  # replan: its first iteration's last E candidates are the elites shifted by 1 block
    first = model.seen[0]
    n0 = planner.population(0)
    assert first.shape == (2, n0 + 3, 3, 2)
    shifted = torch.cat([elites[:, :, 1:], torch.zeros(2, 3, 1, 2)], dim=2)
    assert torch.equal(first[:, n0:], shifted)
    # is_init drops them: a reset env's first iteration samples its E extra plans instead
    td["is_init"] = torch.tensor([[True], [False]])
    td["planner", "remaining"] = torch.zeros(2, 1, dtype=torch.int64)
    elites = td["planner", "elites"].clone()
    model.seen.clear()
    planner(td)
    first = model.seen[0]
    shifted = torch.cat([elites[:, :, 1:], torch.zeros(2, 3, 1, 2)], dim=2)
    assert torch.equal(first[1, n0:], shifted[1]) and not torch.equal(first[0, n0:], shifted[0])
    # a partial replan (env 0 only, env 1 has blocks left) writes env 0's new elites and keeps env 1's
    td = planner(td)
    td["is_init"] = torch.tensor([[True], [False]])
    td["planner", "remaining"] = torch.tensor([[0], [2]])
    kept = td["planner", "elites"].clone()
    model.seen.clear()
    out = planner(td)
    assert model.seen[0].shape[0] == 1  # one env planned
    assert torch.equal(out["planner", "elites"][1], kept[1]) and not torch.equal(out["planner", "elites"][0], kept[0])
    assert out["planner", "remaining"].tolist() == [[0], [1]]


# ---- MPPI --------------------------------------------------------------------------------------------
def test_mppi_weights_are_a_softmax_of_the_costs(linear_model):
    model = _RecordingModel(linear_model)
    z0, goal, _ = linear_model.problem(batch=2)
    env = LatentWorldModelEnv(model, planning_horizon=3)

    def one_step(temperature):
        model.seen.clear()
        planner = LatentMPPIPlanner(env, 3, 1, 50, temperature=temperature, keep_mean=False, seed=0)
        mean, std, cost = planner.plan(z0, goal)
        cand = model.seen[0]
        return mean, std, cost, cand, TerminalGoalCost()(linear_model.rollout(z0[:, None], cand), goal)

    # lambda -> 0: the weights are one-hot on the best candidate (exp(-gap / 1e-9) underflows to 0)
    mean, std, cost, cand, costs = one_step(1e-9)
    best = costs.argmin(1)
    assert torch.equal(mean, cand[torch.arange(2), best]) and torch.equal(std, torch.zeros_like(std))
    assert torch.equal(cost, costs.min(1).values)
    # lambda -> inf: uniform weights, the mean of the candidates and their (biased) std, to float32 rounding
    mean, std, _, cand, _ = one_step(1e9)
    assert torch.allclose(mean, cand.mean(1), atol=1e-6)
    assert torch.allclose(std, cand.std(1, unbiased=False), atol=1e-5)
    # in between: exactly the softmax-weighted average (50 candidates, sums of float32: 1e-6)
    mean, _, _, cand, costs = one_step(0.5)
    w = torch.softmax(-costs / 0.5, dim=1)
    assert torch.allclose(mean, (w[:, :, None, None] * cand).sum(1), atol=1e-6)


# ---- gradient planners -------------------------------------------------------------------------------
def test_gradient_planner_descends_inside_no_grad_and_inference_mode(linear_model):
    z0, goal, _ = linear_model.problem(batch=2)
    expected = _linear_planner("grad", linear_model, optim_steps=20).plan(z0, goal)[0]
    with torch.no_grad():
        a = _linear_planner("grad", linear_model, optim_steps=20).plan(z0, goal)[0]
    with torch.inference_mode():
        b = _linear_planner("grad", linear_model, optim_steps=20).plan(z0, goal)[0]
    assert torch.equal(a, expected) and torch.equal(b, expected)
    assert not torch.equal(expected, torch.zeros_like(expected))


def test_gradient_planner_stays_in_the_box_and_is_never_worse_than_its_warm_start(linear_model):
    z0, goal, best = linear_model.problem(batch=2)
    spec = Bounded(-0.2, 0.2, shape=(2,))
    env = LatentWorldModelEnv(linear_model, planning_horizon=3, action_spec=spec)
    planner = LatentGradientPlanner(env, 3, 50, 3, lr=0.05)
    warm = best.clamp(-0.2, 0.2)  # the box optimum is not the free one (|best| reaches 0.5 ~ N(0, 0.5^2))
    mean, _, cost = planner.plan(z0, goal, init_mean=warm)
    assert mean.abs().max() <= 0.2
    warm_cost = TerminalGoalCost()(linear_model.rollout(z0[:, None], warm[:, None]), goal)[:, 0]
    assert (cost <= warm_cost).all()


def test_cem_grad_is_cem_then_a_descent_that_never_loses(linear_model):
    z0, goal, best = linear_model.problem(batch=2)
    env = LatentWorldModelEnv(linear_model, planning_horizon=3)
    cem_mean, _, cem_cost = LatentCEMPlanner(env, 3, 5, 300, 30, seed=0).plan(z0, goal)
    mean, _, cost = _linear_planner("cem_grad", linear_model).plan(z0, goal)
    # the same generator draws the same CEM phase; the descent starts from its mean and elites
    mean_cost = TerminalGoalCost()(linear_model.rollout(z0[:, None], cem_mean[:, None]), goal)[:, 0]
    assert (cost <= torch.minimum(cem_cost, mean_cost)).all()
    # and it helps: 20 Adam steps bring CEM's 5-iteration plan 5x closer (maxima over seeds 0-19: 5.2e-2 -> 7.5e-3)
    assert (mean - best).abs().max() < 0.2 * (cem_mean - best).abs().max()


# ---- bad input ---------------------------------------------------------------------------------------
def test_bad_arguments(linear_model):
    env = LatentWorldModelEnv(linear_model, planning_horizon=3)
    with pytest.raises(ValueError, match="2 \\* top_k"):
        LatentICEMPlanner(env, 3, 5, num_candidates=10, top_k=6)
    with pytest.raises(ValueError, match="momentum"):
        LatentICEMPlanner(env, 3, 5, 20, 4, momentum=1.0)
    with pytest.raises(ValueError, match="noise_beta"):
        LatentICEMPlanner(env, 3, 5, 20, 4, noise_beta=-1)
    with pytest.raises(ValueError, match="temperature"):
        LatentMPPIPlanner(env, 3, 5, 20, temperature=0.0)
    with pytest.raises(TypeError, match="num_restarts"):
        LatentGradientPlanner(env, 3, 5, num_restarts=2.5)
    with pytest.raises(ValueError, match="grad_restarts"):
        LatentCEMGradPlanner(env, 3, 5, 20, 4, grad_restarts=6)
    with pytest.raises(ValueError, match="replan_every"):
        LatentMPPIPlanner(env, 3, 5, 20, replan_every=4)
    with pytest.raises(TypeError, match="LatentWorldModelEnv"):
        LatentICEMPlanner(linear_model, 3)


@pytest.mark.parametrize("name", NAMES)
def test_a_non_finite_rollout_is_refused(linear_model, name):
    z0, goal, _ = linear_model.problem(batch=2)
    planner = _linear_planner(name, linear_model, optim_steps=2, **({"grad_steps": 2} if name == "cem_grad" else {}))
    linear_model.R[0, 0] = float("nan")
    with pytest.raises(ValueError, match=f"{type(planner).__name__}: the planning cost is NaN"):
        planner.plan(z0, goal)
    with pytest.raises(ValueError, match="goal must be"):
        planner.plan(z0, goal[:, :3])


@pytest.mark.parametrize("name", ["grad", "cem_grad"])
def test_a_bf16_gradient_plan_inside_inference_mode_after_an_inference_rollout(smoke_model, name):
    # a collector plans inside inference mode, and cem_grad's CEM phase builds the bf16 copy of the predictor
    # there before its descent needs it with autograd on: that copy must not hold inference tensors
    model = copy.deepcopy(smoke_model)
    gen = torch.Generator().manual_seed(0)
    z0, goal = torch.randn(2, model.latent_dim, generator=gen), torch.randn(2, model.latent_dim, generator=gen)
    with torch.inference_mode():
        model.rollout(z0[:, None], torch.zeros(2, 1, 5, 10), compute_dtype=torch.bfloat16)  # the copy, built here
        mean, _, cost = _smoke_planner(name, model, precision="bf16").plan(z0, goal)
    assert mean.shape == (2, 5, 10) and torch.isfinite(cost).all()


def test_the_rollout_is_differentiable_in_the_actions_on_its_fast_and_reference_kernels(smoke_model):
    # the gradient planners run world_model.rollout with autograd on: its inference kernels (fused oneDNN
    # linears, prepared modulations) must give the training kernels' gradient, and the true one
    from aniso_rl.modules.onednn import reference_kernels

    gen = torch.Generator().manual_seed(0)
    with torch.inference_mode():
        z = smoke_model.encode(torch.randn(2, 3, 32, 32, generator=gen))
        g = smoke_model.encode(torch.randn(2, 3, 32, 32, generator=gen))
    z, g = z.clone(), g.clone()
    u = torch.randn(2, 4, 5, 10, generator=gen)

    def grad(u):
        u = u.clone().requires_grad_(True)
        return torch.autograd.grad(TerminalGoalCost()(smoke_model.rollout(z[:, None], u), g).sum(), u)[0]

    fast = grad(u)
    with reference_kernels():
        reference = grad(u)
    # float32 rounding of two kernel orders, measured 7.5e-7 at gradients up to 0.98
    assert torch.allclose(fast, reference, atol=1e-5)
    direction = torch.randn(u.shape, generator=gen)
    # the true directional derivative: a central difference of a float64 copy of the model (step 1e-3: rounding
    # ~1e-13 x cost 1.1e3 / 2e-3 and truncation ~1e-6 x the third derivative, both far below float32's 1e-7)
    model64 = copy.deepcopy(smoke_model).double()
    z64, g64, u64, d64 = z.double(), g.double(), u.double(), direction.double()
    with torch.no_grad():
        cost = lambda x: TerminalGoalCost()(model64.rollout(z64[:, None], x), g64).sum()  # noqa: E731
        finite = (cost(u64 + 1e-3 * d64) - cost(u64 - 1e-3 * d64)) / 2e-3
    # measured 0.6512963 (float32 autograd) vs 0.6512982: 3.0e-6 relative
    assert float((fast * direction).sum()) == pytest.approx(float(finite), rel=1e-4)
    assert not any(p.grad is not None for p in smoke_model.parameters())
