"""The goal costs sit below the envs and the planners: no import circle between them, one class each."""

import subprocess
import sys


def _run(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_the_latent_env_imports_without_the_planners():
    # the latent env takes its costs from aniso_rl.goal_costs, below both (tests/test_architecture.py: the layers)
    code = ("import sys, aniso_rl.envs.model_based as m; "
            "print(m.TerminalGoalCost.__module__, any(k.startswith('aniso_rl.planners') for k in sys.modules))")
    assert _run(code) == "aniso_rl.goal_costs False"


def test_the_costs_import_alone_and_are_the_same_classes_everywhere():
    code = ("import sys, aniso_rl.goal_costs as c; "
            "alone = not any(k.startswith(('aniso_rl.envs', 'aniso_rl.planners')) for k in sys.modules); "
            "import aniso_rl.planners as p, aniso_rl.planners.costs as pc, aniso_rl.envs as e; "
            "same = all(getattr(p, n) is getattr(pc, n) is getattr(c, n) for n in c.__all__); "
            "print(alone, same, e.LatentWorldModelEnv is p.LatentWorldModelEnv)")
    assert _run(code) == "True True True"
