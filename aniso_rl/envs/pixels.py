"""Pixel conversion between storage (uint8 HWC) and the model path (float CHW, ImageNet-normalised).

LeWM feeds its encoder uint8 RGB -> float in [0, 1] -> ImageNet mean/std (docs/lewm.md, Model).
Datasets store uint8 ``[.., H, W, 3]`` (4x smaller than float, and what the envs render); the conversion
happens once per sampled batch, on the batch's device.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from aniso_rl.keys import IMAGENET_MEAN, IMAGENET_STD

__all__ = ["to_model_pixels", "from_model_pixels", "resize_uint8_pixels"]


def _stats(device: torch.device, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    mean = torch.tensor(IMAGENET_MEAN, device=device, dtype=dtype).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=device, dtype=dtype).view(3, 1, 1)
    return mean, std


def _resize_chw(x: torch.Tensor, size: int) -> torch.Tensor:
    """Bilinear resize of float ``[..., C, H, W]`` to ``[..., C, size, size]``.

    ``antialias=True`` because shrinking 224 -> 64 px without it aliases thin structures (TwoRoom's
    4-px walls) into broken lines. interpolate wants 4-D input, so leading dims are flattened.
    """
    lead = x.shape[:-3]
    x4 = x.reshape(-1, *x.shape[-3:])
    if x4.shape[0] == 0:
        return x.new_empty(*lead, x.shape[-3], size, size)
    x4 = F.interpolate(x4, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    return x4.reshape(*lead, *x4.shape[-3:])


def to_model_pixels(
    pixels: torch.Tensor, size: int | None = None, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """uint8 ``[..., H, W, 3]`` -> normalised float ``[..., 3, size, size]``.

    Divides by 255, optionally resizes (bilinear, antialiased) to ``size`` x ``size``, then applies the
    ImageNet mean/std of :mod:`aniso_rl.keys`. Runs on the input's device (convert on the GPU: the
    uint8 transfer is 4x smaller than a float one).

    Args:
        pixels: uint8 tensor ``[..., H, W, 3]`` (e.g. ``[B, T, H, W, 3]``).
        size: output side length; ``None`` keeps ``H x W``.
        dtype: floating output dtype.

    Returns:
        ``[..., 3, size, size]`` tensor of ``dtype``.

    Examples:
        >>> import torch
        >>> x = torch.full((2, 4, 64, 64, 3), 255, dtype=torch.uint8)
        >>> y = to_model_pixels(x, size=32)
        >>> y.shape
        torch.Size([2, 4, 3, 32, 32])
        >>> bool(torch.equal(from_model_pixels(y), torch.full((2, 4, 32, 32, 3), 255, dtype=torch.uint8)))
        True
    """
    if pixels.dtype != torch.uint8:
        raise TypeError(f"to_model_pixels expects uint8 pixels [..., H, W, 3], got dtype {pixels.dtype}")
    if pixels.ndim < 3 or pixels.shape[-1] != 3:
        raise ValueError(f"to_model_pixels expects pixels of shape [..., H, W, 3], got {tuple(pixels.shape)}")
    # contiguous CHW in one copy (downstream code may .view() it)
    x = pixels.movedim(-1, -3).to(dtype, memory_format=torch.contiguous_format).div_(255.0)
    if size is not None and tuple(x.shape[-2:]) != (size, size):
        x = _resize_chw(x, int(size))
    mean, std = _stats(x.device, dtype)
    return x.sub_(mean).div_(std)


def from_model_pixels(x: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`to_model_pixels` for plotting: float ``[..., 3, H, W]`` -> uint8 ``[..., H, W, 3]``.

    Examples:
        >>> import torch
        >>> px = torch.randint(0, 256, (5, 16, 16, 3), dtype=torch.uint8)
        >>> bool(torch.equal(from_model_pixels(to_model_pixels(px)), px))
        True
    """
    if x.ndim < 3 or x.shape[-3] != 3:
        raise ValueError(f"from_model_pixels expects [..., 3, H, W], got {tuple(x.shape)}")
    mean, std = _stats(x.device, x.dtype)
    x = (x * std + mean).mul(255.0).round_().clamp_(0, 255)
    return x.to(torch.uint8).movedim(-3, -1)


def resize_uint8_pixels(pixels: torch.Tensor, size: int) -> torch.Tensor:
    """Resize uint8 ``[..., H, W, 3]`` to uint8 ``[..., size, size, 3]`` (bilinear, antialiased, rounded).

    Used to shrink imported 224-px datasets once, at import time, rather than at every sample.

    Examples:
        >>> import torch
        >>> resize_uint8_pixels(torch.zeros(3, 224, 224, 3, dtype=torch.uint8), 64).shape
        torch.Size([3, 64, 64, 3])
    """
    if pixels.dtype != torch.uint8 or pixels.shape[-1] != 3:
        raise ValueError(f"expected uint8 pixels [..., H, W, 3], got {pixels.dtype} {tuple(pixels.shape)}")
    if tuple(pixels.shape[-3:-1]) == (size, size):
        return pixels
    x = _resize_chw(pixels.movedim(-1, -3).float(), int(size))
    return x.round_().clamp_(0, 255).to(torch.uint8).movedim(-3, -1).contiguous()
