"""World-model modules: the planning protocol (``LatentWorldModel``), the world models by name
(``WORLD_MODELS``), encoders, projector, action encoder, AdaLN predictor, LeWorldModel, the frozen-encoder
baseline, LeWM import."""

from .action_encoders import ActionEncoder
from .encoders import CNNEncoder, MLPProjector, ViTEncoder
from .frozen_encoder import FrozenEncoderConfig, FrozenEncoderWorldModel
from .lewm_checkpoint import (LeWMCheckpointError, convert_lewm_state_dict, load_lewm_world_model,
                              to_lewm_state_dict, world_model_config_from_lewm)
from .predictors import AdaLNBlock, ARPredictor, CausalAttention
from .protocol import LatentWorldModel, check_latent_world_model
from .registry import WORLD_MODELS, register_world_model, world_model_class, world_model_name
from .utils import eval_mode, module_device
from .world_model import PRESETS, LatentPredictor, LeWorldModel, PixelEncoder, WorldModelConfig, world_model_config

__all__ = [
    "ActionEncoder", "CNNEncoder", "MLPProjector", "ViTEncoder", "AdaLNBlock", "ARPredictor", "CausalAttention",
    "PRESETS", "LatentPredictor", "LeWorldModel", "PixelEncoder", "WorldModelConfig", "world_model_config",
    "LeWMCheckpointError", "convert_lewm_state_dict", "load_lewm_world_model", "to_lewm_state_dict",
    "world_model_config_from_lewm", "eval_mode", "module_device",
    "LatentWorldModel", "check_latent_world_model", "WORLD_MODELS", "register_world_model", "world_model_class",
    "world_model_name", "FrozenEncoderConfig", "FrozenEncoderWorldModel",
]
