"""LeWM's parameter layout and its conversion to :class:`~aniso_rl.modules.LeWorldModel`'s, for a model
class passed in (``LeWorldModel.from_lewm_state_dict`` passes its own): below ``world_model``, which it does
not import. The public entry points, and the layouts read, are in :mod:`aniso_rl.modules.lewm_checkpoint`.

Example:
    >>> from aniso_rl.modules import LeWorldModel
    >>> cfg = world_model_config("paper", encoder_depth=1, predictor_depth=1, projector_hidden=64)
    >>> sd = to_lewm_state_dict(LeWorldModel(cfg).state_dict())
    >>> load_world_model_from_lewm(LeWorldModel, sd, cfg).config == cfg
    True
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import replace

import torch
from torch import Tensor, nn

from ..validation import check_finite_tensors
from .config import WorldModelConfig, world_model_config

__all__ = [
    "VIT_SIZES",
    "LeWMCheckpointError",
    "convert_state_dict_from_lewm",
    "infer_config",
    "load_world_model_from_lewm",
    "to_lewm_state_dict",
    "world_model_config_from_lewm",
]

# stable_pretraining.backbone.utils.vit_hf: hidden size, depth and heads of each size (MLP 4 x hidden).
VIT_SIZES = {"tiny": (192, 12, 3), "small": (384, 12, 6), "base": (768, 12, 12), "large": (1024, 24, 16),
             "huge": (1280, 32, 16)}
_HEADS_OF_WIDTH = {width: heads for width, _, heads in VIT_SIZES.values()}
_DIM_HEAD = 64  # LeWM's predictor head size (Predictor / ARPredictor default and config)

_ENC = "encoder.module.backbone."
_PRED = "predictor.module.transformer."
# (LeWM name pattern, our name) for every tensor but the ViT's query/key/value, which are fused.
_RULES: list[tuple[re.Pattern, str]] = [(re.compile(p + r"$"), r) for p, r in [
    (r"encoder\.embeddings\.cls_token", _ENC + "cls_token"),
    (r"encoder\.embeddings\.position_embeddings", _ENC + "pos_embed"),
    (r"encoder\.embeddings\.patch_embeddings\.projection\.(weight|bias)", _ENC + r"patch_embed.\1"),
    (r"encoder\.(?:encoder\.layer|layers)\.(\d+)\.layernorm_before\.(weight|bias)", _ENC + r"blocks.\1.norm1.\2"),
    (r"encoder\.(?:encoder\.layer|layers)\.(\d+)\.layernorm_after\.(weight|bias)", _ENC + r"blocks.\1.norm2.\2"),
    (r"encoder\.(?:encoder\.layer\.(\d+)\.attention\.output\.dense|layers\.(\d+)\.attention\.o_proj)\.(weight|bias)",
     _ENC + r"blocks.\1\2.attn.proj.\3"),
    (r"encoder\.(?:encoder\.layer\.(\d+)\.intermediate\.dense|layers\.(\d+)\.mlp\.fc1)\.(weight|bias)",
     _ENC + r"blocks.\1\2.mlp.0.\3"),
    (r"encoder\.(?:encoder\.layer\.(\d+)\.output\.dense|layers\.(\d+)\.mlp\.fc2)\.(weight|bias)",
     _ENC + r"blocks.\1\2.mlp.3.\3"),
    (r"encoder\.layernorm\.(weight|bias)", _ENC + r"norm.\1"),
    (r"projector\.net\.([03]\.(?:weight|bias)|1\.(?:weight|bias|running_mean|running_var|num_batches_tracked))",
     r"encoder.module.projector.net.\1"),
    (r"pred_proj\.net\.([03]\.(?:weight|bias)|1\.(?:weight|bias|running_mean|running_var|num_batches_tracked))",
     r"predictor.module.pred_proj.net.\1"),
    (r"action_encoder\.patch_embed\.(weight|bias)", r"action_encoder.module.conv.\1"),
    (r"action_encoder\.embed\.([02])\.(weight|bias)", r"action_encoder.module.mlp.\1.\2"),
    (r"predictor\.pos_embedding", _PRED + "pos_embedding"),
    (r"predictor\.transformer\.norm\.(weight|bias)", _PRED + r"norm.\1"),
    (r"predictor\.transformer\.layers\.(\d+)\.attn\.(norm\.weight|norm\.bias|to_qkv\.weight|to_out\.0\.weight|"
     r"to_out\.0\.bias)", _PRED + r"blocks.\1.attn.\2"),
    (r"predictor\.transformer\.layers\.(\d+)\.mlp\.net\.([014])\.(weight|bias)", _PRED + r"blocks.\1.mlp.\2.\3"),
    (r"predictor\.transformer\.layers\.(\d+)\.adaLN_modulation\.1\.(weight|bias)",
     _PRED + r"blocks.\1.adaLN_modulation.1.\2"),
]]
_QKV = re.compile(r"encoder\.(?:encoder\.layer\.(\d+)\.attention\.attention\.(query|key|value)|"
                  r"layers\.(\d+)\.attention\.(q|k|v)_proj)\.(weight|bias)$")
_QKV_ORDER = {"query": 0, "key": 1, "value": 2, "q": 0, "k": 1, "v": 2}


class LeWMCheckpointError(ValueError):
    """A LeWM state_dict that does not map one-to-one onto the :class:`LeWorldModel` of a config."""


def _model_entries(state_dict: Mapping, prefix: str | None) -> dict[str, Tensor]:
    """The world model's entries of a LeWM ``weights.pt`` or Lightning checkpoint, without prefix."""
    if not isinstance(state_dict, Mapping):
        raise TypeError(f"expected a LeWM state_dict (a mapping of names to tensors), got {type(state_dict).__name__}")
    if isinstance(state_dict.get("state_dict"), Mapping):  # a Lightning checkpoint
        state_dict = state_dict["state_dict"]
    if prefix is None:  # auto: "" for weights.pt, "model." for the stable-pretraining Lightning module
        prefix = "" if any(k.startswith("encoder.") for k in state_dict) else "model."
    out = {k[len(prefix):]: v for k, v in state_dict.items() if k.startswith(prefix)}
    if any(k.startswith(("encoder.module.", "predictor.module.")) for k in out):
        raise LeWMCheckpointError("this is already LeWorldModel's layout (names with '.module.'): load it with "
                                  "model.load_state_dict(...) or LeWorldModel.from_checkpoint(...)")
    if not out:
        raise LeWMCheckpointError(f"no entry of the state_dict starts with prefix {prefix!r} "
                                  f"(first keys: {sorted(state_dict)[:5]})")
    return out


