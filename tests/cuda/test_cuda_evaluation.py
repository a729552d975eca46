"""Evaluation with the envs on the CPU and the model on the GPU (TwoRoom, the session's smoke checkpoint, 2 pairs,
1 CEM iteration)."""

from __future__ import annotations

import json

import pytest

from aniso_rl.eval import (CEMConfig, EvaluationConfig, evaluate_checkpoint, evaluate_planning, evaluation_setup,
                           make_planner)

pytestmark = pytest.mark.cuda

CONFIG = EvaluationConfig(num_pairs=2, num_envs=2, parallel=False, precision="fp32", media_episodes=0,
                          cem=CEMConfig(num_candidates=16, top_k=4, optim_steps=1, planning_horizon=5, replan_every=5))


def test_evaluate_checkpoint_on_cuda(cuda_device, smoke_checkpoint, smoke_data, tmp_path):
    gpu = evaluate_checkpoint(smoke_checkpoint, smoke_data, CONFIG, env_name="tworoom", out_dir=tmp_path / "gpu",
                              device=cuda_device)
    assert json.loads((tmp_path / "gpu" / "evaluation.json").read_text())["num_pairs"] == 2
    assert gpu["num_pairs"] == 2 and len(gpu["per_pair"]) == 2 and 0.0 <= gpu["success_rate"] <= 1.0
    # The random baseline runs on the CPU whatever the planner's device: the CPU evaluation's episodes exactly.
    cpu = evaluate_checkpoint(smoke_checkpoint, smoke_data, CONFIG, env_name="tworoom", out_dir=tmp_path / "cpu")
    assert [p["pair"] for p in gpu["per_pair"]] == [p["pair"] for p in cpu["per_pair"]]
    assert gpu["random"]["per_pair_success"] == cpu["random"]["per_pair_success"]


def test_the_planner_gets_gpu_tensors_from_the_cpu_envs(cuda_device, smoke_checkpoint, smoke_data):
    setup = evaluation_setup(smoke_checkpoint, smoke_data, CONFIG, env_name="tworoom", device=cuda_device)
    assert next(setup.model.parameters()).device == cuda_device
    planner = make_planner(setup.model, CONFIG)
    seen = []
    planner.register_forward_pre_hook(lambda module, args: seen.append(args[0].get("pixels").device.type))
    result = evaluate_planning(planner, setup.pairs, primer=planner.make_primer(), progress=False, **setup.common)
    assert seen and set(seen) == {cuda_device.type}  # the collector moved each step's observations to the model
    assert result["frames"].device.type == "cpu" and result["success"].shape == (2,)
    assert bool((result["frames"].flatten(1).float().std(1) > 0).all())  # the CPU envs rendered the episodes
