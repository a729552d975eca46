"""LatentCEMPlanner's exact outcomes, frozen: the planner base refactor must not change a single bit.

The digests below were produced by ``LatentCEMPlanner`` before it was split into
:class:`~aniso_rl.planners.mpc.LatentMPCPlanner` and its optimiser, on the randomised smoke LeWM of
``conftest.randomise`` (seed 0), float32, CPU: sha256 of the raw bytes of the returned tensors. A plan is
the same sequence of float32 operations on one machine, so any change in the sampling order, the elite
refit or the receding-horizon bookkeeping changes the digest; the sums beside them (to 1e-5 relative) say
by how much when it does, and stay meaningful on another CPU whose kernels round differently.

Kernels round differently per instruction set and vendor, so the digests are kept per CPU family
(vendor and torch's CPU capability: AMD AVX2 is a Zen 3, AMD AVX512 a Zen 5); on a family without a
recorded digest only the sums are checked.
"""

import hashlib
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from aniso_rl.planners import LatentCEMPlanner


def _digest(*tensors: torch.Tensor) -> str:
    h = hashlib.sha256()
    for t in tensors:
        h.update(t.detach().contiguous().cpu().numpy().tobytes())
    return h.hexdigest()[:16]


def _frames(batch: int, seed: int) -> TensorDict:
    gen = torch.Generator().manual_seed(seed)
    return TensorDict({"pixels": torch.randn(batch, 3, 32, 32, generator=gen),
                       ("goal", "pixels"): torch.randn(batch, 3, 32, 32, generator=gen)}, [batch])


def _cpu_family() -> str:
    """``"<vendor_id>-<capability>"``, e.g. ``"AuthenticAMD-AVX2"``."""
    vendor = "unknown"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("vendor_id"):
                vendor = line.split(":", 1)[1].strip()
                break
    return f"{vendor}-{torch.backends.cpu.get_cpu_capability()}"


# The same plans' digests on each CPU family they were recorded on (the sums below hold on all of them).
PLAN_DIGESTS = {"AuthenticAMD-AVX2": "74d78358148f5b47", "AuthenticAMD-AVX512": "8b25ef61d9110317"}
ROLLOUT_DIGESTS = {"AuthenticAMD-AVX2": "694f9ce78f1b42da", "AuthenticAMD-AVX512": "90cbf11751a6bf0f"}

FROZEN_PLAN = {"digest": PLAN_DIGESTS.get(_cpu_family()), "mean_sum": 16.69780731201172, "std_sum": 147.81851196289062,
               "cost": [106.68394470214844, 106.65375518798828, 125.34286499023438, 107.20360565185547,
                        106.84182739257812, 126.53180694580078]}
FROZEN_ROLLOUT = {"digest": ROLLOUT_DIGESTS.get(_cpu_family()), "action_abs_sum": 107.1368408203125, "cost_sum": 1391.3692626953125}


def test_plan_outcome_is_frozen(smoke_model):
    spec = Bounded(-2.0, 2.0, shape=(10,))
    planner = LatentCEMPlanner.from_world_model(smoke_model, action_spec=spec, planning_horizon=5, optim_steps=3,
                                                num_candidates=16, top_k=4, seed=7)
    td = _frames(3, seed=11)
    with torch.inference_mode():
        z, g = smoke_model.encode(td["pixels"]), smoke_model.encode(td["goal", "pixels"])
    warm = 0.1 * torch.arange(3 * 5 * 10, dtype=torch.float32).reshape(3, 5, 10).sin()
    mean, std, cost = planner.plan(z, g)
    mean2, std2, cost2 = planner.plan(z, g, init_mean=warm, init_std=torch.full_like(warm, 0.5))
    got = {"digest": _digest(mean, std, cost, mean2, std2, cost2), "mean_sum": float(mean.sum() + mean2.sum()),
           "std_sum": float(std.sum() + std2.sum()), "cost": cost.tolist() + cost2.tolist()}
    assert got["mean_sum"] == pytest.approx(FROZEN_PLAN["mean_sum"], rel=1e-5)
    assert got["std_sum"] == pytest.approx(FROZEN_PLAN["std_sum"], rel=1e-5)
    assert got["cost"] == pytest.approx(FROZEN_PLAN["cost"], rel=1e-5)
    if FROZEN_PLAN["digest"] is not None:
        assert got["digest"] == FROZEN_PLAN["digest"]


def test_receding_horizon_rollout_is_frozen(smoke_model):
    # 2 envs, replan every 2 of 5 blocks, 7 steps; env 1 is reset (is_init) at step 4: warm starts,
    # partial replans (one env only) and the block bookkeeping all enter the digest.
    planner = LatentCEMPlanner.from_world_model(smoke_model, planning_horizon=5, optim_steps=2, num_candidates=16,
                                                top_k=4, replan_every=2, seed=3)
    frames = [_frames(2, seed=100 + t) for t in range(7)]
    td = frames[0].clone()
    td["is_init"] = torch.tensor([[True], [True]])
    actions, costs, means = [], [], []
    for t in range(7):
        td = planner(td)
        actions.append(td["action"].clone())
        costs.append(td["planner", "cost"].clone())
        means.append(td["planner", "mean"].clone())
        nxt = frames[(t + 1) % 7].clone()
        for key in (("planner", "mean"), ("planner", "std"), ("planner", "remaining"), ("planner", "cost")):
            nxt[key] = td[key]
        nxt["is_init"] = torch.tensor([[False], [t == 3]])
        td = nxt
    got = {"digest": _digest(*actions, *costs, *means), "action_abs_sum": float(torch.stack(actions).abs().sum()),
           "cost_sum": float(torch.stack(costs).sum())}
    assert got["action_abs_sum"] == pytest.approx(FROZEN_ROLLOUT["action_abs_sum"], rel=1e-5)
    assert got["cost_sum"] == pytest.approx(FROZEN_ROLLOUT["cost_sum"], rel=1e-5)
    if FROZEN_ROLLOUT["digest"] is not None:
        assert got["digest"] == FROZEN_ROLLOUT["digest"]
