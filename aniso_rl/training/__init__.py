"""Training: optimiser groups and schedule, the loop with checkpoint/resume, DDP, the model file."""

from .checkpoints import CorruptCheckpointError, load_checkpoint, save_checkpoint
from .distributed import DistributedContext, GlobalBatchNorm1d, setup_distributed, wrap_distributed
from .model_file import ModelFormatError, ModelMismatchError, ModelRecord, load_world_model, save_world_model
from .optim import make_optimizer, warmup_cosine_factor, warmup_cosine_schedule
from .setup import (check_train_settings, make_lewm_loss, make_optimization, make_regularizer, make_world_model,
                    training_steps)
from .trainer import ConfigMismatchError, Trainer

__all__ = [
    "CorruptCheckpointError", "load_checkpoint", "save_checkpoint", "make_optimizer", "warmup_cosine_factor",
    "warmup_cosine_schedule", "Trainer", "ConfigMismatchError", "make_lewm_loss", "make_optimization",
    "make_regularizer", "make_world_model", "training_steps", "DistributedContext", "GlobalBatchNorm1d",
    "setup_distributed", "wrap_distributed", "check_train_settings", "ModelMismatchError", "ModelFormatError",
    "ModelRecord", "load_world_model", "save_world_model",
]
