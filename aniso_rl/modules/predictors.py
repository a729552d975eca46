"""LeWM's predictor: a causal transformer over time conditioned on actions through AdaLN-zero.

Shape letters: B batch, T time (<= history), D latent dim (192), n new tokens, p cached tokens.

Reference configuration (docs/lewm.md "Model", 10.79 M parameters): 6 blocks, 16 heads x 64
(inner 1024), MLP 2048, dropout 0.1, causal attention, one token per frame, a learned positional
embedding for 3 slots (history 3, randn init), final LayerNorm. Each block's AdaLN-zero conditioning
is SiLU -> Linear(D, 6 D), zero-initialised (so every block starts as the identity), giving
shift / scale / gate for attention and MLP; modulate(x) = x (1 + scale) + shift after a LayerNorm
without affine. Quirk kept from the reference: the attention and MLP sublayers then apply their own
affine LayerNorm again to the modulated input.

The token at time t is (z_t, a_t) and its output predicts z_{t+1}.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..precision import fp32_attention_region
from .onednn import fast_paths_enabled, fused_linear_applies, onednn_linear, reference_kernels

__all__ = ["CausalAttention", "AdaLNBlock", "ARPredictor", "KVCache", "PreparedModulation", "fast_paths_enabled",
           "fused_linear", "linear_gelu", "reference_kernels"]

KVCache = list[tuple[Tensor, Tensor]]  # per block: keys, values [B, heads, p, dim_head]


# bf16 windows up to this many keys take the matmul attention path at inference (exact to float
# tolerance): torch 2.13's CPU flash-attention kernel in bf16 is ~2x slower than in fp32 at 300
# candidates x 16 heads x 3 tokens. Measured per CEM iteration of the paper predictor on 2 threads of an
# Intel Xeon (Sapphire Rapids, AMX): bf16 0.218 -> 0.168 s with this path; in fp32 it brings nothing
# (0.336 vs 0.328 s), so fp32 keeps SDPA.
SHORT_WINDOW = 8
# The fused oneDNN Linear layers (onednn.py) in both dtypes. fp32, one CEM iteration interleaved against
# MKL addmm + separate GELU (same CPU): 10 envs x 300 candidates (cpu predictor) 0.312-0.315 vs
# 0.365-0.389 s, paper predictor 0.317-0.323 vs 0.323-0.341 s.
_INFERENCE_DTYPES = (torch.float32, torch.bfloat16)
_LOW_PRECISION = (torch.bfloat16, torch.float16)


def _modulate(x: Tensor, shift: Tensor, scale: Tensor) -> Tensor:
    return x * (1 + scale) + shift


class PreparedModulation(NamedTuple):
    """One block's AdaLN-zero modulation laid out for inference: six contiguous ``[.., T, D]`` tensors, the
    scales stored as ``1 + scale`` (so modulating is one ``addcmul``).

    Why: a rollout slices each action token's modulation into up to ``history`` windows; slices of the
    chunked ``[.., T, 6 D]`` tensor are strided views, on which an elementwise pass over the planner's
    3,000 x 3 x 128 tokens took ~1.4 ms instead of ~0.2 ms (bf16, 2 threads). Build it with
    :meth:`AdaLNBlock.prepared_modulation`; :meth:`window` slices the time dim.
    """

    shift_attn: Tensor
    scale1_attn: Tensor
    gate_attn: Tensor
    shift_mlp: Tensor
    scale1_mlp: Tensor
    gate_mlp: Tensor

    def window(self, start: int, stop: int | None = None) -> "PreparedModulation":
        """Time steps ``start .. stop - 1`` (dim -2) of every part."""
        return PreparedModulation(*(t[..., start:stop, :] for t in self))


def _short_attention(q: Tensor, k: Tensor, v: Tensor, causal_from: int | None) -> Tensor:
    """Softmax attention for short windows: q [B, h, n, d], k / v [B, h, L, d] -> [B, h, n, d].

    The two matmuls run in the inputs' dtype (bf16 matmuls accumulate in fp32), the softmax in fp32
    (casting q / k / v to fp32 instead costs more than the attention itself at n, L <= 3).
    ``causal_from``: new token i (absolute position L - n + i) sees keys 0 .. L - n + i; ``None``: all.
    """
    scores = torch.matmul(q, k.transpose(-1, -2))
    scores = scores.to(torch.promote_types(scores.dtype, torch.float32)) * q.shape[-1] ** -0.5  # [B, h, n, L]
    if causal_from is not None and q.shape[2] > 1:
        n, length = q.shape[2], k.shape[2]
        mask = torch.ones(n, length, dtype=torch.bool, device=q.device).tril(diagonal=length - n)
        scores = scores.masked_fill(~mask, float("-inf"))
    return torch.matmul(scores.softmax(-1).to(v.dtype), v)


def fused_linear(x: Tensor, linear: nn.Linear) -> Tensor:
    """``linear(x)``; at CPU inference (fp32 or bf16) one oneDNN call with the bias in the GEMM epilogue.

    ``F.linear`` (``addmm``) first writes the broadcast bias over the whole output, then accumulates: one
    more pass over it. Measured bf16, 2 threads: [15000, 128] -> 768 (the planner's AdaLN modulation of
    10 envs x 300 candidates x 5 actions) 1.23 vs 3.63 ms, [9000, 128] -> 128 0.22 vs 0.29 ms, [300, 1024] ->
    192 0.13 vs 0.14 ms; bit-identical outputs.
    """
    if fused_linear_applies(x, linear.weight, _INFERENCE_DTYPES):
        return onednn_linear(x, linear.weight, linear.bias, "none")
    return linear(x)


def linear_gelu(x: Tensor, linear: nn.Linear) -> Tensor:
    """``gelu(linear(x))``; at CPU inference (fp32 or bf16) one fused oneDNN call (GELU in the GEMM epilogue).

    Measured for [900, 192] -> [900, 2048] bf16: 0.96 ms fused vs 3.2 ms as two ops (the separate GELU
    pass over the 2048-wide activations dominates). Same exact (erf) GELU; bf16 output rounding only.
    """
    if fused_linear_applies(x, linear.weight, _INFERENCE_DTYPES):
        return onednn_linear(x, linear.weight, linear.bias, "gelu")
    return F.gelu(linear(x))


class CausalAttention(nn.Module):
    """Causal multi-head attention with its own (affine) pre-LayerNorm and an optional KV cache."""

    def __init__(self, dim: int, heads: int = 16, dim_head: int = 64, dropout: float = 0.1):
        super().__init__()
        inner = heads * dim_head
        self.heads, self.dim_head, self.dropout = heads, dim_head, dropout
        self.norm = nn.LayerNorm(dim)  # the reference's second LayerNorm (quirk)
        self.to_qkv = nn.Linear(dim, 3 * inner, bias=False)
        self.to_out = nn.Sequential(nn.Linear(inner, dim), nn.Dropout(dropout))

    def forward(self, x: Tensor, past: tuple[Tensor, Tensor] | None = None,
                last_only: bool = False) -> tuple[Tensor, tuple[Tensor, Tensor]]:
        """x [B, n, D] new tokens; past (k, v) [B, h, p, d] of the preceding tokens. Returns y, (k, v).

        ``last_only``: y of the last token only ([B, 1, D]; keys / values of all n tokens are still made)."""
        b, n, _ = x.shape
        q, k, v = (fused_linear(self.norm(x), self.to_qkv).view(b, n, 3, self.heads, self.dim_head)
                   .permute(2, 0, 3, 1, 4))
        if past is not None:
            k, v = torch.cat([past[0], k], dim=2), torch.cat([past[1], v], dim=2)
        if last_only:  # the last token sees every key: no mask
            q, n = q[:, :, -1:], 1
        p = k.shape[2] - n
        drop = self.dropout if self.training else 0.0
        if fp32_attention_region(x):
            # bf16 autocast on CPU: attention in fp32 (bf16 CPU attention is 2-5x slower, precision.py)
            with torch.autocast("cpu", enabled=False):
                y = self._attend(q.float(), k.float(), v.float(), p, n, drop).to(q.dtype)
        else:
            y = self._attend(q, k, v, p, n, drop)
        y = y.transpose(1, 2).reshape(b, n, self.heads * self.dim_head)
        return self.to_out[1](fused_linear(y, self.to_out[0])), (k, v)

    def _attend(self, q: Tensor, k: Tensor, v: Tensor, p: int, n: int, drop: float) -> Tensor:
        if (not self.training and k.shape[2] <= SHORT_WINDOW and q.dtype in _LOW_PRECISION
                and fast_paths_enabled()):
            return _short_attention(q, k, v, causal_from=p)
        if p == 0:
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=drop, is_causal=True)
        elif n == 1:  # one new token sees every cached token: no mask needed
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=drop)
        else:  # new token i (absolute position p + i) sees keys 0 .. p + i
            mask = torch.ones(n, p + n, dtype=torch.bool, device=q.device).tril(diagonal=p)
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=drop)
        return y


class AdaLNBlock(nn.Module):
    """One AdaLN-zero transformer block: x [B, n, D], conditioning c [B, n, D] (action embeddings)."""

    def __init__(self, dim: int, heads: int, dim_head: int, mlp_dim: int, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.attn = CausalAttention(dim, heads, dim_head, dropout)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.mlp = nn.Sequential(  # own affine LayerNorm first (quirk)
            nn.LayerNorm(dim), nn.Linear(dim, mlp_dim), nn.GELU(), nn.Dropout(dropout),
            nn.Linear(mlp_dim, dim), nn.Dropout(dropout),
        )
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 6 * dim))
        # AdaLN-zero: zero init, so every block starts as the identity map.
        nn.init.zeros_(self.adaLN_modulation[-1].weight)
        nn.init.zeros_(self.adaLN_modulation[-1].bias)

    def modulation(self, c: Tensor) -> Tensor:
        """The AdaLN-zero modulation [.., 6 D] of conditioning ``c`` [.., D] (reusable across windows)."""
        return self.adaLN_modulation(c)

    def prepared_modulation(self, c: Tensor, silu_c: Tensor | None = None) -> PreparedModulation:
        """:meth:`modulation` split into contiguous parts with ``1 + scale`` (for inference rollouts).

        ``silu_c``: ``silu(c)`` if the caller has it (it is the same for every block). At bf16 CPU
        inference each part is its own GEMM over a row block of the weight, with its bias (``+ 1`` for the
        scales) in the epilogue: six contiguous outputs and no pass after the GEMM, where chunking the
        ``[.., 6 D]`` output costs six copies (measured below in docs/performance.md)."""
        linear = self.adaLN_modulation[1]
        silu_c = F.silu(c) if silu_c is None else silu_c
        if fused_linear_applies(silu_c, linear.weight, _INFERENCE_DTYPES) and linear.bias is not None:
            d = linear.out_features // 6
            parts = []
            for i in range(6):
                bias = linear.bias[i * d:(i + 1) * d]
                if i in (1, 4):  # the scales: 1 + scale, the 1 folded into the bias (rounded once, in the epilogue)
                    bias = (bias.float() + 1).to(bias.dtype)
                parts.append(onednn_linear(silu_c, linear.weight[i * d:(i + 1) * d], bias, "none"))
            return PreparedModulation(*parts)
        shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = linear(silu_c).chunk(6, dim=-1)
        return PreparedModulation(shift_a.contiguous(), scale_a + 1, gate_a.contiguous(),
                                  shift_m.contiguous(), scale_m + 1, gate_m.contiguous())

    def forward(self, x: Tensor, c: Tensor | None, past: tuple[Tensor, Tensor] | None = None,
                modulation: Tensor | PreparedModulation | None = None, last_only: bool = False):
        """x [B, n, D], c [B, n, D] (or its precomputed ``modulation``: [B, n, 6 D] or prepared) -> (x', (k, v)).

        ``last_only``: x' of the last token only, [B, 1, D] (the keys / values of all n tokens are returned):
        a last block whose other outputs nobody reads skips their attention output and MLP."""
        norm, fc1, _, drop1, fc2, drop2 = self.mlp
        if isinstance(modulation, PreparedModulation):
            shift_a, scale1_a, gate_a, shift_m, scale1_m, gate_m = modulation
        else:
            mod = self.adaLN_modulation(c) if modulation is None else modulation
            shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = mod.chunk(6, dim=-1)
            if not (fast_paths_enabled() and not self.training and not torch.is_grad_enabled()):
                # the training computation (and the reference the inference path is tested against)
                y, kv = self.attn(_modulate(self.norm1(x), shift_a, scale_a), past)
                x = x + gate_a * y
                h = linear_gelu(norm(_modulate(self.norm2(x), shift_m, scale_m)), fc1)
                x = x + gate_m * drop2(fc2(drop1(h)))
                return (x[:, -1:] if last_only else x), kv
            scale1_a, scale1_m = scale_a + 1, scale_m + 1
        # Inference: the same terms in fewer passes over the activations, which are memory-bound at the
        # planner's 3,000 x 3 x 128 tokens (one elementwise pass ~160 us in bf16 on 2 threads):
        # modulate x (1 + s) + b and the gated residual x + g y are one addcmul each (instead of 3 and 2
        # elementwise passes).
        y, kv = self.attn(torch.addcmul(shift_a, self.norm1(x), scale1_a), past, last_only=last_only)
        if last_only:  # only the last token goes on: the attention made its keys / values from all n
            x, gate_a, shift_m, scale1_m, gate_m = (t[..., -1:, :] for t in (x, gate_a, shift_m, scale1_m, gate_m))
        x = torch.addcmul(x, gate_a, y)
        h = linear_gelu(norm(torch.addcmul(shift_m, self.norm2(x), scale1_m)), fc1)
        return torch.addcmul(x, gate_m, drop2(fused_linear(drop1(h), fc2))), kv


class ARPredictor(nn.Module):
    """The autoregressive latent predictor (without ``pred_proj``, which the world model applies).

    Args:
        dim: latent / token dim D (192). depth: blocks (6). heads, dim_head: 16 x 64. mlp_dim: 2048.
        dropout: 0.1 (inside the blocks). history: positional slots = longest context (3).
        emb_dropout: dropout on the input tokens (LeWM: 0.0).

    ``forward(z [B, T, D], a [B, T, D])`` returns [B, T, D] (causal: output t sees tokens <= t).
    ``forward(..., past=cache, return_cache=True)`` appends n new tokens after p cached ones (their
    positions are p .. p + n - 1) and returns the extended cache: rolling out with a cache is exactly
    the same computation as recomputing the window, only the new tokens are processed.

    Example:
        >>> pred = ARPredictor(dim=32, depth=2, heads=2, dim_head=16, mlp_dim=64).eval()
        >>> z, a = torch.randn(4, 3, 32), torch.randn(4, 3, 32)
        >>> full = pred(z, a)
        >>> y0, cache = pred(z[:, :2], a[:, :2], return_cache=True)
        >>> y1, _ = pred(z[:, 2:], a[:, 2:], past=cache, return_cache=True)
        >>> bool(torch.allclose(full[:, 2:], y1, atol=1e-5))
        True
    """

    def __init__(
        self,
        dim: int = 192,
        depth: int = 6,
        heads: int = 16,
        dim_head: int = 64,
        mlp_dim: int = 2048,
        dropout: float = 0.1,
        history: int = 3,
        emb_dropout: float = 0.0,
    ):
        super().__init__()
        self.dim, self.history = dim, history
        self.pos_embedding = nn.Parameter(torch.randn(1, history, dim))
        # LeWM's emb_dropout is 0.0 (its config: dropout 0.1 inside the blocks only): no dropout on the
        # input tokens; the module is kept so state_dict and call structure stay the same.
        self.dropout = nn.Dropout(emb_dropout)
        self.blocks = nn.ModuleList(AdaLNBlock(dim, heads, dim_head, mlp_dim, dropout) for _ in range(depth))
        self.norm = nn.LayerNorm(dim)

    def modulations(self, a: Tensor, prepared: bool = False) -> list[Tensor] | list[PreparedModulation]:
        """Per block, the AdaLN modulation [.., 6 D] of action embeddings ``a`` [.., D] (see ``forward``);
        ``prepared=True``: as :class:`PreparedModulation` (inference rollouts)."""
        if prepared:
            silu_a = F.silu(a)  # the same for every block: once, not once per block
            return [block.prepared_modulation(a, silu_a) for block in self.blocks]
        return [block.modulation(a) for block in self.blocks]

    def forward(self, z: Tensor, a: Tensor | None, past: KVCache | None = None, return_cache: bool = False,
                modulations: list[Tensor] | None = None, final_norm: bool = True, last_only: bool = False):
        """``a`` [B, T, D] or, instead, ``modulations`` (per block [B, T, 6 D] or prepared, from :meth:`modulations`:
        a rollout computes each action token's modulation once, not once per window it appears in).
        ``final_norm=False`` returns the tokens before the final LayerNorm (the caller applies it).
        ``last_only=True`` returns the last token's output only, [B, 1, D] (a rollout reads no other; the
        cache still holds every token): the last block then skips the other tokens' attention output and
        MLP, e.g. 2 of the 9 token passes of the last block in a 5-step rollout with history 3."""
        if modulations is None and (a is None or z.shape != a.shape):
            raise ValueError(f"z and a must both be [B, T, {self.dim}], got {tuple(z.shape)} and "
                             f"{None if a is None else tuple(a.shape)}")
        if z.ndim != 3 or z.shape[-1] != self.dim:
            raise ValueError(f"z must be [B, T, {self.dim}], got {tuple(z.shape)}")
        p = 0 if past is None else past[0][0].shape[2]
        n = z.shape[1]
        if p + n > self.history:
            raise ValueError(f"context of {p + n} tokens exceeds the predictor history {self.history}")
        x = self.dropout(z + self.pos_embedding[:, p : p + n])
        cache: KVCache = []
        last = len(self.blocks) - 1
        for i, block in enumerate(self.blocks):
            x, kv = block(x, a, None if past is None else past[i], None if modulations is None else modulations[i],
                          last_only=last_only and i == last)
            cache.append(kv)
        if final_norm:
            x = self.norm(x)
        return (x, cache) if return_cache else x
