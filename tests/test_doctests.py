"""Every runnable example in the docstrings of aniso_rl and aniso_envs runs and prints what it claims.

Modules are discovered, not listed: a new module's examples are tested without touching this file.
"""

import doctest
import importlib
import pkgutil

import pytest

import aniso_envs
import aniso_rl


def _modules() -> list[str]:
    return sorted(m.name for pkg in (aniso_rl, aniso_envs) for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."))


MODULES = _modules()


def test_discovery_finds_the_packages():
    # a broken walk (e.g. a package without __init__) would otherwise pass with nothing tested
    assert {"aniso_rl.objectives.lambdareg", "aniso_rl.planners.cem", "aniso_envs.tworoom"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, report=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {name} failed"
