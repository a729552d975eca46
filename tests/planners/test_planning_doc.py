"""docs/planning.md's code runs as written: the named budgets, iCEM on two envs, and a planner written by
subclassing LatentMPCPlanner with only its optimiser."""

import re
from pathlib import Path

import torch

DOC = Path(__file__).resolve().parents[2] / "docs" / "planning.md"


def test_the_planning_doc_examples_run_and_plan():
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) == 2
    scope: dict = {}
    for block in blocks:
        exec(compile(block, str(DOC), "exec"), scope)
    plan, cost = scope["plan"], scope["cost"]  # the last block's: MyPlanner's plan of the two envs
    assert plan.shape[:2] == (2, 5) and torch.isfinite(plan).all() and cost.shape == (2,) and torch.isfinite(cost).all()
    assert plan.shape[-1] == scope["mine"].action_dim
    assert (scope["cem"].num_candidates, scope["cem"].top_k, scope["cem"].optim_steps) == (300, 30, 30)
