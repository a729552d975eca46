"""World-model modules: encoders, projector, action encoder, AdaLN predictor, LeWorldModel, LeWM import."""

from .action_encoders import ActionEncoder
from .encoders import CNNEncoder, MLPProjector, ViTEncoder
from .lewm_checkpoint import (LeWMCheckpointError, convert_lewm_state_dict, load_lewm_world_model,
                              to_lewm_state_dict, world_model_config_from_lewm)
from .predictors import AdaLNBlock, ARPredictor, CausalAttention
from .utils import eval_mode, module_device
from .world_model import PRESETS, LatentPredictor, LeWorldModel, PixelEncoder, WorldModelConfig, world_model_config

__all__ = [
    "ActionEncoder", "CNNEncoder", "MLPProjector", "ViTEncoder", "AdaLNBlock", "ARPredictor", "CausalAttention",
    "PRESETS", "LatentPredictor", "LeWorldModel", "PixelEncoder", "WorldModelConfig", "world_model_config",
    "LeWMCheckpointError", "convert_lewm_state_dict", "load_lewm_world_model", "to_lewm_state_dict",
    "world_model_config_from_lewm", "eval_mode", "module_device",
]
