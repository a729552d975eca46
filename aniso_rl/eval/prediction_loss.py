"""Teacher-forced prediction loss of a trained world model on clips of a chosen split.

Training logs the prediction loss of the batches it trains on, with dropout on. Whether more data or more
steps would help a run is a different question: how the loss on held-out episodes compares with the loss
on training episodes, both with the model in eval mode. ``recipes/train_lewm.py`` records both after
training (``result.json``: ``prediction_loss``); on the cpu preset they read, held-out / train on 4,096 clips
each: Cube 1.20 (some overfitting: 2,000 episodes), PushT 1.07, Reacher 1.02, TwoRoom 1.03. Use a few
thousand clips: with 1,024 the ratio for one Cube model ranged 1.09-1.38 over sampling seeds.
"""

from __future__ import annotations

from typing import Callable

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase

from ..modules.world_model import LeWorldModel

__all__ = ["teacher_forced_loss"]


@torch.no_grad()
def teacher_forced_loss(world_model: LeWorldModel, sample: Callable[[], TensorDictBase], *, num_batches: int,
                        pixels_key: str = "pixels", action_key: str = "action") -> float:
    """Mean over ``num_batches`` sampled clip batches of LeWM's prediction loss (eq. of the LeWM loss: MSE
    between ``pred_proj(predictor(z_{1..T-1}, a_{1..T-1}))`` and ``z_{2..T}``), the model in eval mode
    (no dropout, BatchNorm running statistics), in fp32. The model's train / eval mode is restored.

    Args:
        world_model: a :class:`~aniso_rl.modules.LeWorldModel`.
        sample: returns a clip batch ``[B, T]`` with ``pixels_key`` ``[B, T, 3, H, W]`` and ``action_key``
            ``[B, T, A]`` (e.g. ``make_clip_replay_buffer(..., split="val").sample``); 2 <= T <= history + 1.
        num_batches: how many batches to average (>= 1).

    Returns:
        The mean loss (a Python float).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> model = LeWorldModel(world_model_config("smoke", action_dim=2))
        >>> batch = lambda: TensorDict({"pixels": torch.randn(4, 4, 3, 32, 32), "action": torch.randn(4, 4, 2)}, [4, 4])
        >>> loss = teacher_forced_loss(model, batch, num_batches=2)
        >>> loss > 0 and model.training
        True
    """
    if int(num_batches) < 1:
        raise ValueError(f"num_batches must be >= 1, got {num_batches}")
    was_training = world_model.training
    world_model.eval()
    try:
        total = 0.0
        for _ in range(int(num_batches)):
            td = sample()
            pixels, actions = td.get(pixels_key), td.get(action_key)
            if pixels.ndim != 5 or actions.ndim != 3 or pixels.shape[:2] != actions.shape[:2]:
                raise ValueError(f"expected {pixels_key!r} [B, T, 3, H, W] and {action_key!r} [B, T, A] with the "
                                 f"same B, T; got {tuple(pixels.shape)} and {tuple(actions.shape)}")
            ctx = pixels.shape[1] - 1
            if not 1 <= ctx <= world_model.history:
                raise ValueError(f"clips of T = {ctx + 1} frames need 2 <= T <= history + 1 = {world_model.history + 1}")
            z = world_model.encode(pixels.float())
            # the last row of an episode has a NaN action (the reference's convention); LeWMLoss zeroes it
            a = world_model.encode_actions(torch.nan_to_num(actions.float(), nan=0.0))
            pred = world_model.predict(z[:, :ctx], a[:, :ctx])
            total += float(F.mse_loss(pred.float(), z[:, 1:].float()))
        return total / int(num_batches)
    finally:
        world_model.train(was_training)
