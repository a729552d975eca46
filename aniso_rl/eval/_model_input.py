"""The default pixel conversion of the diagnostics: stored frames -> the encoder's input."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = ["default_preprocess"]


def default_preprocess(pixels) -> Tensor:
    """uint8 [.., h, w, 3] -> normalised float [.., 3, h, w] (``to_model_pixels``, no resize); float input
    is taken as model-ready.

    Example:
        >>> default_preprocess(np.zeros((2, 8, 8, 3), dtype=np.uint8)).shape
        torch.Size([2, 3, 8, 8])
    """
    x = torch.as_tensor(np.asarray(pixels)) if not isinstance(pixels, Tensor) else pixels
    if x.dtype == torch.uint8:
        from aniso_rl.envs.pixels import to_model_pixels

        return to_model_pixels(x)
    return x.float()
