"""LeWM checkpoints load into LeWorldModel: a synthetic state_dict in LeWM's exact layout (every name and
shape of the paper configuration, random values), converted, loaded with strict=True, and run against a
forward written from LeWM's own parameter names.

The layout below is written from LeWM's sources, not from our converter: stable-worldmodel's
``wm/lewm/{lewm,module}.py`` (``LeWM``: ``encoder``, ``predictor``, ``action_encoder``, ``projector``,
``pred_proj``; ``Predictor`` / ``ConditionalBlock`` / ``Attention`` / ``FeedForward`` / ``Embedder`` /
``MLP``), its ``scripts/train/config/lewm.yaml`` (the paper configuration), and HuggingFace
``ViTModel(add_pooling_layer=False, use_mask_token=False)``, which ``vit_hf("tiny", patch_size=14)`` builds.
"""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.modules.lewm_checkpoint import (LeWMCheckpointError, convert_lewm_state_dict, infer_config,
                                              load_lewm_world_model, to_lewm_state_dict,
                                              world_model_config_from_lewm)

D, VIT_DEPTH, VIT_HEADS, VIT_MLP, PATCH, IMAGE = 192, 12, 3, 768, 14, 224
PRED_DEPTH, PRED_HEADS, DIM_HEAD, PRED_MLP, HISTORY, PROJ_HIDDEN = 6, 16, 64, 2048, 3, 2048
BN_BUFFERS = ("running_mean", "running_var", "num_batches_tracked")


