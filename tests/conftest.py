"""Test-suite setup: MuJoCo's EGL backend before anything imports mujoco; deterministic, 1-2 threads; the
recipes in process, one smoke dataset and one smoke checkpoint per test run (session fixtures)."""

import aniso_envs  # noqa: F401  (first: it defaults MUJOCO_GL=egl before a test module imports mujoco)
import importlib.util
from pathlib import Path
from typing import Any

import pytest
import torch


@pytest.fixture(autouse=True)
def _seed_torch():
    torch.manual_seed(0)
    yield


def pytest_collection_modifyitems(config, items):
    # Tests marked `cuda` (tests/cuda/) run where torch sees a CUDA GPU and are skipped elsewhere
    # (CUDA_VISIBLE_DEVICES= hides every GPU).
    skip_cuda = pytest.mark.skipif(not torch.cuda.is_available(),
                                   reason="needs a CUDA GPU (torch.cuda.is_available() is False)")
    for item in items:
        if item.get_closest_marker("cuda") is not None:
            item.add_marker(skip_cuda)


# ---- the recipes in this process, and one smoke dataset and checkpoint per test run ------------------
ROOT = Path(__file__).resolve().parents[1]


class Recipes:
    """The recipes of ``recipes/`` run in this process: hydra's ``compose`` API, then the recipe's ``main``.

    ``main(name, overrides)`` is ``python recipes/<name>.py <overrides>`` without the interpreter start,
    the imports and hydra's run-dir record (``@hydra.main`` passes a given config straight to the
    function); tests about the command line itself, signals or torchrun keep a subprocess.
    """

    def __init__(self) -> None:
        self._modules: dict[str, Any] = {}

    def module(self, name: str):
        """``recipes/<name>.py`` imported as a module (once per test run)."""
        if name not in self._modules:
            spec = importlib.util.spec_from_file_location(f"recipe_{name}", ROOT / "recipes" / f"{name}.py")
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            self._modules[name] = module
        return self._modules[name]

    def compose(self, name: str, overrides: list[str] = ()):
        """The recipe's hydra config with ``overrides`` (as on the command line)."""
        from hydra import compose, initialize_config_dir

        with initialize_config_dir(config_dir=str(ROOT / "recipes" / "configs"), version_base=None):
            return compose(config_name=name, overrides=list(overrides))

    def main(self, name: str, overrides: list[str] = ()):
        return self.module(name).main(self.compose(name, overrides))


@pytest.fixture(scope="session")
def recipes() -> Recipes:
    return Recipes()


@pytest.fixture(scope="session")
def smoke_data(tmp_path_factory) -> Path:
    """A complete 12-episode TwoRoom dataset at 32 px (the smoke preset's, seed 3072), collected once per run.

    Read-only for the tests: a test that changes a dataset copies it first."""
    from aniso_rl.data import collect_dataset
    from aniso_rl.data.collection import reference_env_kwargs

    out = tmp_path_factory.mktemp("smoke_data") / "tworoom_32px_12ep"
    collect_dataset("tworoom", out, episodes=12, resolution=32, workers=1, seed=3072, progress=False,
                    backend="gymnasium", env_kwargs=reference_env_kwargs("tworoom"))
    return out


@pytest.fixture(scope="session")
def smoke_checkpoint(tmp_path_factory, smoke_data, recipes) -> Path:
    """``model.pt`` of one smoke run of recipes/train_lewm.py on ``smoke_data`` (TwoRoom, kappa 2, 6 steps,
    split seed 3072, validation fraction 0.2), trained once per run in this process, not evaluated.

    Read-only for the tests (its run dir also holds checkpoint.pt and result.json)."""
    out = tmp_path_factory.mktemp("smoke_run")
    recipes.module("train_lewm").train(recipes.compose("train_lewm", [
        "preset=smoke", "workers=1", "evaluate=false", "logger=none", f"data_dir={smoke_data}", f"out_dir={out}"]))
    return out / "model.pt"
