"""The inference-only fast paths equal the training-mode computation (float tolerance)."""

import pytest
import torch

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.modules.predictors import ARPredictor, linear_gelu, reference_kernels


def _randomised(model):
    # AdaLN-zero starts every block as the identity: random weights exercise every term.
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.05)
    return model


@pytest.mark.parametrize("n_past, n_new", [(0, 1), (0, 3), (1, 1), (2, 1), (1, 2)])
def test_short_window_attention_and_fused_mlp_equal_the_training_path(n_past, n_new):
    pred = _randomised(ARPredictor(dim=32, depth=2, heads=4, dim_head=8, mlp_dim=64, dropout=0.0))
    z, a = torch.randn(5, 3, 32), torch.randn(5, 3, 32)
    pred.train()  # SDPA kernels, separate GELU: the reference computation
    full = pred(z, a)
    pred.eval()
    with torch.inference_mode():
        past = None
        if n_past:
            _, past = pred(z[:, :n_past], a[:, :n_past], return_cache=True)
        y = pred(z[:, n_past:n_past + n_new], a[:, n_past:n_past + n_new], past=past)
        mods = pred.modulations(a[:, n_past:n_past + n_new])
        y_mod = pred(z[:, n_past:n_past + n_new], None, past=past, modulations=mods)
        # the rollout's layout: all three tokens' modulations prepared once, the window sliced from them
        prepared = [m.window(n_past, n_past + n_new) for m in pred.modulations(a, prepared=True)]
        y_prep = pred(z[:, n_past:n_past + n_new], None, past=past, modulations=prepared)
    # float32, 2 blocks: differences are summation-order rounding, ~1e-6 of activations of size ~1
    torch.testing.assert_close(y, full[:, n_past:n_past + n_new], rtol=1e-5, atol=1e-5)
    assert torch.equal(y, y_mod)
    torch.testing.assert_close(y_prep, y, rtol=1e-6, atol=1e-6)  # 1 + scale rounded once: ~1 ulp


@pytest.mark.parametrize("n_past, n_new", [(0, 1), (0, 3), (2, 1), (1, 2)])
def test_bf16_fast_paths_equal_the_reference_kernels(n_past, n_new):
    """In bf16 the matmul attention (fp32 softmax) and the fused Linear + GELU replace SDPA and F.gelu."""
    pred = _randomised(ARPredictor(dim=32, depth=2, heads=4, dim_head=8, mlp_dim=64, dropout=0.0)).eval()
    pred = pred.to(torch.bfloat16)
    z, a = torch.randn(5, 3, 32, dtype=torch.bfloat16), torch.randn(5, 3, 32, dtype=torch.bfloat16)

    def run():
        with torch.inference_mode():
            past = None
            if n_past:
                _, past = pred(z[:, :n_past], a[:, :n_past], return_cache=True)
            return pred(z[:, n_past:n_past + n_new], a[:, n_past:n_past + n_new], past=past).float()

    fast = run()
    with reference_kernels():
        ref = run()
    # bf16 activations: 2^-8 = 0.4 % relative per rounding, a few roundings differ per block (softmax in
    # fp32 vs bf16, fused epilogue) over 2 blocks
    torch.testing.assert_close(fast, ref, rtol=0.05, atol=0.05)
    assert float((fast - ref).abs().mean()) < 0.01


def test_fused_linear_gelu_equals_linear_then_gelu():
    lin = torch.nn.Linear(16, 40)
    x = torch.randn(7, 3, 16)
    ref = torch.nn.functional.gelu(lin(x))
    with torch.inference_mode():
        fused = linear_gelu(x, lin)
        fused16 = linear_gelu(x.bfloat16(), lin.bfloat16())
    torch.testing.assert_close(fused, ref, rtol=1e-5, atol=1e-6)  # fp32 fused too: rounding of the epilogue only
    # bf16: inputs and weights rounded to 8-bit mantissas (2^-8 relative each), 16 products summed
    torch.testing.assert_close(fused16.float(), ref, rtol=0.03, atol=0.03)


