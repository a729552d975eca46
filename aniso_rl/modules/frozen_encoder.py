"""A DINO-WM-style frozen-feature baseline: LeWM whose encoder backbone is frozen at a seeded random draw.

Shape letters: B batch, T frames, S image side, E backbone width (``encoder_dim``), D latent dim.

DINO-WM (Zhou et al., 2024) plans in the features of a frozen pretrained encoder (DINOv2) and trains
only what comes after it. The library has no pretrained weights; the controlled version of that question
("how much does learning the encoder end to end matter?") is LeWM's own architecture whose backbone
(the ViT or CNN, pixels [.., 3, S, S] -> [.., E], before the projector) is drawn once from
``encoder_seed`` and never trained: a random CNN (the cpu / smoke presets) or a random ViT (the paper
preset). The projector, the action encoder and the predictor train with LeWM's loss
(:class:`~aniso_rl.objectives.LeWMLoss`: prediction + SIGReg / Lambda-Reg on the projector's output, which
can still collapse without the regulariser).

Invariants:

* the backbone's parameters have ``requires_grad=False`` and are left out of the optimiser
  (``LeWMLoss.model_parameters`` lists the trainable parameters only): no gradient, Adam moment or weight
  decay ever touches them, so after any number of training steps they equal their initial values bit for bit;
* the backbone is a function of the architecture and ``encoder_seed`` alone: it is drawn under a forked
  RNG seeded with ``encoder_seed``, so the global RNG, and with it the initialisation of the trainable
  parts, is that of a :class:`~aniso_rl.modules.LeWorldModel` built from the same global seed;
* the backbone stays in eval mode whatever ``train()`` says (a frozen feature extractor; neither backbone
  holds dropout or BatchNorm, so this changes no number today and keeps a future one frozen).

``model.pt`` records it as ``"frozen_encoder"`` with its configuration (``encoder_seed`` included) and all
its weights, the frozen ones too: loading does not redraw them.

Example:
    >>> import torch
    >>> from dataclasses import asdict
    >>> from aniso_rl.modules import world_model_config
    >>> cfg = FrozenEncoderConfig(**asdict(world_model_config("smoke")), encoder_seed=7)
    >>> model, again = FrozenEncoderWorldModel(cfg), FrozenEncoderWorldModel(cfg)
    >>> all(torch.equal(a, b) for a, b in zip(model.backbone.parameters(), again.backbone.parameters()))
    True
    >>> any(p.requires_grad for p in model.backbone.parameters()), model.train().backbone.training
    (False, False)
    >>> model.encode(torch.randn(2, 3, 32, 32)).shape
    torch.Size([2, 32])
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import ClassVar

import torch
from torch import nn

from .config import WorldModelConfig
from .world_model import LeWorldModel, make_backbone

__all__ = ["FrozenEncoderConfig", "FrozenEncoderWorldModel"]


@dataclass(frozen=True)
class FrozenEncoderConfig(WorldModelConfig):
    """:class:`~aniso_rl.modules.WorldModelConfig` plus ``encoder_seed``, the seed of the frozen backbone's draw."""

    encoder_seed: int = 0

    may_be_zero: ClassVar[frozenset[str]] = frozenset({"encoder_seed"})


class FrozenEncoderWorldModel(LeWorldModel):
    """LeWM's world model with a frozen, randomly initialised encoder backbone (see the module docstring).

    Args:
        config: a :class:`FrozenEncoderConfig`; a plain :class:`~aniso_rl.modules.WorldModelConfig` is
            taken with ``encoder_seed=0``.
        **keys: the TensorDict keys of :class:`~aniso_rl.modules.LeWorldModel`.

    A :class:`~aniso_rl.modules.LatentWorldModel` like LeWM (the same ``encode`` / ``rollout``) and trained
    by the same :class:`~aniso_rl.objectives.LeWMLoss`.
    """

    config_class: ClassVar[type[WorldModelConfig]] = FrozenEncoderConfig

    def __init__(self, config: WorldModelConfig | None = None, **keys):
        if config is None:
            config = FrozenEncoderConfig()
        elif type(config) is WorldModelConfig:
            config = FrozenEncoderConfig(**asdict(config))
        elif not isinstance(config, FrozenEncoderConfig):
            raise TypeError(f"FrozenEncoderWorldModel takes a FrozenEncoderConfig, got {type(config).__name__}")
        super().__init__(config, **keys)
        with torch.random.fork_rng(devices=[]):  # the global RNG stream is LeWorldModel's
            torch.manual_seed(config.encoder_seed)
            drawn = make_backbone(config)
        with torch.no_grad():
            for frozen, value in zip(self.backbone.parameters(), drawn.parameters(), strict=True):
                frozen.copy_(value)
        self.backbone.requires_grad_(False)
        self.backbone.eval()

    @property
    def backbone(self) -> nn.Module:
        """The frozen backbone: pixels [.., 3, S, S] -> [.., E] (``encoder.module.backbone``)."""
        return self.encoder.module.backbone

    def train(self, mode: bool = True) -> "FrozenEncoderWorldModel":
        """``nn.Module.train``, the backbone left in eval mode."""
        super().train(mode)
        self.backbone.eval()
        return self

    def parameter_counts(self) -> dict[str, int]:
        """:meth:`LeWorldModel.parameter_counts <aniso_rl.modules.LeWorldModel.parameter_counts>` plus
        ``trainable`` (all but the frozen backbone)."""
        trainable = sum(p.numel() for p in self.parameters() if p.requires_grad)
        return {**super().parameter_counts(), "trainable": trainable}
