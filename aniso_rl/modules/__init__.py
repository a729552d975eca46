"""Modules: pixel encoders, projector, action encoder, AdaLN predictor and the LeWM world model."""

from .action_encoders import ActionEncoder
from .encoders import CNNEncoder, MLPProjector, ViTEncoder
from .predictors import AdaLNBlock, ARPredictor, CausalAttention
from .world_model import PRESETS, LatentPredictor, LeWorldModel, PixelEncoder, WorldModelConfig, world_model_config

__all__ = [
    "ActionEncoder", "CNNEncoder", "MLPProjector", "ViTEncoder", "AdaLNBlock", "ARPredictor", "CausalAttention",
    "PRESETS", "LatentPredictor", "LeWorldModel", "PixelEncoder", "WorldModelConfig", "world_model_config",
]