def _rename(entries: Mapping[str, Tensor]) -> tuple[dict[str, Tensor], list[str], list[str]]:
    """Map names by the rules and fuse query/key/value.

    Returns (ours, LeWM names without a counterpart, duplicates): a duplicate is one tensor of ours
    that two LeWM entries fill (the HF layout's ``encoder.encoder.layer.<i>...`` and the renamed
    ``encoder.layers.<i>...`` of the same layer): which one is meant cannot be told, so it is refused.
    """
    out: dict[str, Tensor] = {}
    sources: dict[str, list[str]] = {}
    qkv: dict[tuple[str, str], dict[int, Tensor]] = {}
    unmatched = []
    for name, value in entries.items():
        m = _QKV.match(name)
        if m:
            layer, part = m.group(1) or m.group(3), _QKV_ORDER[m.group(2) or m.group(4)]
            qkv.setdefault((layer, m.group(5)), {})[part] = value
            sources.setdefault(f"{_ENC}blocks.{layer}.attn.qkv.{m.group(5)} (part {part})", []).append(name)
            continue
        for pattern, target in _RULES:
            if pattern.match(name):
                ours = pattern.sub(target, name)
                out[ours] = value
                sources.setdefault(ours, []).append(name)
                break
        else:
            unmatched.append(name)
    for (layer, kind), parts in sorted(qkv.items()):
        if len(parts) != 3:
            names = ["query", "key", "value"]
            unmatched += [f"encoder layer {layer}: {names[i]}.{kind}" for i in sorted(parts)]
            continue
        out[f"{_ENC}blocks.{layer}.attn.qkv.{kind}"] = torch.cat([parts[0], parts[1], parts[2]], dim=0)
    duplicates = [f"{ours} <- {' and '.join(names)}" for ours, names in sorted(sources.items()) if len(names) > 1]
    return out, unmatched, duplicates


