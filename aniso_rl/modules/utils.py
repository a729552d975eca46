"""``nn.Module`` helpers shared by the planners, the latent env and the evaluation: a module's eval mode
for a block (:func:`eval_mode`) and its device (:func:`module_device`). Both take any world model
(:class:`~aniso_rl.modules.LatentWorldModel`): an object that is not an ``nn.Module`` has no mode to switch
and is on the CPU."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import nn

__all__ = ["eval_mode", "module_device"]


@contextlib.contextmanager
def eval_mode(module: nn.Module) -> Iterator[nn.Module]:
    """Run ``module`` (and its children) in eval mode inside the block, restoring its mode afterwards.

    Restores the modes exactly, also where children were in another mode than their parent (each
    module's ``training`` flag is saved, not only the root's). An object that is not an ``nn.Module`` is
    yielded unchanged.

    Example:
        >>> net = nn.Sequential(nn.Linear(4, 8), nn.BatchNorm1d(8)).train()
        >>> with eval_mode(net):
        ...     out = net(torch.randn(1, 4))  # one row: a train-mode BatchNorm would raise
        >>> net.training, net[1].training
        (True, True)
    """
    if not isinstance(module, nn.Module):
        yield module
        return
    modes = [(m, m.training) for m in module.modules()]
    module.eval()
    try:
        yield module
    finally:
        for m, training in modes:
            m.training = training


def module_device(module: nn.Module) -> torch.device:
    """Device of a module's first parameter or buffer (CPU for a module with neither, and for an object
    that is not an ``nn.Module``).

    Example:
        >>> module_device(nn.Linear(2, 2)), module_device(nn.ReLU()), module_device(object())
        (device(type='cpu'), device(type='cpu'), device(type='cpu'))
    """
    if not isinstance(module, nn.Module):
        return torch.device("cpu")
    for t in module.parameters():
        return t.device
    for t in module.buffers():
        return t.device
    return torch.device("cpu")
