"""The latent CEM planner on the GPU: fp32 costs and elites that rank the same candidates as on the CPU."""

from __future__ import annotations

import copy

import pytest
import torch

from aniso_rl.eval import spearman_rho
from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.planners import LatentCEMPlanner, TerminalGoalCost

from cuda_helpers import randomise

pytestmark = pytest.mark.cuda

TOP_K = 30


def _problem(model: LeWorldModel, num_candidates: int = 300, seed: int = 1):
    """Start latent [1, 1, D], goal [1, D] and candidates [1, N, 5, A] drawn on the CPU."""
    gen = torch.Generator().manual_seed(seed)
    d, a = model.latent_dim, model.config.action_dim
    return (torch.randn(1, 1, d, generator=gen), torch.randn(1, d, generator=gen),
            torch.randn(1, num_candidates, 5, a, generator=gen))


def _costs(model, z0, goal, candidates, compute_dtype=None):
    with torch.inference_mode():
        pred = model.rollout(z0, candidates, compute_dtype=compute_dtype)
        return TerminalGoalCost()(pred, goal)[0]  # [N]


def _elites(costs: torch.Tensor) -> set[int]:
    return set(costs.topk(TOP_K, largest=False).indices.tolist())


@pytest.mark.parametrize("preset, scale", [("smoke", 0.15), ("paper", 0.02)])
def test_cuda_costs_rank_the_candidates_as_the_cpu(cuda_device, preset, scale):
    torch.manual_seed(0)
    cpu = randomise(LeWorldModel(world_model_config(preset)), scale)
    gpu = copy.deepcopy(cpu).to(cuda_device)
    z0, goal, cand = _problem(cpu)
    on_cpu = _costs(cpu, z0, goal, cand)
    on_gpu = _costs(gpu, z0.to(cuda_device), goal.to(cuda_device), cand.to(cuda_device))
    assert on_gpu.dtype == torch.float32 and on_gpu.device == cuda_device
    on_gpu = on_gpu.cpu()
    torch.testing.assert_close(on_gpu, on_cpu, rtol=1e-5, atol=0.0)
    assert spearman_rho(on_cpu.double().numpy(), on_gpu.double().numpy()) > 0.999
    assert len(_elites(on_cpu) & _elites(on_gpu)) >= TOP_K - 2
    # bf16 predictor blocks (precision "auto" on CUDA): the costs are still fp32 sums
    low = _costs(gpu, z0.to(cuda_device), goal.to(cuda_device), cand.to(cuda_device), compute_dtype=torch.bfloat16)
    assert low.dtype == torch.float32


def test_cem_plans_on_cuda_in_fp32_and_auto(cuda_device):
    torch.manual_seed(0)
    model = randomise(LeWorldModel(world_model_config("smoke"))).to(cuda_device)
    z0, goal, _ = _problem(model)
    for precision in ("fp32", "auto"):
        planner = LatentCEMPlanner.from_world_model(model, planning_horizon=5, optim_steps=3, num_candidates=64,
                                                    top_k=8, seed=0, precision=precision)
        mean, std, best = planner.plan(z0[:, 0].to(cuda_device), goal.to(cuda_device))
        assert mean.device == std.device == best.device == cuda_device
        assert mean.dtype == std.dtype == best.dtype == torch.float32  # candidates, elites and costs: fp32
        assert mean.shape == (1, 5, model.config.action_dim) and bool(torch.isfinite(best).all())
