"""The runnable examples in the docstrings of the planner modules and the planning transforms run as written."""

import doctest
import importlib

import pytest

MODULES = ["aniso_rl.planners.latent_reset", "aniso_rl.planners.latent_env", "aniso_rl.envs.transforms"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0


def test_random_block_policy_example():
    from aniso_rl.eval import planning

    finder, runner = doctest.DocTestFinder(), doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    (test,) = finder.find(planning.RandomBlockPolicy, "RandomBlockPolicy", globs=vars(planning).copy())
    result = runner.run(test)
    assert result.attempted > 0 and result.failed == 0
