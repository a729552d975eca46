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
from tensordict import TensorDictBase

from ..modules.utils import eval_mode
from ..modules.world_model import LeWorldModel
from ..objectives.lewm import prediction_loss

__all__ = ["teacher_forced_loss"]


@torch.no_grad()
def teacher_forced_loss(world_model: LeWorldModel, sample: Callable[[], TensorDictBase], *, num_batches: int,
                        pixels_key: str = "pixels", action_key: str = "action") -> float:
    """Mean over ``num_batches`` sampled clip batches of LeWM's prediction loss
    (:func:`aniso_rl.objectives.prediction_loss`, ``LeWMLoss``'s ``loss_prediction``: the MSE between
    ``pred_proj(predictor(z_{1..T-1}, a_{1..T-1}))`` and ``z_{2..T}``), the model in eval mode (no dropout,
    BatchNorm running statistics), in fp32. Each module's train / eval mode is restored
    (:func:`~aniso_rl.modules.eval_mode`).

    Args:
        world_model: a :class:`~aniso_rl.modules.LeWorldModel`.
        sample: returns a clip batch ``[B, T]`` with ``pixels_key`` ``[B, T, 3, H, W]`` and ``action_key``
            ``[B, T, A]`` (e.g. ``make_clip_replay_buffer(..., split="val").sample``); T >= 2. A longer clip
            than LeWM's window (a run trained with the open-loop term) is scored on its first history + 1
            frames, so the number compares across runs.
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
    total = 0.0
    with eval_mode(world_model):
        for _ in range(int(num_batches)):
            td = sample()
            window = world_model.history + 1  # LeWM's window, whatever the clip length
            # fp32 inputs; the model's own keys, so that its modules read and write where they do in training
            loss, _ = prediction_loss(world_model, td.get(pixels_key)[:, :window].float(),
                                      td.get(action_key)[:, :window].float())
            total += float(loss)
    return total / int(num_batches)
