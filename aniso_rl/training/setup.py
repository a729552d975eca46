"""Small ``make_*`` builders that recipes call with values from their (hydra) configs.

They take explicit keyword arguments only, so they are tested like the rest of the library and a user
can build the same objects without hydra.
"""

from __future__ import annotations

import dataclasses

import torch

from ..validation import as_int, as_real
from ..modules import LatentWorldModel, LeWorldModel, world_model_class, world_model_config
from ..objectives import LambdaReg, LeWMLoss, SIGReg
from .optim import make_optimizer, warmup_cosine_schedule

__all__ = ["make_world_model", "make_regularizer", "make_lewm_loss", "make_optimization", "training_steps",
           "check_train_settings"]


# What the env decides, not the architecture: the action-block size and the predictor's context.
_ENV_FIELDS = ("action_dim", "history")


def make_world_model(
    preset: str = "paper", *, action_dim: int, frameskip: int = 5, history: int = 3, device="cpu",
    name: str = "lewm", **architecture
) -> LatentWorldModel:
    """World model ``name`` for an env with ``action_dim``-D raw actions (blocks of ``frameskip``).

    Args:
        preset: the architecture to start from (``"paper"``, ``"cpu"``, ``"smoke"``): the fields of
            :data:`~aniso_rl.modules.PRESETS` that the model's configuration has.
        action_dim, frameskip: the predictor sees blocks of ``action_dim * frameskip`` values.
        history: the predictor's context (positional slots).
        device: where the model goes.
        name: the world model, a key of :data:`~aniso_rl.modules.WORLD_MODELS` (``"lewm"``,
            ``"frozen_encoder"``); an unknown name is a ``ValueError`` listing them.
        **architecture: any other field of the model's configuration (``config_class``: for ``"lewm"`` the
            :class:`~aniso_rl.modules.WorldModelConfig` fields, ``"frozen_encoder"`` adds ``encoder_seed``),
            replacing the preset's; a field the model does not have is a ``ValueError`` naming its fields.
            The recipes pass their whole ``preset.model`` node (``name`` and every field):
            ``make_world_model(action_dim=..., **OmegaConf.to_container(cfg.preset.model, resolve=True))``.
            Counts must be integers (``latent_dim=48.0`` is refused).

    Example:
        >>> make_world_model("smoke", action_dim=2, latent_dim=48).config.latent_dim
        48
        >>> model = make_world_model("smoke", action_dim=2, name="frozen_encoder", encoder_seed=3)
        >>> type(model).__name__, model.config.encoder_seed
        ('FrozenEncoderWorldModel', 3)
        >>> make_world_model("smoke", action_dim=2, encoder_seed=3)
        Traceback (most recent call last):
        ...
        ValueError: unknown world-model fields ['encoder_seed'] of 'lewm' (LeWorldModel); its architecture fields are ['action_conv_dim', 'action_hidden', 'cnn_depth', 'cnn_width', 'dropout', 'encoder', 'encoder_depth', 'encoder_dim', 'encoder_heads', 'encoder_mlp_dim', 'image_size', 'latent_dim', 'patch_size', 'predictor_depth', 'predictor_dim_head', 'predictor_heads', 'predictor_mlp_dim', 'projector_hidden']
    """
    cls = world_model_class(name)
    fields = {f.name: f for f in dataclasses.fields(cls.config_class)}
    # action_dim / history in `architecture` cannot happen: Python binds them to the named arguments (or
    # raises "got multiple values for keyword argument" when a config node repeats them).
    unknown = sorted(set(architecture) - set(fields))
    if unknown:
        raise ValueError(f"unknown world-model fields {unknown} of {name!r} ({cls.__name__}); its architecture "
                         f"fields are {sorted(set(fields) - set(_ENV_FIELDS))}")
    may_be_zero = getattr(cls.config_class, "may_be_zero", frozenset())
    checked = {}
    for key, value in architecture.items():
        kind = type(fields[key].default)
        # hydra passes what the command line says: 48.0 or "48" must not reach nn.Linear
        checked[key] = (as_int(key, value, low=0 if key in may_be_zero else 1) if kind is int else
                        as_real(key, value) if kind is float else value)
    base = dataclasses.asdict(world_model_config(preset))
    cfg = cls.config_class(**{
        **{k: v for k, v in base.items() if k in fields},
        "action_dim": as_int("action_dim", action_dim, low=1) * as_int("frameskip", frameskip, low=1),
        "history": as_int("history", history, low=1), **checked})
    return cls(cfg).to(device)


