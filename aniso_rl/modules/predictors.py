"""LeWM's predictor: a causal transformer over time conditioned on actions through AdaLN-zero.

Shape letters: B batch, T time (<= history), D latent dim (192), n new tokens, p cached tokens.

Reference configuration (LEWM_REFERENCE.md "Predictor", 10.79 M parameters): 6 blocks, 16 heads x 64
(inner 1024), MLP 2048, dropout 0.1, causal attention, one token per frame, a learned positional
embedding for 3 slots (history 3, randn init), final LayerNorm. Each block's AdaLN-zero conditioning
is SiLU -> Linear(D, 6 D), zero-initialised (so every block starts as the identity), giving
shift / scale / gate for attention and MLP; modulate(x) = x (1 + scale) + shift after a LayerNorm
without affine. Quirk kept from the reference: the attention and MLP sublayers then apply their own
affine LayerNorm again to the modulated input.

The token at time t is (z_t, a_t) and its output predicts z_{t+1}.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["CausalAttention", "AdaLNBlock", "ARPredictor", "KVCache"]

KVCache = list[tuple[Tensor, Tensor]]  # per block: keys, values [B, heads, p, dim_head]


def _modulate(x: Tensor, shift: Tensor, scale: Tensor) -> Tensor:
    return x * (1 + scale) + shift


class CausalAttention(nn.Module):
    """Causal multi-head attention with its own (affine) pre-LayerNorm and an optional KV cache."""

    def __init__(self, dim: int, heads: int = 16, dim_head: int = 64, dropout: float = 0.1):
        super().__init__()
        inner = heads * dim_head
        self.heads, self.dim_head, self.dropout = heads, dim_head, dropout
        self.norm = nn.LayerNorm(dim)  # the reference's second LayerNorm (quirk)
        self.to_qkv = nn.Linear(dim, 3 * inner, bias=False)
        self.to_out = nn.Sequential(nn.Linear(inner, dim), nn.Dropout(dropout))

    def forward(self, x: Tensor, past: tuple[Tensor, Tensor] | None = None) -> tuple[Tensor, tuple[Tensor, Tensor]]:
        """x [B, n, D] new tokens; past (k, v) [B, h, p, d] of the preceding tokens. Returns y, (k, v)."""
        b, n, _ = x.shape
        q, k, v = self.to_qkv(self.norm(x)).view(b, n, 3, self.heads, self.dim_head).permute(2, 0, 3, 1, 4)
        if past is not None:
            k, v = torch.cat([past[0], k], dim=2), torch.cat([past[1], v], dim=2)
        p = k.shape[2] - n
        drop = self.dropout if self.training else 0.0
        if p == 0:
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=drop, is_causal=True)
        elif n == 1:  # one new token sees every cached token: no mask needed
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=drop)
        else:  # new token i (absolute position p + i) sees keys 0 .. p + i
            mask = torch.ones(n, p + n, dtype=torch.bool, device=x.device).tril(diagonal=p)
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=drop)
        y = y.transpose(1, 2).reshape(b, n, self.heads * self.dim_head)
        return self.to_out(y), (k, v)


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

    def forward(self, x: Tensor, c: Tensor, past: tuple[Tensor, Tensor] | None = None):
        shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = self.adaLN_modulation(c).chunk(6, dim=-1)
        y, kv = self.attn(_modulate(self.norm1(x), shift_a, scale_a), past)
        x = x + gate_a * y
        x = x + gate_m * self.mlp(_modulate(self.norm2(x), shift_m, scale_m))
        return x, kv


class ARPredictor(nn.Module):
    """The autoregressive latent predictor (without ``pred_proj``, which the world model applies).

    Args:
        dim: latent / token dim D (192). depth: blocks (6). heads, dim_head: 16 x 64. mlp_dim: 2048.
        dropout: 0.1. history: positional slots = longest context (3).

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
    ):
        super().__init__()
        self.dim, self.history = dim, history
        self.pos_embedding = nn.Parameter(torch.randn(1, history, dim))
        self.dropout = nn.Dropout(dropout)
        self.blocks = nn.ModuleList(AdaLNBlock(dim, heads, dim_head, mlp_dim, dropout) for _ in range(depth))
        self.norm = nn.LayerNorm(dim)

    def forward(self, z: Tensor, a: Tensor, past: KVCache | None = None, return_cache: bool = False):
        if z.shape != a.shape or z.ndim != 3 or z.shape[-1] != self.dim:
            raise ValueError(f"z and a must both be [B, T, {self.dim}], got {tuple(z.shape)} and {tuple(a.shape)}")
        p = 0 if past is None else past[0][0].shape[2]
        n = z.shape[1]
        if p + n > self.history:
            raise ValueError(f"context of {p + n} tokens exceeds the predictor history {self.history}")
        x = self.dropout(z + self.pos_embedding[:, p : p + n])
        cache: KVCache = []
        for i, block in enumerate(self.blocks):
            x, kv = block(x, a, None if past is None else past[i])
            cache.append(kv)
        x = self.norm(x)
        return (x, cache) if return_cache else x