def lewm_layout(action_dim: int = 10) -> dict[str, tuple[int, ...]]:
    """Every state_dict entry of LeWM's paper model: name -> shape."""
    s: dict[str, tuple[int, ...]] = {
        "encoder.embeddings.cls_token": (1, 1, D),
        "encoder.embeddings.position_embeddings": (1, (IMAGE // PATCH) ** 2 + 1, D),
        "encoder.embeddings.patch_embeddings.projection.weight": (D, 3, PATCH, PATCH),
        "encoder.embeddings.patch_embeddings.projection.bias": (D,),
    }
    for i in range(VIT_DEPTH):
        p = f"encoder.encoder.layer.{i}."
        for name in ("query", "key", "value"):
            s[p + f"attention.attention.{name}.weight"], s[p + f"attention.attention.{name}.bias"] = (D, D), (D,)
        s[p + "attention.output.dense.weight"], s[p + "attention.output.dense.bias"] = (D, D), (D,)
        s[p + "intermediate.dense.weight"], s[p + "intermediate.dense.bias"] = (VIT_MLP, D), (VIT_MLP,)
        s[p + "output.dense.weight"], s[p + "output.dense.bias"] = (D, VIT_MLP), (D,)
        for norm in ("layernorm_before", "layernorm_after"):
            s[p + f"{norm}.weight"], s[p + f"{norm}.bias"] = (D,), (D,)
    s["encoder.layernorm.weight"], s["encoder.layernorm.bias"] = (D,), (D,)
    s["predictor.pos_embedding"] = (1, HISTORY, D)
    inner = PRED_HEADS * DIM_HEAD
    for i in range(PRED_DEPTH):
        p = f"predictor.transformer.layers.{i}."
        s[p + "attn.norm.weight"], s[p + "attn.norm.bias"] = (D,), (D,)
        s[p + "attn.to_qkv.weight"] = (3 * inner, D)  # bias=False
        s[p + "attn.to_out.0.weight"], s[p + "attn.to_out.0.bias"] = (D, inner), (D,)
        s[p + "mlp.net.0.weight"], s[p + "mlp.net.0.bias"] = (D,), (D,)  # FeedForward's LayerNorm
        s[p + "mlp.net.1.weight"], s[p + "mlp.net.1.bias"] = (PRED_MLP, D), (PRED_MLP,)
        s[p + "mlp.net.4.weight"], s[p + "mlp.net.4.bias"] = (D, PRED_MLP), (D,)
        s[p + "adaLN_modulation.1.weight"], s[p + "adaLN_modulation.1.bias"] = (6 * D, D), (6 * D,)
        # norm1 / norm2 have elementwise_affine=False: no entries
    s["predictor.transformer.norm.weight"], s["predictor.transformer.norm.bias"] = (D,), (D,)
    # input_proj / cond_proj / output_proj are Identity (input_dim == hidden_dim == output_dim == 192)
    s["action_encoder.patch_embed.weight"], s["action_encoder.patch_embed.bias"] = (10, action_dim, 1), (10,)
    s["action_encoder.embed.0.weight"], s["action_encoder.embed.0.bias"] = (4 * D, 10), (4 * D,)  # mlp_scale 4
    s["action_encoder.embed.2.weight"], s["action_encoder.embed.2.bias"] = (D, 4 * D), (D,)
    for mlp in ("projector", "pred_proj"):
        s[f"{mlp}.net.0.weight"], s[f"{mlp}.net.0.bias"] = (PROJ_HIDDEN, D), (PROJ_HIDDEN,)
        s[f"{mlp}.net.1.weight"], s[f"{mlp}.net.1.bias"] = (PROJ_HIDDEN,), (PROJ_HIDDEN,)
        s[f"{mlp}.net.1.running_mean"], s[f"{mlp}.net.1.running_var"] = (PROJ_HIDDEN,), (PROJ_HIDDEN,)
        s[f"{mlp}.net.1.num_batches_tracked"] = ()
        s[f"{mlp}.net.3.weight"], s[f"{mlp}.net.3.bias"] = (D, PROJ_HIDDEN), (D,)
    return s


def synthetic_lewm_state_dict(action_dim: int = 10, seed: int = 0, dtype=torch.float64) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    out = {}
    for name, shape in lewm_layout(action_dim).items():
        if name.endswith("num_batches_tracked"):
            out[name] = torch.tensor(1000)
        elif name.endswith("running_var"):
            out[name] = torch.rand(shape, generator=gen, dtype=dtype) + 0.5
        elif name.endswith(".weight") and len(shape) == 1:  # LayerNorm / BatchNorm gains (Linear: 2-D)
            out[name] = 1 + 0.1 * torch.randn(shape, generator=gen, dtype=dtype)
        else:
            out[name] = 0.05 * torch.randn(shape, generator=gen, dtype=dtype)
    return out


# ---- LeWM's forward, written from its parameter names (HF ViT eager attention, LeWM's modules) ----------
def _lin(sd, name, x):
    return F.linear(x, sd[name + ".weight"], sd.get(name + ".bias"))


def _ln(sd, name, x, eps):
    return F.layer_norm(x, x.shape[-1:], sd[name + ".weight"], sd[name + ".bias"], eps)


def _attend(q, k, v, causal):
    scores = q @ k.transpose(-1, -2) / math.sqrt(q.shape[-1])
    if causal:
        t = q.shape[-2]
        scores = scores.masked_fill(torch.ones(t, t, dtype=torch.bool).triu(1), float("-inf"))
    return scores.softmax(-1) @ v


def lewm_encode(sd, pixels):  # ViTModel(...).last_hidden_state[:, 0], then projector (eval BatchNorm)
    b = pixels.shape[0]
    x = F.conv2d(pixels, sd["encoder.embeddings.patch_embeddings.projection.weight"],
                 sd["encoder.embeddings.patch_embeddings.projection.bias"], stride=PATCH).flatten(2).transpose(1, 2)
    x = torch.cat([sd["encoder.embeddings.cls_token"].expand(b, -1, -1), x], 1) + sd["encoder.embeddings.position_embeddings"]
    for i in range(VIT_DEPTH):
        p = f"encoder.encoder.layer.{i}."
        h = _ln(sd, p + "layernorm_before", x, 1e-12)  # ViTConfig.layer_norm_eps
        q, k, v = (_lin(sd, p + f"attention.attention.{n}", h).view(b, -1, VIT_HEADS, D // VIT_HEADS).transpose(1, 2)
                   for n in ("query", "key", "value"))
        x = x + _lin(sd, p + "attention.output.dense", _attend(q, k, v, False).transpose(1, 2).reshape(b, -1, D))
        h = F.gelu(_lin(sd, p + "intermediate.dense", _ln(sd, p + "layernorm_after", x, 1e-12)))
        x = x + _lin(sd, p + "output.dense", h)
    return lewm_mlp(sd, "projector", _ln(sd, "encoder.layernorm", x, 1e-12)[:, 0])


def lewm_mlp(sd, name, x):
    h = _lin(sd, f"{name}.net.0", x)
    h = F.batch_norm(h, sd[f"{name}.net.1.running_mean"], sd[f"{name}.net.1.running_var"], sd[f"{name}.net.1.weight"],
                     sd[f"{name}.net.1.bias"], training=False, eps=1e-5)
    return _lin(sd, f"{name}.net.3", F.gelu(h))


def lewm_embed_actions(sd, a):  # Embedder: Conv1d(k=1) over time, Linear, SiLU, Linear
    x = F.conv1d(a.permute(0, 2, 1), sd["action_encoder.patch_embed.weight"], sd["action_encoder.patch_embed.bias"])
    return _lin(sd, "action_encoder.embed.2", F.silu(_lin(sd, "action_encoder.embed.0", x.permute(0, 2, 1))))


def lewm_predict(sd, emb, act_emb):  # Predictor (ConditionalBlock x depth, norm) then pred_proj
    b, t, _ = emb.shape
    x = emb + sd["predictor.pos_embedding"][:, :t]
    for i in range(PRED_DEPTH):
        p = f"predictor.transformer.layers.{i}."
        mod = _lin(sd, p + "adaLN_modulation.1", F.silu(act_emb)).chunk(6, dim=-1)
        h = F.layer_norm(x, (D,), eps=1e-6) * (1 + mod[1]) + mod[0]
        h = _ln(sd, p + "attn.norm", h, 1e-5)
        q, k, v = (y.reshape(b, t, PRED_HEADS, DIM_HEAD).transpose(1, 2)
                   for y in F.linear(h, sd[p + "attn.to_qkv.weight"]).chunk(3, dim=-1))
        x = x + mod[2] * _lin(sd, p + "attn.to_out.0", _attend(q, k, v, True).transpose(1, 2).reshape(b, t, -1))
        h = F.layer_norm(x, (D,), eps=1e-6) * (1 + mod[4]) + mod[3]
        h = _lin(sd, p + "mlp.net.4", F.gelu(_lin(sd, p + "mlp.net.1", _ln(sd, p + "mlp.net.0", h, 1e-5))))
        x = x + mod[5] * h
    x = _ln(sd, "predictor.transformer.norm", x, 1e-5)
    return lewm_mlp(sd, "pred_proj", x.reshape(b * t, D)).reshape(b, t, D)


# ---- tests --------------------------------------------------------------------------------------------
def test_the_reference_layout_is_lewms_18_03_m_parameters():
    layout = lewm_layout()
    params = sum(math.prod(shape) for name, shape in layout.items() if not name.endswith(BN_BUFFERS))
    model = LeWorldModel(world_model_config("paper"))
    assert params == sum(p.numel() for p in model.parameters()) == 18_034_478
    # one entry each way, but q/k/v weights and biases (6 per ViT layer) are fused into qkv (2 per layer)
    assert len(layout) - 4 * VIT_DEPTH == len(model.state_dict()) == 255


def test_converted_lewm_weights_load_strictly_and_compute_lewms_forward():
    sd = synthetic_lewm_state_dict()
    model = LeWorldModel(world_model_config("paper")).double()
    model.load_state_dict(convert_lewm_state_dict(sd), strict=True)
    model.eval()
    gen = torch.Generator().manual_seed(1)
    pixels = torch.randn(2, 2, 3, IMAGE, IMAGE, generator=gen, dtype=torch.float64)
    actions = torch.randn(2, HISTORY, 10, generator=gen, dtype=torch.float64)
    # Grad mode stays on: CPU inference kernels (oneDNN fused Linear + GELU) take no float64.
    z = model.encode(pixels)
    z_ref = lewm_encode(sd, pixels.flatten(0, 1)).reshape(2, 2, D)
    u, u_ref = model.encode_actions(actions), lewm_embed_actions(sd, actions)
    ctx = torch.randn(2, HISTORY, D, generator=gen, dtype=torch.float64)
    pred, pred_ref = model.predict(ctx, u), lewm_predict(sd, ctx, u_ref)
    # float64: encoder and action encoder differ only in the order of roundings (fused q/k/v matmul, SDPA
    # vs an explicit softmax), ~1e-15 relative per op; through 12 ViT layers 1e-10 leaves 1e3 x margin.
    # The predictor's short-window attention takes its softmax in float32 at eval (predictors.py), which
    # costs float32 rounding: measured 1.7e-8 on outputs of size ~1, so 1e-6.
    for ours, ref, tol in ((z, z_ref, 1e-10), (u, u_ref, 1e-10), (pred, pred_ref, 1e-6)):
        assert ref.abs().max() > 0.1  # a real signal went through every path
        torch.testing.assert_close(ours, ref, rtol=tol, atol=tol)
    # The same weights in our rollout (a KV cache) give the same first prediction as LeWM's predict.
    roll = model.rollout(ctx[:, :1], actions[:, :1])
    first = lewm_predict(sd, ctx[:, :1], u_ref[:, :1])[:, -1]
    torch.testing.assert_close(roll[:, 0], first, rtol=1e-6, atol=1e-6)


def test_classmethod_infers_the_paper_config_and_cube_actions():
    sd = {k: v.float() if v.is_floating_point() else v for k, v in synthetic_lewm_state_dict(action_dim=25).items()}
    assert infer_config(sd) == world_model_config("paper", action_dim=25)
    model = LeWorldModel.from_lewm_state_dict(sd)
    assert not model.training and model.config.action_dim == 25
    assert torch.equal(model.encoder.module.backbone.blocks[3].attn.qkv.weight[D:2 * D],
                       sd["encoder.encoder.layer.3.attention.attention.key.weight"])


def test_lightning_checkpoint_and_renamed_vit_layout():
    sd = synthetic_lewm_state_dict(dtype=torch.float32)
    expected = convert_lewm_state_dict(sd)
    # A stable-pretraining Lightning checkpoint: the model under "model.", SIGReg's buffers beside it.
    lightning = {"state_dict": {**{f"model.{k}": v for k, v in sd.items()}, "sigreg.t": torch.linspace(0, 3, 17)},
                 "epoch": 10}
    got = convert_lewm_state_dict(lightning)
    assert got.keys() == expected.keys() and all(torch.equal(got[k], expected[k]) for k in got)
    # le-wm's load_weights.py renames the ViT layers (q_proj, o_proj, mlp.fc1, ...): the same tensors.
    renamed = {}
    for k, v in sd.items():
        if "encoder.encoder.layer." in k:
            k = k.replace("encoder.encoder.layer.", "encoder.layers.")
            for old, new in (("attention.attention.query", "attention.q_proj"), ("attention.attention.key", "attention.k_proj"),
                             ("attention.attention.value", "attention.v_proj"), ("attention.output.dense", "attention.o_proj"),
                             ("intermediate.dense", "mlp.fc1"), ("output.dense", "mlp.fc2")):
                k = k.replace(old, new)
        renamed[k] = v
    got = convert_lewm_state_dict(renamed)
    assert all(torch.equal(got[k], expected[k]) for k in expected)


def test_round_trip_to_lewm_layout():
    model = LeWorldModel(world_model_config("paper"))
    lewm = to_lewm_state_dict(model.state_dict())
    assert {k: tuple(v.shape) for k, v in lewm.items()} == lewm_layout()
    back = convert_lewm_state_dict(lewm)
    assert all(torch.equal(back[k], v) for k, v in model.state_dict().items())


def test_entries_without_counterpart_are_listed():
    sd = synthetic_lewm_state_dict(dtype=torch.float32)
    extra = {**sd, "encoder.pooler.dense.weight": torch.zeros(D, D), "encoder.embeddings.mask_token": torch.zeros(1, 1, D)}
    with pytest.raises(LeWMCheckpointError, match="no counterpart") as err:
        convert_lewm_state_dict(extra)
    assert "encoder.pooler.dense.weight" in str(err.value) and "encoder.embeddings.mask_token" in str(err.value)
    missing = {k: v for k, v in sd.items() if k not in ("predictor.transformer.layers.5.attn.to_qkv.weight",
                                                        "encoder.encoder.layer.0.attention.attention.key.bias")}
    with pytest.raises(LeWMCheckpointError) as err:
        convert_lewm_state_dict(missing)
    msg = str(err.value)
    assert "predictor.module.transformer.blocks.5.attn.to_qkv.weight" in msg  # ours that nothing fills
    assert "encoder layer 0: query.bias" in msg  # an incomplete q/k/v triple
    with pytest.raises(LeWMCheckpointError, match="shapes that differ"):
        convert_lewm_state_dict(sd, world_model_config("paper", latent_dim=128))
    with pytest.raises(LeWMCheckpointError, match="already LeWorldModel's layout"):
        convert_lewm_state_dict(LeWorldModel(world_model_config("smoke")).state_dict())


def test_config_json_of_a_lewm_run():
    # stable-worldmodel scripts/train/config/lewm.yaml, `model` node as saved to config.json (resolved).
    node = {
        "_target_": "stable_worldmodel.wm.lewm.LeWM",
        "encoder": {"_target_": "stable_pretraining.backbone.utils.vit_hf", "size": "tiny", "patch_size": 14,
                    "image_size": 224, "pretrained": False, "use_mask_token": False},
        "predictor": {"_target_": "stable_worldmodel.wm.lewm.module.Predictor", "num_frames": 3, "input_dim": 192,
                      "hidden_dim": 192, "output_dim": 192, "depth": 6, "heads": 16, "mlp_dim": 2048, "dim_head": 64,
                      "dropout": 0.1, "emb_dropout": 0.0},
        "action_encoder": {"_target_": "stable_worldmodel.wm.lewm.module.Embedder", "input_dim": 25, "emb_dim": 192},
        "projector": {"input_dim": 192, "output_dim": 192, "hidden_dim": 2048, "norm_fn": {"_partial_": True}},
        "pred_proj": {"input_dim": 192, "output_dim": 192, "hidden_dim": 2048, "norm_fn": {"_partial_": True}},
    }
    assert world_model_config_from_lewm(node) == world_model_config("paper", action_dim=25)
    sd = {k: v.float() if v.is_floating_point() else v for k, v in synthetic_lewm_state_dict(action_dim=25).items()}
    assert load_lewm_world_model(sd, node).config.action_dim == 25
    with pytest.raises(LeWMCheckpointError, match="projections"):
        world_model_config_from_lewm({**node, "predictor": {**node["predictor"], "hidden_dim": 256}})


def test_docstring_examples():
    import doctest

    import aniso_rl.modules.lewm_checkpoint as module

    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0


# ---- refused on load: non-finite weights, two key layouts for one tensor --------------------------------------
SMALL = world_model_config("paper", encoder_depth=2, predictor_depth=1, projector_hidden=64, predictor_mlp_dim=64)


def small_lewm_state_dict() -> dict[str, torch.Tensor]:
    torch.manual_seed(0)
    return to_lewm_state_dict(LeWorldModel(SMALL).state_dict())


def test_non_finite_lewm_weights_and_buffers_are_refused_naming_them():
    sd = small_lewm_state_dict()
    sd["predictor.pos_embedding"][0, 1, :3] = float("nan")  # a parameter; LeWM's name
    sd["projector.net.1.running_var"][5] = float("inf")  # a BatchNorm buffer
    message = (r"the LeWM state_dict: 2 tensors hold non-finite values: 'projector.net.1.running_var' has non-finite "
               r"values \(0 NaN, 1 inf of 64\); 'predictor.pos_embedding' has non-finite values \(3 NaN, 0 inf of "
               r"576\)")  # in the state_dict's order
    with pytest.raises(LeWMCheckpointError, match=message):
        LeWorldModel.from_lewm_state_dict(sd, SMALL)
    lightning = {"state_dict": {f"model.{k}": v for k, v in sd.items()}}
    with pytest.raises(LeWMCheckpointError, match=message):
        convert_lewm_state_dict(lightning, SMALL)
    sd["predictor.pos_embedding"][0, 1, :3] = 0.0
    sd["projector.net.1.running_var"][5] = 1.0
    assert LeWorldModel.from_lewm_state_dict(sd, SMALL).config == SMALL


def test_a_tensor_given_in_both_key_layouts_is_refused():
    sd = small_lewm_state_dict()
    old = "encoder.encoder.layer.1.layernorm_before.weight"
    both = {**sd, "encoder.layers.1.layernorm_before.weight": sd[old] + 1,  # the renamed layout, other values
            "encoder.layers.0.attention.k_proj.bias": sd["encoder.encoder.layer.0.attention.attention.key.bias"]}
    with pytest.raises(LeWMCheckpointError, match="given twice, in both of LeWM's key layouts") as err:
        LeWorldModel.from_lewm_state_dict(both, SMALL)
    msg = str(err.value)
    assert (f"encoder.module.backbone.blocks.1.norm1.weight <- {old} and encoder.layers.1.layernorm_before.weight"
            in msg)
    assert ("encoder.module.backbone.blocks.0.attn.qkv.bias (part 1) <- encoder.encoder.layer.0.attention.attention"
            ".key.bias and encoder.layers.0.attention.k_proj.bias" in msg)
