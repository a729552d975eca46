"""Pixel encoders (ViT, CNN) and LeWM's BatchNorm MLP projector.

Shape letters: B batch (any leading dims), C=3 channels, H, W image size, D latent dim.

LeWM's encoder is a ViT-Tiny (hidden 192, 12 layers, 3 heads, MLP 768, patch 14, 224 px) trained from
scratch; the embedding is the CLS token after the final LayerNorm (5.51 M parameters here, LeWM 5.50 M).
The projector maps it to the latent: Linear(192, 2048) -> BatchNorm1d -> GELU -> Linear(2048, 192)
(0.79 M). No torchvision, no pretrained weights.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..precision import fp32_attention_region
from .onednn import fused_linear_applies, onednn_linear

__all__ = ["ViTEncoder", "CNNEncoder", "MLPProjector", "flatten_leading"]


def flatten_leading(x: Tensor, keep: int) -> tuple[Tensor, tuple[int, ...]]:
    """Flatten all but the last ``keep`` dims into one batch dim; returns the tensor and the lead shape."""
    lead = tuple(x.shape[: x.ndim - keep])
    return x.reshape(-1, *x.shape[x.ndim - keep :]), lead


# Inside CPU bf16 autocast, sequences up to this many tokens take the eager formulation (two bf16 matmuls,
# softmax in fp32: what autocast does to an eager attention) instead of fp32 SDPA. Forward + backward per
# layer, 2 threads, AMX: ViT-Tiny/8 at 64 px (65 tokens, 128 images) 15.8-18.2 ms vs 23.2-25.9 ms;
# at 224 px (257 tokens, 32 images) 44-48 ms vs 42 ms, so longer sequences keep fp32 SDPA.
EAGER_ATTENTION_MAX_TOKENS = 128


def _eager_attention(q: Tensor, k: Tensor, v: Tensor, dropout_p: float) -> Tensor:
    """softmax(q k^T / sqrt(d)) v for q / k / v [B, h, n, d]: matmuls in their (autocast) dtype, softmax in fp32."""
    scores = torch.matmul(q, k.transpose(-1, -2)).float() * q.shape[-1] ** -0.5
    weights = F.dropout(scores.softmax(-1), dropout_p) if dropout_p else scores.softmax(-1)
    return torch.matmul(weights.to(v.dtype), v)


class _SelfAttention(nn.Module):
    """Multi-head self-attention with a fused QKV projection (bias, as in HF ViT)."""

    def __init__(self, dim: int, heads: int, dropout: float = 0.0):
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim {dim} is not divisible by heads {heads}")
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.dropout = dropout

    def forward(self, x: Tensor) -> Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        drop = self.dropout if self.training else 0.0
        if fp32_attention_region(x) and n <= EAGER_ATTENTION_MAX_TOKENS:
            y = _eager_attention(q, k, v, drop).to(q.dtype)
        elif fp32_attention_region(x):
            # CPU bf16 autocast: attention in fp32 (its bf16 SDPA backward is ~5x slower on CPU, precision.py)
            with torch.autocast("cpu", enabled=False):
                y = F.scaled_dot_product_attention(q.float(), k.float(), v.float(), dropout_p=drop).to(q.dtype)
        else:
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=drop)
        return self.proj(y.transpose(1, 2).reshape(b, n, d))


class _ViTBlock(nn.Module):
    def __init__(self, dim: int, heads: int, mlp_dim: int, dropout: float, eps: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=eps)
        self.attn = _SelfAttention(dim, heads, dropout)
        self.norm2 = nn.LayerNorm(dim, eps=eps)
        self.mlp = nn.Sequential(nn.Linear(dim, mlp_dim), nn.GELU(), nn.Dropout(dropout), nn.Linear(mlp_dim, dim))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.drop(self.attn(self.norm1(x)))
        return x + self.drop(self.mlp(self.norm2(x)))


class ViTEncoder(nn.Module):
    """Vision Transformer with a CLS token; returns the CLS token after the final LayerNorm.

    Args:
        image_size: input H = W (paper: 224).
        patch_size: patch side (paper: 14, i.e. 16 x 16 = 256 patches).
        dim: hidden size (ViT-Tiny: 192). depth: layers (12). heads: attention heads (3).
        mlp_dim: MLP hidden size (768). dropout: dropout rate (LeWM: 0).

    Shapes: [..., 3, H, W] -> [..., dim].

    Example:
        >>> enc = ViTEncoder(image_size=32, patch_size=8, dim=64, depth=2, heads=2, mlp_dim=128)
        >>> enc(torch.randn(5, 3, 32, 32)).shape
        torch.Size([5, 64])
    """

    def __init__(
        self,
        image_size: int = 224,
        patch_size: int = 14,
        dim: int = 192,
        depth: int = 12,
        heads: int = 3,
        mlp_dim: int = 768,
        in_channels: int = 3,
        dropout: float = 0.0,
        eps: float = 1e-12,  # HF ViT's LayerNorm epsilon
    ):
        super().__init__()
        if image_size % patch_size:
            raise ValueError(f"image_size {image_size} is not a multiple of patch_size {patch_size}")
        self.image_size, self.patch_size, self.out_dim = image_size, patch_size, dim
        num_patches = (image_size // patch_size) ** 2
        self.patch_embed = nn.Conv2d(in_channels, dim, kernel_size=patch_size, stride=patch_size)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, num_patches + 1, dim))
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.trunc_normal_(self.cls_token, std=0.02)
        self.blocks = nn.ModuleList(_ViTBlock(dim, heads, mlp_dim, dropout, eps) for _ in range(depth))
        self.norm = nn.LayerNorm(dim, eps=eps)

    def forward(self, pixels: Tensor) -> Tensor:
        x, lead = flatten_leading(pixels, 3)
        if x.shape[-1] != self.image_size or x.shape[-2] != self.image_size:
            raise ValueError(f"ViTEncoder expects {self.image_size} x {self.image_size} images, "
                             f"got {tuple(x.shape[-2:])}")
        x = self.patch_embed(x).flatten(2).transpose(1, 2)  # [B, P, dim]
        x = torch.cat([self.cls_token.expand(x.shape[0], -1, -1), x], dim=1) + self.pos_embed
        for block in self.blocks:
            x = block(x)
        return self.norm(x[:, 0]).reshape(*lead, self.out_dim)


class CNNEncoder(nn.Module):
    """A small strided CNN for CPU presets: ``depth`` conv layers (stride 2), GELU, then a linear head.

    At 64 px with width 32 and depth 4: 64 -> 32 -> 16 -> 8 -> 4, flatten 4 x 4 x 8w, Linear to ``dim``.

    Shapes: [..., 3, H, W] -> [..., dim].

    Example:
        >>> CNNEncoder(image_size=64, width=16, dim=32)(torch.randn(2, 3, 64, 64)).shape
        torch.Size([2, 32])
    """

    def __init__(self, image_size: int = 64, width: int = 32, depth: int = 4, dim: int = 192, in_channels: int = 3):
        super().__init__()
        if image_size % (2**depth):
            raise ValueError(f"image_size {image_size} must be divisible by 2**depth = {2**depth}")
        layers, c_in = [], in_channels
        for i in range(depth):
            c_out = width * 2 ** min(i, 3)
            layers += [nn.Conv2d(c_in, c_out, kernel_size=4, stride=2, padding=1), nn.GELU()]
            c_in = c_out
        self.convs = nn.Sequential(*layers)
        self.image_size, self.out_dim = image_size, dim
        side = image_size // 2**depth
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(c_in * side * side, dim), nn.LayerNorm(dim))

    def forward(self, pixels: Tensor) -> Tensor:
        x, lead = flatten_leading(pixels, 3)
        if x.shape[-1] != self.image_size or x.shape[-2] != self.image_size:
            raise ValueError(f"CNNEncoder expects {self.image_size} x {self.image_size} images, "
                             f"got {tuple(x.shape[-2:])}")
        return self.head(self.convs(x)).reshape(*lead, self.out_dim)


class MLPProjector(nn.Module):
    """LeWM's projector: Linear(in, hidden) -> BatchNorm1d(hidden) -> GELU -> Linear(hidden, out).

    Used after the encoder (``projector``) and after the predictor (``pred_proj``). BatchNorm runs over
    all leading dims flattened ([B, T] -> B*T rows), as the reference does.

    It also goes after any other encoder, in front of a :class:`~aniso_rl.objectives.LambdaRegLoss`:
    in training mode BatchNorm gives each hidden unit unit variance over the batch whatever the
    encoder's scale, so embeddings that barely vary (a plain CNN on near-constant frames: std 0.005)
    come out spread, where the regulariser's gradients are not small (docs/plugin.md). Training needs
    more than one row; in eval mode it uses the running statistics.

    Shapes: [*batch, in_dim] -> [*batch, out_dim].

    Example:
        >>> MLPProjector(192, 2048, 192)(torch.randn(8, 4, 192)).shape
        torch.Size([8, 4, 192])
        >>> encoder = nn.Sequential(CNNEncoder(image_size=32, width=8, dim=64), MLPProjector(64, 256, 32))
        >>> encoder(torch.randn(6, 4, 3, 32, 32)).shape
        torch.Size([6, 4, 32])
    """

    def __init__(self, in_dim: int = 192, hidden_dim: int = 2048, out_dim: int = 192):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(in_dim, hidden_dim), nn.BatchNorm1d(hidden_dim), nn.GELU(), nn.Linear(hidden_dim, out_dim)
        )
        self.in_dim, self.out_dim = in_dim, out_dim

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim < 1 or x.shape[-1] != self.in_dim:
            raise ValueError(f"MLPProjector expects [*batch, {self.in_dim}] inputs, got {tuple(x.shape)}")
        y, lead = flatten_leading(x, 1)
        return self.net(y).reshape(*lead, self.out_dim)

    def inference(self, x: Tensor) -> Tensor:
        """:meth:`forward` in eval mode without autograd (the planner's rollout): on CPU the BatchNorm
        (running statistics) folded into the first Linear, GELU in its oneDNN epilogue, the second Linear
        with its bias in the epilogue. Equal to :meth:`forward` to float rounding; ``forward`` itself
        where the fused kernels do not apply (training mode, autograd, autocast, :func:`reference_kernels`).

        Why: ``pred_proj`` runs in fp32 on every candidate's predicted token (3,000 rows for 10 envs),
        where BatchNorm and GELU as separate ops are two more passes over the 512-wide hidden activations:
        31 ms of a ~200 ms CEM iteration (cpu predictor, 10 envs, bf16 blocks, on 2 cores of an Intel Xeon,
        Sapphire Rapids)."""
        first, norm, _, last = self.net
        if self.training or not fused_linear_applies(x, first.weight, (torch.float32, torch.bfloat16)):
            return self(x)
        if x.ndim < 1 or x.shape[-1] != first.in_features:
            raise ValueError(f"x must be [..., {first.in_features}], got {tuple(x.shape)}")
        weight, bias = self._folded_first_layer()
        y, lead = flatten_leading(x, 1)
        h = onednn_linear(y, weight, bias, "gelu")
        return onednn_linear(h, last.weight, last.bias, "none").reshape(*lead, self.out_dim)

    def _folded_first_layer(self) -> tuple[Tensor, Tensor]:
        """``Linear -> BatchNorm`` (eval) as one Linear: W' = s W, b' = s (b - mean) + beta,
        s = gamma / sqrt(var + eps); computed in float64, cached until any of its tensors changes (in place, as an
        optimizer does)."""
        first, norm = self.net[0], self.net[1]
        tensors = (first.weight, first.bias, norm.weight, norm.bias, norm.running_mean, norm.running_var)
        version = tuple((t.data_ptr(), t._version) for t in tensors if t is not None)
        cached = getattr(self, "_folded", None)
        if cached is None or cached[0] != version:
            with torch.no_grad():
                scale = norm.running_var.double().add(norm.eps).rsqrt()
                if norm.weight is not None:
                    scale = scale * norm.weight.double()
                bias = first.bias.double() if first.bias is not None else torch.zeros_like(scale)
                bias = (bias - norm.running_mean.double()) * scale
                if norm.bias is not None:
                    bias = bias + norm.bias.double()
                weight = (first.weight.double() * scale[:, None]).to(first.weight.dtype)
                cached = self._folded = (version, weight, bias.to(first.weight.dtype))
        return cached[1], cached[2]
