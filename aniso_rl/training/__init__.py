"""Training: optimiser groups and schedule, the loop with checkpoint/resume, gradient all-reduce."""

from .checkpoints import load_checkpoint, save_checkpoint
from .optim import make_optimizer, warmup_cosine_factor, warmup_cosine_schedule
from .setup import make_lewm_loss, make_optimization, make_regularizer, make_world_model, training_steps
from .trainer import Trainer, all_reduce_gradients

__all__ = [
    "load_checkpoint", "save_checkpoint", "make_optimizer", "warmup_cosine_factor", "warmup_cosine_schedule",
    "Trainer", "all_reduce_gradients", "make_lewm_loss", "make_optimization", "make_regularizer",
    "make_world_model", "training_steps",
]