def infer_config(state_dict: Mapping, *, prefix: str | None = None, **overrides) -> WorldModelConfig:
    """The :class:`WorldModelConfig` that LeWM weights' shapes give, with ``overrides``.

    No shape records the head counts: the encoder's come from ``vit_hf``'s size of that width (192 ->
    3 heads), the predictor's from LeWM's head size 64; ``dropout`` is LeWM's 0.1 (inactive in
    ``eval()``). For anything else pass the run's ``config.json`` (:func:`world_model_config_from_lewm`).
    """
    e = _model_entries(state_dict, prefix)
    try:
        width = e["encoder.embeddings.cls_token"].shape[-1]
        patch = e["encoder.embeddings.patch_embeddings.projection.weight"].shape[-1]
        grid = math.isqrt(e["encoder.embeddings.position_embeddings"].shape[1] - 1)
        enc_layers = {m.group(1) for k in e if (m := re.match(r"encoder\.(?:encoder\.layer|layers)\.(\d+)\.", k))}
        enc_mlp = next(v.shape[0] for k, v in e.items()
                       if re.search(r"(intermediate\.dense|mlp\.fc1)\.weight$", k))
        pred_layers = {m.group(1) for k in e if (m := re.match(r"predictor\.transformer\.layers\.(\d+)\.", k))}
        inner = e["predictor.transformer.layers.0.attn.to_qkv.weight"].shape[0] // 3
        cfg = dict(
            image_size=grid * patch, encoder="vit", patch_size=patch, encoder_dim=width,
            encoder_depth=len(enc_layers), encoder_heads=_HEADS_OF_WIDTH.get(width, 0), encoder_mlp_dim=enc_mlp,
            latent_dim=e["projector.net.3.weight"].shape[0], projector_hidden=e["projector.net.0.weight"].shape[0],
            predictor_depth=len(pred_layers), predictor_heads=inner // _DIM_HEAD, predictor_dim_head=_DIM_HEAD,
            predictor_mlp_dim=e["predictor.transformer.layers.0.mlp.net.1.weight"].shape[0],
            history=e["predictor.pos_embedding"].shape[1],
            action_dim=e["action_encoder.patch_embed.weight"].shape[1],
            action_conv_dim=e["action_encoder.patch_embed.weight"].shape[0],
            action_hidden=e["action_encoder.embed.0.weight"].shape[0],
        )
    except (KeyError, StopIteration) as err:
        raise LeWMCheckpointError(f"not a LeWM state_dict: no entry for {err} (pass config= to name the "
                                  f"architecture)") from None
    if not cfg["encoder_heads"] or inner % _DIM_HEAD:
        raise LeWMCheckpointError(f"the head counts of an encoder of width {width} / a predictor of inner width "
                                  f"{inner} are not LeWM's defaults: pass config= (the run's config.json)")
    return replace(world_model_config("paper"), **{**cfg, **overrides})


def world_model_config_from_lewm(model_config: Mapping, **overrides) -> WorldModelConfig:
    """The :class:`WorldModelConfig` of a LeWM run's ``config.json`` (its hydra ``model`` node).

    Reads ``encoder`` (``size``, ``patch_size``, ``image_size``), ``predictor`` (``num_frames``,
    ``depth``, ``heads``, ``dim_head``, ``mlp_dim``, ``dropout``, ``input_dim``/``hidden_dim``),
    ``action_encoder`` (``input_dim``, ``emb_dim``, ``smoothed_dim``, ``mlp_scale``) and
    ``projector`` / ``pred_proj`` (``hidden_dim``, ``output_dim``).

    Example:
        >>> cfg = world_model_config_from_lewm({
        ...     "encoder": {"size": "tiny", "patch_size": 14, "image_size": 224},
        ...     "predictor": {"num_frames": 3, "depth": 6, "heads": 16, "dim_head": 64, "mlp_dim": 2048,
        ...                   "dropout": 0.1, "input_dim": 192, "hidden_dim": 192, "output_dim": 192},
        ...     "action_encoder": {"input_dim": 10, "emb_dim": 192},
        ...     "projector": {"input_dim": 192, "hidden_dim": 2048, "output_dim": 192},
        ...     "pred_proj": {"input_dim": 192, "hidden_dim": 2048, "output_dim": 192}})
        >>> cfg == world_model_config("paper")
        True
    """
    m = {k: dict(v) if isinstance(v, Mapping) else v for k, v in model_config.items()}
    enc, pred, act = m.get("encoder", {}), m.get("predictor", {}), m.get("action_encoder", {})
    proj, pproj = m.get("projector", {}), m.get("pred_proj", {})
    size = enc.get("size", "tiny")
    if size not in VIT_SIZES:
        raise LeWMCheckpointError(f"unknown ViT size {size!r}; vit_hf's are {sorted(VIT_SIZES)}")
    width, depth, heads = VIT_SIZES[size]
    latent = int(proj.get("output_dim", proj.get("input_dim", width)))
    pred_dim = int(pred.get("input_dim", latent))
    if int(pred.get("hidden_dim", pred_dim)) != pred_dim or pred_dim != latent:
        raise LeWMCheckpointError(f"a predictor with input_dim {pred_dim}, hidden_dim {pred.get('hidden_dim')} "
                                  f"and latent {latent} has input/output projections, which LeWorldModel lacks")
    if int(proj.get("input_dim", width)) != width:
        raise LeWMCheckpointError(f"projector input_dim {proj.get('input_dim')} != encoder width {width}")
    hidden = int(proj.get("hidden_dim", 2048))
    if int(pproj.get("hidden_dim", hidden)) != hidden:
        raise LeWMCheckpointError(f"projector and pred_proj hidden dims differ ({hidden} vs "
                                  f"{pproj.get('hidden_dim')}): LeWorldModel uses one projector_hidden")
    emb = int(act.get("emb_dim", latent))
    if emb != latent:
        raise LeWMCheckpointError(f"action embeddings of dim {emb} != latent dim {latent}")
    cfg = dict(
        image_size=int(enc.get("image_size", 224)), encoder="vit", patch_size=int(enc.get("patch_size", 14)),
        encoder_dim=width, encoder_depth=depth, encoder_heads=heads, encoder_mlp_dim=4 * width,
        latent_dim=latent, projector_hidden=hidden, predictor_depth=int(pred.get("depth", 6)),
        predictor_heads=int(pred.get("heads", 16)), predictor_dim_head=int(pred.get("dim_head", _DIM_HEAD)),
        predictor_mlp_dim=int(pred.get("mlp_dim", 2048)), dropout=float(pred.get("dropout", 0.1)),
        history=int(pred.get("num_frames", 3)), action_dim=int(act["input_dim"]) if "input_dim" in act else 10,
        action_hidden=int(act.get("mlp_scale", 4)) * emb, action_conv_dim=int(act.get("smoothed_dim", 10)),
    )
    return WorldModelConfig(**{**cfg, **overrides})


