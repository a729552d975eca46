"""SIGReg and Lambda-Reg on the GPU equal the CPU's to float tolerance: same embeddings, same seeded
directions (drawn on the CPU for every device), values and gradients; under bf16 autocast they stay fp32."""

from __future__ import annotations

import copy

import pytest
import torch

from aniso_rl.training import make_regularizer

pytestmark = pytest.mark.cuda


def _regularizer(kappa: float):
    reg = make_regularizer(kappa, 32, num_directions=256, seed=5)
    if kappa > 1:
        with torch.no_grad():  # a target away from the identity, inside the kappa box (half-width 0.347)
            reg.target.alpha.copy_(torch.linspace(-0.3, 0.3, 32))
    return reg


@pytest.mark.parametrize("kappa", [1.0, 2.0])
def test_regularizer_on_cuda_equals_the_cpu(cuda_device, kappa):
    cpu = _regularizer(kappa)
    gpu = copy.deepcopy(cpu).to(cuda_device)
    assert torch.equal(gpu.directions(32, step=7, device=cuda_device).cpu(), cpu.directions(32, step=7))
    z = torch.randn(4, 128, 32, generator=torch.Generator().manual_seed(0))
    z_cpu, z_gpu = z.clone().requires_grad_(), z.to(cuda_device).requires_grad_()
    value_cpu, value_gpu = cpu(z_cpu, step=7), gpu(z_gpu, step=7)
    assert value_gpu.device == cuda_device and value_gpu.dtype == torch.float32
    assert float(value_gpu.detach()) == pytest.approx(float(value_cpu.detach()), rel=1e-4)
    value_cpu.backward()
    value_gpu.backward()
    torch.testing.assert_close(z_gpu.grad.cpu(), z_cpu.grad, rtol=1e-3, atol=1e-6)
    if kappa > 1:
        torch.testing.assert_close(gpu.target.alpha.grad.cpu(), cpu.target.alpha.grad, rtol=1e-3, atol=1e-6)
    # bf16 autocast around it (as in training): the statistic is computed in fp32 all the same
    with torch.no_grad(), torch.autocast(cuda_device.type, dtype=torch.bfloat16):
        value_autocast = gpu(z.to(cuda_device), step=7)
    assert value_autocast.dtype == torch.float32
    assert float(value_autocast) == pytest.approx(float(value_cpu.detach()), rel=1e-4)


def test_the_step_buffer_seeds_the_same_directions_on_both_devices(cuda_device):
    """Training mode: each call uses the ``step`` buffer and increments it, on either device alike."""
    cpu = _regularizer(2.0).train()
    gpu = copy.deepcopy(cpu).to(cuda_device)
    z = torch.randn(4, 64, 32, generator=torch.Generator().manual_seed(1))
    for _ in range(3):
        assert float(gpu(z.to(cuda_device))) == pytest.approx(float(cpu(z)), rel=1e-4)
    assert int(gpu.step) == int(cpu.step) == 3
