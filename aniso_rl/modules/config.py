"""The world model's architecture: :class:`WorldModelConfig` and the named presets (``paper``, ``cpu``,
``smoke``).

Example:
    >>> cfg = world_model_config("smoke", action_dim=25)
    >>> cfg.latent_dim, cfg.action_dim, cfg == world_model_config("smoke")
    (32, 25, False)
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import ClassVar

__all__ = ["PRESETS", "WorldModelConfig", "world_model_config"]


@dataclass(frozen=True)
class WorldModelConfig:
    """Architecture hyper-parameters (the defaults are LeWM's paper configuration, ~18.0 M parameters)."""

    image_size: int = 224
    encoder: str = "vit"  # "vit" or "cnn"
    patch_size: int = 14
    encoder_dim: int = 192
    encoder_depth: int = 12
    encoder_heads: int = 3
    encoder_mlp_dim: int = 768
    cnn_width: int = 32
    cnn_depth: int = 4
    latent_dim: int = 192
    projector_hidden: int = 2048
    predictor_depth: int = 6
    predictor_heads: int = 16
    predictor_dim_head: int = 64
    predictor_mlp_dim: int = 2048
    dropout: float = 0.1
    history: int = 3
    action_dim: int = 10  # block size: frameskip 5 x 2-D actions (25 for Cube)
    action_hidden: int = 768
    action_conv_dim: int = 10

    #: integer fields that may be 0 (every other integer field must be positive): a subclass's seeds
    may_be_zero: ClassVar[frozenset[str]] = frozenset()

    def __post_init__(self):
        if self.encoder not in ("vit", "cnn"):
            raise ValueError(f"encoder must be 'vit' or 'cnn', got {self.encoder!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            zero_ok = f.name in self.may_be_zero
            if isinstance(value, int) and (value < 0 or value == 0 and not zero_ok):
                raise ValueError(f"{f.name} must be {'>= 0' if zero_ok else 'positive'}, got {value}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")


PRESETS: dict[str, WorldModelConfig] = {
    # LeWM exactly: ViT-Tiny/14 at 224 px, 6 x 16-head predictor with MLP 2048.
    "paper": WorldModelConfig(),
    # What trains in minutes on 2 CPU cores: a width-16 CNN at 64 px; a training step of 64 clips runs at
    # 679 images/s in fp32 on 2 cores of an AMD EPYC without AVX-512 (docs/performance.md).
    "cpu": WorldModelConfig(
        image_size=64, encoder="cnn", cnn_width=16, cnn_depth=4, latent_dim=128, projector_hidden=512,
        predictor_depth=3, predictor_heads=4, predictor_dim_head=32, predictor_mlp_dim=512, action_hidden=256,
    ),
    # Seconds per step: CI smoke runs.
    "smoke": WorldModelConfig(
        image_size=32, encoder="cnn", cnn_width=8, cnn_depth=3, latent_dim=32, projector_hidden=64,
        predictor_depth=1, predictor_heads=2, predictor_dim_head=16, predictor_mlp_dim=64, action_hidden=32,
        dropout=0.0,
    ),
}


def world_model_config(preset: str = "paper", **overrides) -> WorldModelConfig:
    """A preset's configuration with ``overrides`` (e.g. ``action_dim=25`` for Cube)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    return replace(PRESETS[preset], **overrides)