def _as_config(config, state_dict, prefix) -> WorldModelConfig:
    if config is None:
        return infer_config(state_dict, prefix=prefix)
    if isinstance(config, WorldModelConfig):
        return config
    if isinstance(config, Mapping):
        return world_model_config_from_lewm(config)
    raise TypeError(f"config must be a WorldModelConfig, a LeWM config.json mapping or None, "
                    f"got {type(config).__name__}")


def convert_state_dict_from_lewm(
    model_class: type[nn.Module], state_dict: Mapping, config: WorldModelConfig | Mapping | None = None, *,
    prefix: str | None = None,
) -> dict[str, Tensor]:
    """A LeWM state_dict in the layout of ``model_class`` (:class:`~aniso_rl.modules.LeWorldModel`),
    checked one-to-one against ``model_class(config)``'s entries
    (:func:`aniso_rl.modules.lewm_checkpoint.convert_lewm_state_dict` for ``LeWorldModel``).

    Args:
        model_class: the world model's class, built as ``model_class(config)``.
        state_dict: LeWM's ``model.state_dict()`` (``weights.pt``), or a Lightning checkpoint holding it
            under ``"state_dict"`` (entries outside the model, e.g. ``sigreg.*``, are left out).
        config: the architecture: a :class:`WorldModelConfig`, the LeWM run's ``config.json`` mapping,
            or ``None`` to read it from the shapes (:func:`infer_config`).
        prefix: the model's key prefix; ``None`` detects ``""`` or ``"model."``.

    Returns:
        ``{name: tensor}`` for ``model_class(config).load_state_dict(..., strict=True)`` (the same
        tensors; only query / key / value are concatenated).

    Raises:
        LeWMCheckpointError: listing the LeWM entries without a counterpart, the entries of ours that
            nothing fills, the shapes that differ and the tensors given in both key layouts (the HF
            ``encoder.encoder.layer.<i>`` and the renamed ``encoder.layers.<i>`` of one layer); or,
            once the names map, naming each LeWM tensor (parameter or buffer) holding a NaN or inf.
    """
    cfg = _as_config(config, state_dict, prefix)
    entries = _model_entries(state_dict, prefix)
    converted, unmatched, duplicates = _rename(entries)
    with torch.device("meta"):  # names and shapes only: no memory, no initialisation
        expected = {k: v.shape for k, v in model_class(cfg).state_dict().items()}
    missing = sorted(set(expected) - set(converted))
    unexpected = sorted(set(converted) - set(expected))
    shapes = [f"{k}: LeWM {tuple(converted[k].shape)}, ours {tuple(expected[k])}"
              for k in sorted(set(converted) & set(expected)) if converted[k].shape != expected[k]]
    problems = []
    if duplicates:
        problems.append("tensors given twice, in both of LeWM's key layouts (keep one layout):\n    "
                        + "\n    ".join(duplicates))
    if unmatched:
        problems.append("LeWM entries with no counterpart here:\n    " + "\n    ".join(sorted(unmatched)))
    if unexpected:
        problems.append("LeWM entries that map to no entry of this config's model:\n    " + "\n    ".join(unexpected))
    if missing:
        problems.append("entries of our model that the checkpoint does not fill:\n    " + "\n    ".join(missing))
    if shapes:
        problems.append("shapes that differ (another architecture: pass config=):\n    " + "\n    ".join(shapes))
    if problems:
        raise LeWMCheckpointError("the LeWM state_dict does not map one-to-one onto LeWorldModel:\n  "
                                  + "\n  ".join(problems))
    # Named as in the LeWM file: a NaN / inf weight loads silently and then makes every latent NaN.
    check_finite_tensors(entries, "the LeWM state_dict", error=LeWMCheckpointError)
    return {k: converted[k] for k in expected}


