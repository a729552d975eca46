"""Test-suite setup: MuJoCo's EGL backend before anything imports mujoco; deterministic, 1-2 threads."""

import aniso_envs  # noqa: F401  (first: it defaults MUJOCO_GL=egl before a test module imports mujoco)
import pytest
import torch


@pytest.fixture(autouse=True)
def _seed_torch():
    torch.manual_seed(0)
    yield


def pytest_collection_modifyitems(config, items):
    if torch.cuda.is_available():
        return
    skip_gpu = pytest.mark.skip(reason="needs CUDA")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip_gpu)