def test_bf16_rollout_keeps_fp32_outputs_close_to_fp32():
    model = _randomised(LeWorldModel(world_model_config("smoke"))).eval()
    z = torch.randn(2, 1, model.latent_dim)
    u = torch.randn(2, 6, 5, model.config.action_dim)
    with torch.inference_mode():
        ref = model.rollout(z, u)
        low = model.rollout(z, u, compute_dtype=torch.bfloat16)
        again = model.rollout(z, u, compute_dtype=torch.bfloat16)
    assert low.dtype == torch.float32 and torch.equal(low, again)  # the cached copy is reused
    # bf16 blocks: ~2^-8 relative per rounding through 1 block and 5 autoregressive steps
    rel = (low - ref).norm() / ref.norm()
    assert float(rel) < 0.05
    # the copy follows weight updates (in-place, as an optimizer does)
    with torch.no_grad():
        next(model.predictor.module.transformer.blocks[0].parameters()).mul_(2.0)
    with torch.inference_mode():
        changed = model.rollout(z, u, compute_dtype=torch.bfloat16)
    assert not torch.equal(changed, low)


@pytest.mark.parametrize("tokens", [16, 200])  # eager bf16 attention up to 128 tokens, fp32 SDPA beyond
def test_vit_attention_under_cpu_bf16_autocast_matches_fp32(tokens):
    from aniso_rl.modules.encoders import EAGER_ATTENTION_MAX_TOKENS, _SelfAttention

    torch.manual_seed(0)
    attn = _SelfAttention(dim=48, heads=3)
    x = torch.randn(4, tokens, 48, requires_grad=True)
    ref = attn(x)
    (g_ref,) = torch.autograd.grad(ref.square().sum(), x)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = attn(x)
    (g_low,) = torch.autograd.grad(low.float().square().sum(), x)
    assert low.dtype == torch.bfloat16 and (tokens <= EAGER_ATTENTION_MAX_TOKENS) == (tokens == 16)
    # bf16 roundings (2^-9 relative each, unbiased) of the inputs, weights, qkv, scores, output and proj:
    # measured 0.0029-0.0038 relative for output and gradient; a wrong scale or mask gives > 0.1
    rel = lambda a, b: float((a.float() - b).norm() / b.norm())
    assert rel(low, ref) < 0.01 and rel(g_low, g_ref) < 0.01


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
@pytest.mark.parametrize("n_past, n_new", [(0, 1), (0, 3), (1, 2)])
def test_last_only_is_the_last_token_of_the_full_output_and_keeps_the_whole_cache(dtype, n_past, n_new):
    pred = _randomised(ARPredictor(dim=32, depth=3, heads=4, dim_head=8, mlp_dim=64, dropout=0.0)).eval().to(dtype)
    z, a = torch.randn(5, 3, 32, dtype=dtype), torch.randn(5, 3, 32, dtype=dtype)
    with torch.inference_mode():
        past = pred(z[:, :n_past], a[:, :n_past], return_cache=True)[1] if n_past else None
        window = (z[:, n_past:n_past + n_new], a[:, n_past:n_past + n_new])
        full, cache = pred(*window, past=past, return_cache=True)
        last, last_cache = pred(*window, past=past, return_cache=True, last_only=True)
        prepared = [m.window(n_past, n_past + n_new) for m in pred.modulations(a, prepared=True)]
        last_prep = pred(window[0], None, past=past, modulations=prepared, last_only=True)
        with reference_kernels():
            last_ref = pred(*window, past=past, last_only=True)
    assert last.shape == (5, 1, 32)
    # the same terms for the last token (its attention sees every key either way): equal up to the
    # rounding of a different batch of rows in the kernels (bf16: a few 2^-8 roundings)
    tol = 1e-6 if dtype == torch.float32 else 0.02
    torch.testing.assert_close(last, full[:, -1:], rtol=tol, atol=tol)
    torch.testing.assert_close(last_prep, last, rtol=tol, atol=tol)
    torch.testing.assert_close(last_ref.float(), full[:, -1:].float(), rtol=5 * tol, atol=5 * tol)
    for (k, v), (k_last, v_last) in zip(cache, last_cache):  # every token's keys / values, every block
        assert torch.equal(k, k_last) and torch.equal(v, v_last)


def test_bf16_prepared_modulation_from_six_gemms_equals_chunking_one():
    pred = _randomised(ARPredictor(dim=32, depth=2, heads=4, dim_head=8, mlp_dim=64, dropout=0.0)).eval()
    pred = pred.to(torch.bfloat16)
    a = torch.randn(7, 3, 32, dtype=torch.bfloat16)
    with torch.inference_mode():
        fast = pred.modulations(a, prepared=True)
        with reference_kernels():
            ref = pred.modulations(a, prepared=True)  # one [.., 6 D] GEMM, chunked, + 1 in bf16
        raw = pred.modulations(a)
    for f, r, m in zip(fast, ref, raw):
        assert all(t.is_contiguous() and t.shape == (7, 3, 32) for t in f)
        for part_f, part_r in zip(f, r):
            # bf16 outputs: the same products, rounded once (fast) or twice (+ 1 after rounding): <= 1 ulp of ~1
            torch.testing.assert_close(part_f.float(), part_r.float(), rtol=0.0, atol=2 ** -6)
        torch.testing.assert_close(f.scale1_attn.float() - 1, m.chunk(6, -1)[1].float(), rtol=0.0, atol=2 ** -6)


