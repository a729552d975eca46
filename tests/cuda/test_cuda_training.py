"""Training on the GPU: a paper-preset step in bf16 autocast, and a 1-process NCCL DistributedDataParallel step."""

from __future__ import annotations

import math

import pytest
import torch
import torch.distributed as dist
from torch import nn

from aniso_rl.training import Trainer, make_lewm_loss, make_optimization, make_world_model

from cuda_helpers import clip_batch, flat_parameters

pytestmark = pytest.mark.cuda


def test_paper_preset_training_step_in_bf16_autocast(cuda_device):
    torch.manual_seed(0)
    model = make_world_model("paper", action_dim=2, frameskip=5, device=cuda_device)
    assert (model.config.encoder, model.config.patch_size, model.config.image_size) == ("vit", 14, 224)
    loss = make_lewm_loss(model, kappa=2.0)
    optimizer, scheduler = make_optimization(loss, total_steps=2, lr=1e-3)
    batch = clip_batch(4, 224, model.config.action_dim)
    trainer = Trainer(loss, optimizer, lambda: batch, 2, scheduler=scheduler, device=cuda_device, precision="bf16",
                      progress=False)
    assert trainer.compute_dtype == torch.bfloat16
    # the encoder's matmuls run in bf16 (CUDA autocast), the parameters stay fp32
    linear = next(m for m in model.encoder.module.backbone.modules() if isinstance(m, nn.Linear))
    seen = []
    handle = linear.register_forward_hook(lambda module, args, out: seen.append(out.dtype))
    before = flat_parameters(loss)
    metrics = trainer.train()
    handle.remove()
    after = flat_parameters(loss)
    assert trainer.step == 2 and seen and set(seen) == {torch.bfloat16}
    assert all(p.dtype == torch.float32 and p.device == cuda_device for p in loss.parameters())
    for key in ("loss_total", "loss_prediction", "loss_lambdareg", "grad_norm"):
        assert math.isfinite(metrics[key]), key
    assert bool(torch.isfinite(after).all())
    assert not torch.equal(before, after)  # the two steps trained


def ddp_training_steps(device: torch.device, backend: str, store) -> None:
    """Two steps of the smoke model under a 1-process group of ``backend``: the first step's loss equals the
    loss of the same step without a process group, and the parameters train."""
    assert not dist.is_initialized()
    dist.init_process_group(backend, init_method=f"file://{store}", rank=0, world_size=1)
    try:
        assert dist.get_backend() == backend
        losses, trained = [], []
        for group in (None, dist.group.WORLD):
            torch.manual_seed(0)  # the same initial model in both runs
            model = make_world_model("smoke", action_dim=2, frameskip=5, device=device)
            loss = make_lewm_loss(model, kappa=2.0, num_directions=32,
                                  process_group=None if group is None else "world")
            optimizer, scheduler = make_optimization(loss, total_steps=2, lr=1e-3)
            batch = clip_batch(8, 32, model.config.action_dim)
            trainer = Trainer(loss, optimizer, lambda batch=batch: batch, 2, scheduler=scheduler, device=device,
                              process_group=group, progress=False)
            before = flat_parameters(loss)
            first = trainer.train(num_steps=1)
            last = trainer.train()
            losses.append(first["loss_total"])
            assert math.isfinite(last["loss_total"])
            trained.append(not torch.equal(before, flat_parameters(loss)))
        assert trained == [True, True]
        # world size 1: DDP and the all-reduced regulariser compute the one-process objective
        assert losses[1] == pytest.approx(losses[0], rel=1e-5)
    finally:
        dist.destroy_process_group()


def test_one_process_nccl_ddp_step(cuda_device, tmp_path):
    ddp_training_steps(cuda_device, "nccl", tmp_path / "store")