def make_regularizer(
    kappa: float, latent_dim: int, *, num_directions: int = 1024, seed: int = 0, process_group=None
) -> SIGReg:
    """kappa = 1: LeWM's ``SIGReg``; kappa > 1: AnisoWM's ``LambdaReg`` (same statistic, same directions)."""
    kappa = as_real("kappa", kappa, low=1.0)
    if kappa == 1:
        return SIGReg(num_directions=num_directions, seed=seed, process_group=process_group)
    return LambdaReg(latent_dim, kappa, num_directions=num_directions, seed=seed, process_group=process_group)


def make_lewm_loss(
    model: LeWorldModel, *, kappa: float, coeff: float = 0.09, num_directions: int = 1024, seed: int = 0,
    process_group=None, open_loop_steps: int = 0, open_loop_coeff: float = 1.0, open_loop_stop_gradient: bool = False,
) -> LeWMLoss:
    """LeWM's loss (kappa 1) or AnisoWM's (kappa > 1); ``open_loop_steps`` > 0 adds the open-loop rollout
    term (:class:`~aniso_rl.objectives.LeWMLoss`; 0: LeWM's loss exactly)."""
    reg = make_regularizer(kappa, model.latent_dim, num_directions=num_directions, seed=seed,
                           process_group=process_group)
    device = next(model.parameters()).device
    return LeWMLoss(model, reg.to(device), coeff=coeff, open_loop_steps=open_loop_steps,
                    open_loop_coeff=open_loop_coeff, open_loop_stop_gradient=open_loop_stop_gradient)


def training_steps(
    *, num_clips: int, batch_size: int, epochs: float | None, steps: int | None, schedule_epochs: float | None
) -> tuple[int, int]:
    """(steps to run, scheduler horizon). ``steps`` wins over ``epochs``; the horizon defaults to the run.

    LeWM: an epoch is every clip once (``num_clips / batch_size`` steps); the schedule spans 100
    epochs while training stops after 10 (AnisoWM: 15).
    """
    per_epoch = max(1, num_clips // batch_size)
    if steps is None:
        if epochs is None:
            raise ValueError("give train.steps or train.epochs")
        steps = int(round(epochs * per_epoch))
    horizon = steps if schedule_epochs is None else int(round(schedule_epochs * per_epoch))
    if steps <= 0:
        raise ValueError(f"the run has {steps} steps")
    return int(steps), max(int(horizon), int(steps))


def make_optimization(
    loss: LeWMLoss, *, total_steps: int, lr: float = 5e-5, weight_decay: float = 1e-3, warmup_fraction: float = 0.01,
    adam_eps: float = 1e-8,
) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LRScheduler]:
    """AdamW (model: weight decay; target logits: 0, clipped after every step) + warmup/cosine."""
    opt = make_optimizer(loss.model_parameters(), loss.target_parameters(), lr=lr, weight_decay=weight_decay,
                         eps=adam_eps)
    loss.attach(opt)  # the loss owns the clipping hook
    return opt, warmup_cosine_schedule(opt, total_steps, warmup_fraction)


def check_train_settings(
    *, batch_size, steps, epochs, lr, weight_decay, warmup_fraction, grad_clip, num_frames, val_fraction,
    log_every, checkpoint_every, world: int = 1,
) -> None:
    """Validate a run's training settings before any work (names as in the recipes' ``preset.train``)."""
    b = as_int("batch_size", batch_size, low=1)
    if b % world:
        raise ValueError(f"batch_size {b} is not divisible by the {world} ranks")
    if b // world < 2:
        raise ValueError(f"batch_size {b} leaves {b // world} clip(s) per rank: SIGReg needs N >= 2 per time step")
    if steps is None and epochs is None:
        raise ValueError("give train.steps or train.epochs")
    if steps is not None:
        as_int("steps", steps, low=1)
    if epochs is not None:
        as_real("epochs", epochs, low=0.0, low_inclusive=False)
    as_real("lr", lr, low=0.0, low_inclusive=False)
    as_real("weight_decay", weight_decay, low=0.0)
    as_real("warmup_fraction", warmup_fraction, low=0.0, high=1.0)
    if grad_clip is not None:
        as_real("grad_clip", grad_clip, low=0.0, low_inclusive=False)
    as_int("num_frames", num_frames, low=2)  # teacher forcing predicts frames 2..T from 1..T-1
    as_real("val_fraction", val_fraction, low=0.0, high=1.0)
    as_int("log_every", log_every, low=1)
    as_int("checkpoint_every", checkpoint_every, low=1)