def test_fused_linear_is_linear():
    lin = torch.nn.Linear(16, 24)
    x = torch.randn(5, 3, 16)
    from aniso_rl.modules.predictors import fused_linear

    with torch.inference_mode():
        ref = lin(x)
        torch.testing.assert_close(fused_linear(x, lin), ref, rtol=0, atol=0)  # fp32: bit-identical as well
        low = lin.bfloat16()
        assert torch.equal(fused_linear(x.bfloat16(), low), low(x.bfloat16()))  # bias in the epilogue: bit-identical


def test_projector_inference_folds_batchnorm_and_follows_weight_updates():
    from aniso_rl.modules.encoders import MLPProjector
    from aniso_rl.modules.onednn import reference_kernels as ref_kernels

    proj = MLPProjector(16, 48, 8)
    x = torch.randn(64, 3, 16)
    proj.train()
    proj(x * 3 + 1)  # running statistics away from 0 / 1, so the fold has work to do
    with torch.no_grad():
        proj.net[1].weight.uniform_(0.5, 2.0)
        proj.net[1].bias.normal_()
    proj.eval()
    with torch.inference_mode():
        ref = proj(x)
        fast = proj.inference(x)
        with ref_kernels():
            assert torch.equal(proj.inference(x), ref)  # the reference kernels: forward itself
    assert fast.shape == ref.shape == (64, 3, 8)
    torch.testing.assert_close(fast, ref, rtol=1e-5, atol=1e-5)  # fp32: the fold's rounding only
    with torch.no_grad():
        proj.net[1].running_mean.add_(1.0)  # an in-place update invalidates the folded weights
    with torch.inference_mode():
        torch.testing.assert_close(proj.inference(x), proj(x), rtol=1e-5, atol=1e-5)
    proj.train()
    assert torch.equal(proj.inference(x), proj(x))  # training mode: batch statistics, the plain forward
    with torch.inference_mode(), pytest.raises(ValueError, match=r"\[\.\.\., 16\]"):
        proj.eval().inference(torch.randn(4, 7))


def test_action_encoder_inference_folds_the_conv_into_the_first_linear():
    from aniso_rl.modules.action_encoders import ActionEncoder

    enc = _randomised(ActionEncoder(10, 32, 64, 10))
    u = torch.randn(6, 5, 10)
    with torch.inference_mode():
        ref, fast = enc(u), enc.inference(u)
        with pytest.raises(ValueError, match=r"\[\.\.\., T, 10\]"):
            enc.inference(torch.randn(6, 5, 9))
    assert fast.shape == (6, 5, 32)
    torch.testing.assert_close(fast, ref, rtol=1e-5, atol=1e-5)
    with torch.no_grad():
        enc.conv.weight.mul_(2.0)
    with torch.inference_mode():
        torch.testing.assert_close(enc.inference(u), enc(u), rtol=1e-5, atol=1e-5)
    assert torch.equal(enc.inference(u), enc(u))  # with autograd: the plain forward


def test_bf16_fused_linear_only_where_onednn_computes_bf16(monkeypatch):
    # oneDNN has no bf16 inner product on AVX2-only CPUs (AMD Zen 3: "could not create a primitive
    # descriptor"): bf16 keeps the module's kernels there, fp32 still fuses.
    from aniso_rl.modules import onednn

    lin = torch.nn.Linear(16, 24)
    x = torch.randn(5, 16)
    with torch.inference_mode():
        monkeypatch.setattr(onednn, "_ONEDNN_BF16", False)
        assert not onednn.fused_linear_applies(x.bfloat16(), lin.weight.bfloat16(), (torch.bfloat16,))
        assert onednn.fused_linear_applies(x, lin.weight, (torch.float32,))
        monkeypatch.setattr(onednn, "_ONEDNN_BF16", True)
        assert onednn.fused_linear_applies(x.bfloat16(), lin.weight.bfloat16(), (torch.bfloat16,))
