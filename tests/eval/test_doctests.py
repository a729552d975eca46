"""The runnable examples in the docstrings of the eval diagnostics run and print what they claim."""

import doctest
import importlib

import pytest

MODULES = ["aniso_rl.eval.ranking", "aniso_rl.eval.geometry", "aniso_rl.eval.plots", "aniso_rl.eval.tables",
           "aniso_rl.eval.protocol"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0
