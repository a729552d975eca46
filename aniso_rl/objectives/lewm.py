"""``LeWMLoss``: LeWM's JEPA objective (teacher-forced prediction MSE + lambda * regulariser).

Shape letters: B clips, T frames per clip (LeWM: 4), D latent dim, A action-block dim.

Per docs/lewm.md "Loss":

    z   = encode(pixels)                       [B, T, D]   (frames encoded independently)
    u   = action_encoder(actions)              [B, T, D]   (the last block is unused)
    z^  = pred_proj(predictor(z[:, :T-1], u[:, :T-1]))     (3 context frames predict frames 2-4)
    loss_prediction = mean((z^ - z[:, 1:])^2)              (over batch, time and features)
    loss_lambdareg  = coeff * Reg(z)                       (per time step over the batch, mean over T)

No stop-gradient, no EMA: the targets are the same encoder outputs. The regulariser is injectable:
``SIGReg`` (LeWM), ``LambdaReg`` (AnisoWM) or ``None`` (ablation). The target logits of Lambda-Reg get
gradient only from the regulariser term.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from .. import keys
from ..validation import as_real
from .regularizers import LambdaReg, SIGReg

__all__ = ["LeWMLoss"]

_REDUCTIONS = ("mean", "sum", "none")
# What GaussianTarget.diagnostics() writes (a LambdaReg only).
_TARGET_DIAGNOSTICS = ("target_condition_number", "target_variance_min", "target_variance_max")


class LeWMLoss(LossModule):
    """LeWM / AnisoWM training loss on a batch of clips.

    Args:
        world_model: a :class:`~aniso_rl.modules.LeWorldModel` (anything with ``encode``,
            ``encode_actions``, ``predict`` and ``history``).
        regularizer: ``SIGReg()``, ``LambdaReg(D, kappa)`` or ``None``.
        coeff: lambda (LeWM: 0.09). A schedulable buffer: assign ``loss.coeff = value`` (e.g. from a
            schedule each step) to change it in place.
        reduction: the reduction of the prediction term over its B x (T - 1) x D squared errors, as
            TorchRL losses name it: ``"mean"`` (default, LeWM's; a scalar), ``"sum"`` (a scalar, B (T - 1) D
            times the mean: 73,728 at LeWM's 128 x 3 x 192, so lambda would need the same factor to
            keep LeWM's balance) or ``"none"`` (the squared errors [B, T - 1, D]; ``.mean(-1)`` gives one
            value per predicted frame, ``.mean((-2, -1))`` one per clip, e.g. for prioritised replay).
            ``loss_lambdareg`` is a scalar whatever the reduction: the statistic is a property of the
            whole batch, not a sum over samples. The :class:`~aniso_rl.training.Trainer` needs scalar
            terms (``"mean"`` or ``"sum"``).

    Keys (``set_keys``): ``pixels`` (float [B, T, 3, H, W]), ``action`` (z-scored blocks [B, T, A]).

    Output: ``loss_prediction`` (see ``reduction``), ``loss_lambdareg`` (0 without regulariser) and
    detached scalars ``regularizer_statistic``, ``embedding_std`` (mean per-dim std of z, a collapse
    monitor) and, with a ``LambdaReg``, ``target_condition_number``, ``target_variance_min/max``
    (``out_keys`` lists exactly the keys written).

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> model = LeWorldModel(world_model_config("smoke"))
        >>> loss = LeWMLoss(model, LambdaReg(32, kappa=2.0, num_directions=64))
        >>> td = TensorDict({"pixels": torch.randn(8, 4, 3, 32, 32), "action": torch.randn(8, 4, 10)}, [8, 4])
        >>> out = loss(td)
        >>> (out["loss_prediction"] + out["loss_lambdareg"]).backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable keys: ``pixels`` (normalised float frames) and ``action`` (action blocks)."""

        pixels: NestedKey = keys.PIXELS
        action: NestedKey = keys.ACTION

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    _schedulable_buffers = frozenset({"coeff"})

    def __init__(
        self, world_model, regularizer: SIGReg | None = None, *, coeff: float = 0.09, reduction: str = "mean"
    ):
        super().__init__()
        if regularizer is not None and not isinstance(regularizer, SIGReg):
            raise TypeError(f"regularizer must be SIGReg, LambdaReg or None, got {type(regularizer).__name__}")
        if reduction not in _REDUCTIONS:
            raise ValueError(f"reduction must be one of {_REDUCTIONS}, got {reduction!r}")
        self.reduction = reduction
        self.world_model = world_model
        self.regularizer = regularizer
        self.register_buffer("coeff", torch.tensor(as_real("coeff", coeff, low=0.0)))  # < 0 rewards collapse

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self):
        return [self.tensor_keys.pixels, self.tensor_keys.action]

    @property
    def out_keys(self):
        out = [keys.LOSS_PREDICTION, keys.LOSS_LAMBDAREG, "regularizer_statistic", "embedding_std"]
        if isinstance(self.regularizer, LambdaReg):
            out += list(_TARGET_DIAGNOSTICS)
        return out

    def clip_(self) -> None:
        """Clip the Lambda-Reg logits (no-op for SIGReg / None); call after every optimizer step."""
        if isinstance(self.regularizer, LambdaReg):
            self.regularizer.target.clip_()

    def target_parameters(self) -> list[torch.nn.Parameter]:
        """The regulariser's parameters (the target logits): their own group, weight decay 0."""
        return [] if self.regularizer is None else list(self.regularizer.parameters())

    def model_parameters(self) -> list[torch.nn.Parameter]:
        return list(self.world_model.parameters())

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pixels = tensordict.get(self.tensor_keys.pixels, None)
        actions = tensordict.get(self.tensor_keys.action, None)
        if pixels is None or actions is None:
            raise KeyError(f"LeWMLoss needs keys {self.tensor_keys.pixels!r} and {self.tensor_keys.action!r}")
        if pixels.ndim != 5 or actions.ndim != 3 or pixels.shape[:2] != actions.shape[:2]:
            raise ValueError(f"expected pixels [B, T, 3, H, W] and actions [B, T, A] with the same B, T; got "
                             f"{tuple(pixels.shape)} and {tuple(actions.shape)}")
        t = pixels.shape[1]
        ctx = t - 1
        if not 1 <= ctx <= self.world_model.history:
            raise ValueError(f"clips of T = {t} frames need 2 <= T <= history + 1 = {self.world_model.history + 1}")
        # NaN actions (the last row of every episode in the reference data) are replaced by 0.
        actions = torch.nan_to_num(actions, nan=0.0)
        z = self.world_model.encode(pixels)  # [B, T, D]
        u = self.world_model.encode_actions(actions)  # [B, T, D]
        pred = self.world_model.predict(z[:, :ctx], u[:, :ctx])
        loss_pred = F.mse_loss(pred.float(), z[:, 1:].float(), reduction=self.reduction)
        out = {keys.LOSS_PREDICTION: loss_pred, "embedding_std": z.detach().float().std(0).mean(0).mean()}
        if self.regularizer is None:
            out[keys.LOSS_LAMBDAREG] = torch.zeros((), device=loss_pred.device)
            out["regularizer_statistic"] = torch.zeros((), device=loss_pred.device)
        else:
            stat = self.regularizer(z.transpose(0, 1))  # T slices of N = B
            out[keys.LOSS_LAMBDAREG] = self.coeff * stat
            out["regularizer_statistic"] = stat.detach()
            if isinstance(self.regularizer, LambdaReg):
                out.update(self.regularizer.target.diagnostics())
        return TensorDict(out, batch_size=[])
