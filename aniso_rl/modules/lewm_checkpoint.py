"""Load LeWM's own checkpoints: its parameter layout converted to :class:`LeWorldModel`'s.

LeWM is trained by its reference code (``lucas-maes/le-wm``, class ``JEPA``) or by stable-worldmodel
(``stable_worldmodel.wm.lewm.LeWM``); both save ``model.state_dict()`` of the same module tree
(``weights.pt``, next to a ``config.json`` holding the hydra ``model`` node), and a Lightning
checkpoint of the same model nests it under ``"state_dict"`` with a ``model.`` prefix:

* ``encoder.*``: a HuggingFace ``ViTModel`` (``stable_pretraining.backbone.utils.vit_hf``, no pooler,
  no mask token): ``embeddings.{cls_token, position_embeddings, patch_embeddings.projection}``,
  ``encoder.layer.<i>.{layernorm_before, attention.attention.{query, key, value},
  attention.output.dense, layernorm_after, intermediate.dense, output.dense}``, ``layernorm``.
  Also read: the renamed layout of le-wm's ``load_weights.py`` (``encoder.layers.<i>.attention.q_proj``,
  ``o_proj``, ``mlp.fc1``, ``mlp.fc2``).
* ``predictor.*``: ``pos_embedding`` and ``transformer.{layers.<i>.{attn.{norm, to_qkv, to_out.0},
  mlp.net.{0, 1, 4}, adaLN_modulation.1}, norm}``.
* ``action_encoder.*``: ``patch_embed`` (the Conv1d), ``embed.{0, 2}``.
* ``projector.net.{0, 1, 3}`` and ``pred_proj.net.{0, 1, 3}`` (Linear, BatchNorm1d, -, Linear).

Ours differ in names only (the TensorDict wrappers add ``.module.``; the ViT fuses query, key and
value into one ``qkv`` Linear, concatenated in that order along the output dim, which is what our
attention splits): the same tensors, the same forward (tests/modules/test_lewm_checkpoint.py checks
it against a forward written from LeWM's names). One difference outside the weights: our predictor
applies its dropout to the input tokens in training mode, where LeWM's ``emb_dropout`` is 0; in
``eval()`` mode (planning, diagnostics) the two are the same function.

Example (a LeWM run's files; here a layout written from one of our models for the sake of the doctest):
    >>> from aniso_rl.modules import world_model_config
    >>> lewm_sd = to_lewm_state_dict(LeWorldModel(world_model_config("paper")).state_dict())
    >>> model = load_lewm_world_model(lewm_sd)  # or pass config=json.load(open("config.json"))
    >>> model.config.latent_dim, model.config.action_dim
    (192, 10)
"""

from __future__ import annotations

from collections.abc import Mapping

from torch import Tensor

from .config import WorldModelConfig
from .lewm_layout import (VIT_SIZES, LeWMCheckpointError, convert_state_dict_from_lewm, infer_config,
                          load_world_model_from_lewm, to_lewm_state_dict, world_model_config_from_lewm)
from .world_model import LeWorldModel

# The conversion is lewm_layout's (below world_model, the model class passed in): here for LeWorldModel.
__all__ = [
    "VIT_SIZES",
    "LeWMCheckpointError",
    "convert_lewm_state_dict",
    "infer_config",
    "load_lewm_world_model",
    "to_lewm_state_dict",
    "world_model_config_from_lewm",
]


def convert_lewm_state_dict(
    state_dict: Mapping, config: WorldModelConfig | Mapping | None = None, *, prefix: str | None = None
) -> dict[str, Tensor]:
    """A LeWM state_dict in :class:`LeWorldModel`'s layout, checked one-to-one against ``config``.

    Args:
        state_dict: LeWM's ``model.state_dict()`` (``weights.pt``), or a Lightning checkpoint holding it
            under ``"state_dict"`` (entries outside the model, e.g. ``sigreg.*``, are left out).
        config: the architecture: a :class:`WorldModelConfig`, the LeWM run's ``config.json`` mapping,
            or ``None`` to read it from the shapes (:func:`infer_config`).
        prefix: the model's key prefix; ``None`` detects ``""`` or ``"model."``.

    Returns:
        ``{name: tensor}`` for ``LeWorldModel(config).load_state_dict(..., strict=True)`` (the same
        tensors; only query / key / value are concatenated).

    Raises:
        LeWMCheckpointError: listing the LeWM entries without a counterpart, the entries of ours that
            nothing fills, the shapes that differ and the tensors given in both key layouts (the HF
            ``encoder.encoder.layer.<i>`` and the renamed ``encoder.layers.<i>`` of one layer); or,
            once the names map, naming each LeWM tensor (parameter or buffer) holding a NaN or inf.
    """
    return convert_state_dict_from_lewm(LeWorldModel, state_dict, config, prefix=prefix)


def load_lewm_world_model(
    state_dict: Mapping, config: WorldModelConfig | Mapping | None = None, *, prefix: str | None = None,
    **model_kwargs,
) -> LeWorldModel:
    """A :class:`LeWorldModel` holding LeWM's trained weights (in ``eval()`` mode, on the CPU).

    ``model_kwargs`` go to :class:`LeWorldModel` (TensorDict keys). See :func:`convert_lewm_state_dict`.
    """
    return load_world_model_from_lewm(LeWorldModel, state_dict, config, prefix=prefix, **model_kwargs)
