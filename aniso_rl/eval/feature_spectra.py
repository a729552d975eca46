"""Measured feature spectra (paper App. "Realized representation geometry").

Shape letters: N probe samples, D latent dim.

Eigenvalues of the centred feature covariance on a fixed probe, normalised by their mean, and the
entropy effective rank exp(-sum p log p), p = eigenvalues / sum (the paper: 74-111 of 192).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ._model_input import default_preprocess

__all__ = ["effective_rank", "FeatureSpectrum", "feature_spectrum", "encode_probe"]


def effective_rank(eigenvalues) -> float:
    """Entropy effective rank exp(-sum_j p_j log p_j), p = l / sum(l), over p_j > 0.

    Example:
        >>> round(effective_rank(np.ones(192)), 6), effective_rank([5.0, 0.0, 0.0])
        (192.0, 1.0)
    """
    lam = np.clip(np.asarray(eigenvalues, dtype=np.float64).reshape(-1), 0.0, None)
    total = lam.sum()
    if total <= 0:
        raise ValueError("effective rank of an all-zero spectrum is undefined")
    p = lam[lam > 0] / total
    return float(np.exp(-(p * np.log(p)).sum()))


@dataclass
class FeatureSpectrum:
    """Eigenvalues of the centred feature covariance [D] (decreasing), normalised by their mean, and
    the entropy effective rank."""

    eigenvalues: np.ndarray
    normalized: np.ndarray
    effective_rank: float

    def to_dict(self) -> dict[str, Any]:
        return {"eigenvalues": self.eigenvalues.tolist(), "normalized": self.normalized.tolist(),
                "effective_rank": self.effective_rank}


def feature_spectrum(embeddings) -> FeatureSpectrum:
    """Spectrum of the centred covariance of probe embeddings [.., D] (flattened to [N, D]).

    Computed in float64 (eigenvalues a thousand times below the mean matter here: the paper quotes
    0.009 at index 100). Tiny negative eigenvalues from rounding are clipped to 0.

    Example:
        >>> z = torch.randn(4096, 8) * torch.tensor([3., 1, 1, 1, 1, 1, 1, 1])
        >>> fs = feature_spectrum(z)
        >>> fs.normalized.shape, bool(fs.normalized[0] > 3), 1 < fs.effective_rank < 8
        ((8,), True, True)
    """
    z = torch.as_tensor(embeddings).detach().double().cpu()
    z = z.reshape(-1, z.shape[-1])
    if z.shape[0] < 2:
        raise ValueError(f"need at least 2 probe embeddings, got {z.shape[0]}")
    zc = z - z.mean(0, keepdim=True)
    cov = zc.T @ zc / (z.shape[0] - 1)
    lam = torch.linalg.eigvalsh(cov).clamp_min(0.0).flip(0).numpy()
    if lam.sum() <= 0:
        raise ValueError("the probe embeddings are constant (collapsed representation)")
    return FeatureSpectrum(lam, lam / lam.mean(), effective_rank(lam))


def encode_probe(encode_fn: Callable[[Tensor], Tensor], pixels, *, batch_size: int = 256,
                 preprocess: Callable | None = None, device=None) -> Tensor:
    """Encode a fixed probe batch [N, ...] in chunks without gradients -> [N, D] (CPU).

    ``preprocess`` maps a chunk of pixels to the encoder input (default: uint8 [.., h, w, 3] through
    ``to_model_pixels``; float taken as ready).
    """
    preprocess = preprocess or default_preprocess
    out = []
    with torch.inference_mode():
        for i in range(0, len(pixels), batch_size):
            x = preprocess(pixels[i : i + batch_size])
            out.append(encode_fn(x if device is None else x.to(device)).cpu())
    return torch.cat(out)
