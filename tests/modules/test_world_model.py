"""World model: LeWM parameter counts, causality, AdaLN-zero, cached rollout == recomputed windows."""

import pytest
import torch
from tensordict import TensorDict

from aniso_rl.modules import ActionEncoder, ARPredictor, LeWorldModel, MLPProjector, ViTEncoder, world_model_config


def test_paper_preset_parameter_counts_match_lewm():
    counts = LeWorldModel(world_model_config("paper")).parameter_counts()
    reference = {"encoder": 5.50e6, "predictor": 10.79e6, "projectors": 1.59e6, "action_encoder": 0.16e6}
    for name, ref in reference.items():
        # LeWM reports millions to 2 decimals: equal after rounding, and within 1 % where that is
        # tighter than the rounding (0.16 M is 156,206 parameters: 10 -> 10 -> 768 -> 192).
        assert round(counts[name] / 1e6, 2) == pytest.approx(ref / 1e6), (name, counts[name])
        assert abs(counts[name] - ref) / ref < max(0.01, 0.005e6 / ref), (name, counts[name])
    assert abs(counts["total"] - 18.0e6) / 18.0e6 < 0.01


def test_paper_preset_is_lewm_configuration():
    cfg = world_model_config("paper")
    assert (cfg.image_size, cfg.patch_size, cfg.encoder_dim, cfg.encoder_depth, cfg.encoder_heads) == (224, 14, 192, 12, 3)
    assert (cfg.predictor_depth, cfg.predictor_heads, cfg.predictor_dim_head, cfg.predictor_mlp_dim) == (6, 16, 64, 2048)
    assert (cfg.latent_dim, cfg.projector_hidden, cfg.history, cfg.dropout) == (192, 2048, 3, 0.1)
    assert world_model_config("paper", action_dim=25).action_dim == 25  # Cube


def _randomised(model):
    # AdaLN-zero starts as the identity; randomise so every path matters.
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in model.parameters():
            if p.ndim > 1:
                p.copy_(torch.randn(p.shape, generator=gen) * 0.15)
    return model.eval()


def test_adaln_zero_blocks_start_as_identity():
    pred = ARPredictor(dim=16, depth=2, heads=2, dim_head=8, mlp_dim=32, dropout=0.0, history=3).eval()
    z, a = torch.randn(3, 3, 16), torch.randn(3, 3, 16)
    expected = pred.norm(z + pred.pos_embedding[:, :3])
    assert torch.allclose(pred(z, a), expected, atol=1e-6)  # zero gates: the blocks add exact zeros (measured 0)


def test_predictor_is_causal():
    pred = _randomised(ARPredictor(dim=16, depth=2, heads=2, dim_head=8, mlp_dim=32, history=3))
    z, a = torch.randn(2, 3, 16), torch.randn(2, 3, 16)
    out = pred(z, a)
    z2, a2 = z.clone(), a.clone()
    z2[:, 2] += 1.0
    a2[:, 2] -= 1.0
    out2 = pred(z2, a2)
    # masked positions get exactly zero attention weight: rows 0-1 are unchanged (measured 0 over 50 draws)
    assert torch.allclose(out[:, :2], out2[:, :2], atol=1e-6)
    assert not torch.allclose(out[:, 2], out2[:, 2], atol=1e-3)
    with pytest.raises(ValueError, match="history"):
        pred(torch.randn(2, 4, 16), torch.randn(2, 4, 16))


def _naive_rollout(model, z, actions, context_actions=None):
    """Reference: token list, predict() on the last `history` tokens at each step, no cache at all."""
    b, c, d = z.shape
    n, horizon = actions.shape[1], actions.shape[2]
    out = torch.empty(b, n, horizon, d)
    for bi in range(b):
        for ni in range(n):
            zs = [z[bi, j] for j in range(c)]
            acts = [context_actions[bi, j] for j in range(c - 1)] if c > 1 else []
            acts.append(actions[bi, ni, 0])
            for i in range(horizon):
                window = slice(max(0, len(zs) - model.history), len(zs))
                zz = torch.stack(zs[window])[None]
                aa = model.encode_actions(torch.stack(acts[window])[None])
                nxt = model.predict(zz, aa)[0, -1]
                out[bi, ni, i] = nxt
                zs.append(nxt)
                if i + 1 < horizon:
                    acts.append(actions[bi, ni, i + 1])
    return out


