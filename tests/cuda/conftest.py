"""The CUDA tests (marked ``cuda``: tests/conftest.py skips them where torch sees no GPU).

Each runs on ``cuda:0`` what the CPU tests check on the CPU, and compares with the CPU where both compute
the same thing: the envs always step on the CPU, the model runs on the GPU. This folder is no package: a
package named ``cuda`` would shadow NVIDIA's ``cuda-bindings`` (``torch.cuda`` imports ``cuda.bindings``
where it is installed). The helpers live in ``cuda_helpers.py``.
"""

from __future__ import annotations

import pytest
import torch


@pytest.fixture
def cuda_device() -> torch.device:
    return torch.device("cuda", 0)