def load_world_model_from_lewm(
    model_class: type[nn.Module], state_dict: Mapping, config: WorldModelConfig | Mapping | None = None, *,
    prefix: str | None = None, **model_kwargs,
) -> nn.Module:
    """A ``model_class(config, **model_kwargs)`` holding LeWM's trained weights (in ``eval()`` mode, on the
    CPU): ``LeWorldModel.from_lewm_state_dict``. See :func:`convert_state_dict_from_lewm`.
    """
    cfg = _as_config(config, state_dict, prefix)
    converted = convert_state_dict_from_lewm(model_class, state_dict, cfg, prefix=prefix)
    model = model_class(cfg, **model_kwargs)
    model.load_state_dict(converted, strict=True)
    return model.eval()


def to_lewm_state_dict(state_dict: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """The inverse: a :class:`LeWorldModel` state_dict in LeWM's layout (HF ViT names, no prefix).

    For LeWM's own tools (``stable_worldmodel`` ``LeWM.load_state_dict``) and for round-trip tests.
    """
    out = {}
    inverse = {
        "cls_token": "encoder.embeddings.cls_token", "pos_embed": "encoder.embeddings.position_embeddings",
        "norm.weight": "encoder.layernorm.weight", "norm.bias": "encoder.layernorm.bias",
    }
    block = {"norm1": "layernorm_before", "norm2": "layernorm_after", "attn.proj": "attention.output.dense",
             "mlp.0": "intermediate.dense", "mlp.3": "output.dense"}
    for name, value in state_dict.items():
        if name.startswith(_ENC):
            rest = name[len(_ENC):]
            if rest in inverse:
                out[inverse[rest]] = value
            elif rest.startswith("patch_embed."):
                out["encoder.embeddings.patch_embeddings.projection." + rest.split(".")[-1]] = value
            elif m := re.fullmatch(r"blocks\.(\d+)\.attn\.qkv\.(weight|bias)", rest):
                for part, chunk in zip(("query", "key", "value"), value.chunk(3, dim=0)):
                    out[f"encoder.encoder.layer.{m.group(1)}.attention.attention.{part}.{m.group(2)}"] = chunk
            elif m := re.fullmatch(r"blocks\.(\d+)\.(norm1|norm2|attn\.proj|mlp\.0|mlp\.3)\.(weight|bias)", rest):
                out[f"encoder.encoder.layer.{m.group(1)}.{block[m.group(2)]}.{m.group(3)}"] = value
            else:
                raise LeWMCheckpointError(f"no LeWM counterpart for {name}")
        elif name.startswith("encoder.module.projector."):
            out["projector." + name[len("encoder.module.projector."):]] = value
        elif name.startswith("predictor.module.pred_proj."):
            out["pred_proj." + name[len("predictor.module.pred_proj."):]] = value
        elif name.startswith("action_encoder.module."):
            rest = name[len("action_encoder.module."):]
            out["action_encoder." + rest.replace("conv.", "patch_embed.").replace("mlp.", "embed.")] = value
        elif name.startswith(_PRED):
            rest = name[len(_PRED):]
            if rest == "pos_embedding":
                out["predictor.pos_embedding"] = value
            else:
                rest = re.sub(r"^blocks\.", "layers.", rest)
                rest = re.sub(r"\.mlp\.(\d)\.", r".mlp.net.\1.", rest)
                out["predictor.transformer." + rest] = value
        else:
            raise LeWMCheckpointError(f"no LeWM counterpart for {name}")
    return out
