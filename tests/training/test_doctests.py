"""The runnable examples in the docstrings of the logging and optimiser modules run and print what they claim."""

import doctest
import importlib

import pytest

MODULES = ["aniso_rl.training.loggers", "aniso_rl.training.optim"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0