@pytest.mark.parametrize("context", [1, 2, 3, 5])
def test_cached_rollout_equals_recomputing_the_window(context):
    model = _randomised(LeWorldModel(world_model_config("smoke", predictor_depth=2)))
    z = torch.randn(2, context, 32)
    actions = torch.randn(2, 3, 6, 10)
    ctx_actions = torch.randn(2, context - 1, 10) if context > 1 else None
    with torch.no_grad():
        cached = model.rollout(z, actions, ctx_actions)
        windowed = model.rollout(z, actions, ctx_actions, use_cache=False)
        naive = _naive_rollout(model, z, actions, ctx_actions)
    assert cached.shape == (2, 3, 6, 32)
    # three float32 paths (KV cache / re-run window / per-item loop): 6 autoregressive steps of |z| <= 3.4
    # compound eps32 = 1.2e-7 to measured <= 2.7e-6 (24 configs x 1 and 2 threads): atol 2e-5 (7x), and
    # allclose also allows rtol 1e-5 x |z|
    assert torch.allclose(cached, naive, atol=2e-5), (cached - naive).abs().max()
    assert torch.allclose(windowed, naive, atol=2e-5)
    # Without a candidate dim the output has none either (another batch shape: measured <= 2.1e-6).
    single = model.rollout(z, actions[:, 0], ctx_actions)
    assert torch.allclose(single, cached[:, 0], atol=1e-5)


def test_rollout_bad_input():
    model = LeWorldModel(world_model_config("smoke")).eval()
    with pytest.raises(ValueError, match="context_actions"):
        model.rollout(torch.randn(2, 2, 32), torch.randn(2, 4, 5, 10))
    with pytest.raises(ValueError, match="B = 2"):
        model.rollout(torch.randn(2, 1, 32), torch.randn(3, 4, 5, 10))


def test_encoders_shapes_and_errors():
    vit = ViTEncoder(image_size=28, patch_size=14, dim=24, depth=1, heads=2, mlp_dim=32)
    assert vit(torch.randn(2, 3, 3, 28, 28)).shape == (2, 3, 24)
    with pytest.raises(ValueError, match="28 x 28"):
        vit(torch.randn(2, 3, 32, 32))
    model = LeWorldModel(world_model_config("smoke"))
    with pytest.raises(TypeError, match="to_model_pixels"):
        model.encode(torch.zeros(2, 3, 32, 32, dtype=torch.uint8))
    with pytest.raises(ValueError, match="10"):
        ActionEncoder(10)(torch.randn(2, 4, 9))
    assert MLPProjector(8, 16, 4)(torch.randn(3, 5, 8)).shape == (3, 5, 4)
    with pytest.raises(ValueError, match="preset"):
        world_model_config("huge")
    with pytest.raises(ValueError, match="encoder"):
        world_model_config("smoke", encoder="resnet")


def test_tensordict_modules_write_their_keys():
    model = LeWorldModel(world_model_config("smoke"))
    td = TensorDict({"pixels": torch.randn(4, 3, 3, 32, 32), "action": torch.randn(4, 3, 10)}, [4, 3])
    model(td)
    assert td["embedding"].shape == (4, 3, 32) and td["action_embedding"].shape == (4, 3, 32)
    model.predictor(td)
    assert td["next", "predicted_embedding"].shape == (4, 3, 32)


def test_set_keys_renames_what_the_modules_read_and_write():
    model = LeWorldModel(world_model_config("smoke"), pixel_key="rgb")
    assert model.tensordict_keys() == {"pixels": "rgb", "action": "action", "embedding": "embedding",
                                       "action_embedding": "action_embedding",
                                       "predicted_embedding": ("next", "predicted_embedding")}
    model.set_keys(embedding=("latent", "z"), predicted_embedding=("latent", "z_next"))  # the others are kept
    assert model.tensordict_keys()["pixels"] == "rgb"
    assert model.predictor.in_keys == [("latent", "z"), "action_embedding"]  # the key the encoder writes
    td = TensorDict({"rgb": torch.randn(4, 3, 3, 32, 32), "action": torch.randn(4, 3, 10)}, [4, 3])
    model.predictor(model(td))
    assert td["latent", "z"].shape == (4, 3, 32) and td["latent", "z_next"].shape == (4, 3, 32)
    assert "embedding" not in td.keys()
    model.set_keys(embedding=("z",))  # a one-element tuple is the plain key
    assert model.encoder.out_keys == ["z"]


def test_checkpoint_round_trip_with_weights_only(tmp_path):
    model = _randomised(LeWorldModel(world_model_config("smoke", latent_dim=24)))
    torch.save(model.checkpoint(), tmp_path / "wm.pt")
    loaded = LeWorldModel.from_checkpoint(torch.load(tmp_path / "wm.pt", weights_only=True)).eval()
    assert loaded.config == model.config
    x = torch.randn(2, 3, 32, 32)
    assert torch.equal(loaded.encode(x), model.encode(x))  # bit-equal weights, the same computation
