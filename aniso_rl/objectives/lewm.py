"""``LeWMLoss``: LeWM's JEPA objective (teacher-forced prediction MSE + lambda * Lambda-Reg).

Shape letters: B clips, T frames per clip (LeWM: 4), D latent dim, A action-block dim.

Per docs/lewm.md "Loss", on a [B, T] TensorDict, through the world model's TensorDictModules:

    encoder:        pixels [B, T, 3, H, W]  -> embedding [B, T, D]          (frames encoded independently)
    action_encoder: action [B, T, A]        -> action_embedding [B, T, D]   (the last block is unused)
    predictor:      (embedding, action_embedding)[:, :T-1] -> predicted_embedding [B, T-1, D]
                    (3 context frames predict frames 2-4)
    loss_prediction = mean((predicted_embedding - embedding[:, 1:])^2)   (over batch, time and features)
    loss_lambdareg  = LambdaRegLoss(embedding) = coeff * Reg(z)          (per time step over the batch,
                                                                          mean over T)

No stop-gradient, no EMA: the targets are the same encoder outputs. The regulariser term is a composed
:class:`~aniso_rl.objectives.LambdaRegLoss` reading the embedding key the encoder writes: ``SIGReg``
(LeWM, the default; Lambda-Reg at kappa = 1), ``LambdaReg`` (AnisoWM) or ``None`` (the ablation, only
when passed explicitly). The target logits of Lambda-Reg get gradient only from the regulariser term.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives import LossModule

from .. import keys
from ..validation import as_int, as_real
from .lambdareg import LambdaRegLoss
from .open_loop import open_loop_loss
from .regularizers import SIGReg

__all__ = ["LeWMLoss", "prediction_loss"]

_REDUCTIONS = ("mean", "sum", "none")
# Older checkpoints hold the regulariser on the loss itself: their prefix -> this layout's.
_LEGACY_PREFIXES = {"regularizer.": "lambdareg.regularizer."}
_LEGACY_COEFF, _COEFF = "coeff", "lambdareg.coeff"


class _LeWMRegularizer:
    """The default ``regularizer`` of :class:`LeWMLoss`: LeWM's ``SIGReg()``, built per loss.

    A sentinel, so that ``regularizer=None`` stays the explicit ablation."""

    def __repr__(self) -> str:
        return "SIGReg()"


LEWM_REGULARIZER = _LeWMRegularizer()


class LeWMLoss(LossModule):
    """LeWM / AnisoWM training loss on a batch of clips.

    Args:
        world_model: a :class:`~aniso_rl.modules.LeWorldModel` (its ``encoder``, ``action_encoder``
            and ``predictor`` TensorDictModules, ``set_keys`` / ``tensordict_keys`` and ``history``).
        regularizer: ``SIGReg(...)`` (LeWM), ``LambdaReg(D, kappa)`` (AnisoWM) or ``None`` (the
            ablation: prediction only, which collapses); it becomes ``loss.lambdareg``, a
            :class:`~aniso_rl.objectives.LambdaRegLoss` over [B, T, D] embeddings with
            ``time_dim=-2``. Left out, it is LeWM's: a fresh ``SIGReg()`` (1024 directions, 17 knots on
            [0, 3], seed 0) on the model's device; ``None`` must be passed explicitly.
        coeff: lambda (LeWM: 0.09), stored as ``loss.lambdareg.coeff`` (a schedulable buffer):
            ``loss.coeff = value`` (e.g. from a schedule each step) changes it in place.
        reduction: the reduction of the prediction term over its B x (T - 1) x D squared errors, as
            TorchRL losses name it: ``"mean"`` (default, LeWM's; a scalar), ``"sum"`` (a scalar, B (T - 1) D
            times the mean: 73,728 at LeWM's 128 x 3 x 192, so lambda would need the same factor to
            keep LeWM's balance) or ``"none"`` (the squared errors [B, T - 1, D]; ``.mean(-1)`` gives one
            value per predicted frame, ``.mean((-2, -1))`` one per clip, e.g. for prioritised replay).
            ``loss_lambdareg`` is a scalar whatever the reduction: the statistic is a property of the
            whole batch, not a sum over samples. The :class:`~aniso_rl.training.Trainer` needs scalar
            terms (``"mean"`` or ``"sum"``).
        open_loop_steps: S > 0 adds ``loss_open_loop`` = ``open_loop_coeff`` x the MSE of the model's own
            S-block rollout from each clip's first latent (:func:`~aniso_rl.objectives.open_loop_loss`, the
            computation a plan runs) against the clip's next S latents; clips then need T >= S + 1 frames,
            of which the teacher-forced term and the regulariser read the first ``history + 1`` (LeWM's
            window: the same terms as without the option, their BatchNorm batch holding all T frames).
            0 (default): LeWM's loss exactly, no ``loss_open_loop`` key. Needs ``reduction="mean"``.
        open_loop_coeff: its weight (>= 0; default 1: the teacher-forced term's).
        open_loop_stop_gradient: detach the term's targets (the encoded next frames): the encoder then learns
            from it only through the rollout's first latent (default False: gradient through both sides).

    Keys (``set_keys``; the defaults are the world model's keys when the loss is built):
    ``pixels`` (float [B, T, 3, H, W]) and ``action`` (z-scored blocks [B, T, A]) are read from the
    input; ``embedding`` [B, T, D], ``action_embedding`` [B, T, D] and ``predicted_embedding``
    [B, T - 1, D] are what the modules write and read in between. ``set_keys`` renames them in the
    world model's modules and in the regulariser term (which reads ``embedding``), so the keys always
    meet. The caller's TensorDict is not modified.

    Output: ``loss_prediction`` (see ``reduction``), ``loss_lambdareg`` (0 without regulariser),
    ``loss_open_loop`` (only with ``open_loop_steps``) and
    detached scalars ``embedding_std`` (mean per-dim std of z, a collapse monitor),
    ``lambdareg_statistic`` (at kappa = 1, SIGReg's statistic) and, with a ``LambdaReg``,
    ``target_condition_number``, ``target_variance_min/max`` (``out_keys`` lists exactly the keys
    written; the names are in :mod:`aniso_rl.keys`).

    Training: the target logits (``target_parameters()``) go in their own optimizer group with weight
    decay 0, and ``loss.attach(optimizer)`` clips them into the kappa box after every step.

    Checkpoints written before the regulariser moved into ``loss.lambdareg`` (keys ``coeff`` and
    ``regularizer.*``) load into this layout (``lambdareg.coeff``, ``lambdareg.regularizer.*``). A
    state_dict of another regulariser does not load (``load_state_dict`` raises ``RuntimeError``):
    kappa, num_directions (the entries ``lambdareg.regularizer.target.kappa`` and
    ``lambdareg.regularizer.num_directions``), D and the quadrature (num_knots, t_max) must match;
    state dicts written before those two entries existed are checked for D and the quadrature only.

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> from aniso_rl.objectives import LambdaReg
        >>> model = LeWorldModel(world_model_config("smoke"))
        >>> loss = LeWMLoss(model, LambdaReg(32, kappa=2.0, num_directions=64))
        >>> td = TensorDict({"pixels": torch.randn(8, 4, 3, 32, 32), "action": torch.randn(8, 4, 10)}, [8, 4])
        >>> out = loss(td)
        >>> out["loss_prediction"].shape, float(out["target_condition_number"])
        (torch.Size([]), 1.0)
        >>> (out["loss_prediction"] + out["loss_lambdareg"]).backward()
        >>> opt = torch.optim.AdamW([{"params": loss.model_parameters()},
        ...                          {"params": loss.target_parameters(), "weight_decay": 0.0}], lr=1.0)
        >>> handle = loss.attach(opt)
        >>> opt.step()
        >>> bool(loss.regularizer.target.condition_number() <= 2.0 + 1e-5)
        True

        Renaming a key renames it in the modules and in the regulariser term:

        >>> loss.set_keys(pixels=("obs", "pixels"), embedding="z")
        >>> model.encoder.in_keys, model.encoder.out_keys, loss.lambdareg.tensor_keys.embedding
        ([('obs', 'pixels')], ['z'], 'z')

        Without a regulariser argument the loss is LeWM's (SIGReg); the ablation is explicit:

        >>> type(LeWMLoss(model).regularizer).__name__, LeWMLoss(model, None).regularizer is None
        ('SIGReg', True)
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable keys: ``pixels``, ``action`` (inputs), ``embedding``, ``action_embedding``,
        ``predicted_embedding`` (what the world model's modules write and read in between)."""

        pixels: NestedKey = keys.PIXELS
        action: NestedKey = keys.ACTION
        embedding: NestedKey = keys.EMBEDDING
        action_embedding: NestedKey = keys.ACTION_EMBEDDING
        predicted_embedding: NestedKey = keys.PREDICTED_EMBEDDING

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self, world_model, regularizer: SIGReg | None = LEWM_REGULARIZER, *, coeff: float = 0.09,
        reduction: str = "mean", open_loop_steps: int = 0, open_loop_coeff: float = 1.0,
        open_loop_stop_gradient: bool = False,
    ):
        super().__init__()
        if regularizer is LEWM_REGULARIZER:
            params = next(iter(world_model.parameters()), None)
            regularizer = SIGReg() if params is None else SIGReg().to(params.device)
        if regularizer is not None and not isinstance(regularizer, SIGReg):
            raise TypeError(f"regularizer must be SIGReg, LambdaReg or None, got {type(regularizer).__name__}")
        if reduction not in _REDUCTIONS:
            raise ValueError(f"reduction must be one of {_REDUCTIONS}, got {reduction!r}")
        coeff = as_real("coeff", coeff, low=0.0)  # < 0 rewards collapse
        self.open_loop_steps = as_int("open_loop_steps", open_loop_steps, low=0)
        self.open_loop_coeff = as_real("open_loop_coeff", open_loop_coeff, low=0.0)
        if not isinstance(open_loop_stop_gradient, bool):
            raise TypeError(f"open_loop_stop_gradient must be a bool, got {open_loop_stop_gradient!r}")
        self.open_loop_stop_gradient = open_loop_stop_gradient
        if self.open_loop_steps and reduction != "mean":
            raise ValueError(f"open_loop_steps needs reduction='mean' (its term is a mean), got {reduction!r}")
        self.reduction = reduction
        self.world_model = world_model
        # time_dim=-2: one statistic per time step over the B clips of [B, T, D] embeddings, mean over T.
        self.lambdareg = None if regularizer is None else LambdaRegLoss.from_regularizer(
            regularizer, coeff=coeff, time_dim=-2)
        # Without a regulariser lambda weighs nothing; it is kept (not in the state_dict) so that a schedule
        # assigning loss.coeff works on the ablation too.
        self._coeff_without_regularizer = torch.tensor(coeff)
        # The model's keys are the loss's: the modules already write there (set_keys renames both).
        self.set_keys(**world_model.tensordict_keys())

    # ---- keys --------------------------------------------------------------------------------------
    def _forward_value_estimator_keys(self, **kwargs) -> None:
        # No value estimator: set_keys forwards every key to the modules that read or write it.
        k = self.tensor_keys
        self.world_model.set_keys(pixels=k.pixels, action=k.action, embedding=k.embedding,
                                  action_embedding=k.action_embedding, predicted_embedding=k.predicted_embedding)
        if self.lambdareg is not None:
            self.lambdareg.set_keys(embedding=k.embedding)

    @property
    def in_keys(self):
        return [self.tensor_keys.pixels, self.tensor_keys.action]

    @property
    def out_keys(self):
        out = [keys.LOSS_PREDICTION, keys.EMBEDDING_STD] + ([keys.LOSS_OPEN_LOOP] if self.open_loop_steps else [])
        return out + (self.lambdareg.out_keys if self.lambdareg is not None
                      else [keys.LOSS_LAMBDAREG, keys.LAMBDAREG_STATISTIC])

    # ---- the regulariser term ----------------------------------------------------------------------
    @property
    def regularizer(self) -> SIGReg | None:
        """The regulariser module (``SIGReg`` / ``LambdaReg``) inside ``lambdareg``, or ``None``."""
        return None if self.lambdareg is None else self.lambdareg.regularizer

    @property
    def coeff(self) -> Tensor:
        """lambda: ``lambdareg.coeff`` (a schedulable buffer; assigning a number changes it in place)."""
        return self._coeff_without_regularizer if self.lambdareg is None else self.lambdareg.coeff

    @coeff.setter
    def coeff(self, value) -> None:
        if self.lambdareg is None:
            value = as_real("coeff", value, low=0.0)  # as the constructor: < 0 rewards collapse
            self._coeff_without_regularizer = torch.as_tensor(value, dtype=torch.float32)
        else:
            self.lambdareg.coeff = value

    def clip_(self) -> None:
        """Clip the Lambda-Reg logits into the kappa box (a no-op for SIGReg / None)."""
        if self.lambdareg is not None:
            self.lambdareg.clip_()

    def attach(self, optimizer: torch.optim.Optimizer):
        """Clip the logits after every step of ``optimizer``: :meth:`LambdaRegLoss.attach
        <aniso_rl.objectives.LambdaRegLoss.attach>` of ``lambdareg``. Returns the hook handle (``None``
        without a regulariser: nothing to clip)."""
        return None if self.lambdareg is None else self.lambdareg.attach(optimizer)

    def target_variances(self) -> torch.Tensor | None:
        """The learned target's variances v [D] (detached, latent-coordinate order; ``model.pt`` records them),
        ``None`` without a learned target (SIGReg: LeWM's fixed N(0, I), or no regulariser)."""
        target = None if self.lambdareg is None else self.lambdareg.target
        return None if target is None else target.variances().detach()

    def target_parameters(self) -> list[torch.nn.Parameter]:
        """The regulariser's parameters (the target logits): their own group, weight decay 0."""
        return [] if self.lambdareg is None else list(self.lambdareg.parameters())

    def model_parameters(self) -> list[torch.nn.Parameter]:
        """The world model's trainable parameters (``requires_grad``; every one of LeWM's), in module order: the
        optimiser's model group. A frozen part (the frozen-encoder baseline's backbone) is left out, so no
        gradient step or weight decay ever changes it."""
        return [p for p in self.world_model.parameters() if p.requires_grad]

    # ---- checkpoints -------------------------------------------------------------------------------
    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                              error_msgs):
        # Checkpoints in the older layout (coeff and regularizer.* on the loss itself) load into
        # lambdareg.*; this runs before the children load, which then see the new names.
        for old, new in _LEGACY_PREFIXES.items():
            for key in [k for k in state_dict if k.startswith(prefix + old)]:
                state_dict[prefix + new + key[len(prefix + old):]] = state_dict.pop(key)
        if prefix + _LEGACY_COEFF in state_dict:
            value = state_dict.pop(prefix + _LEGACY_COEFF)
            if self.lambdareg is not None:
                state_dict.setdefault(prefix + _COEFF, value)
            else:
                self._coeff_without_regularizer = value.detach().clone()
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                                      error_msgs)

    # ---- the loss ----------------------------------------------------------------------------------
    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        k = self.tensor_keys
        pixels = tensordict.get(k.pixels, None)
        actions = tensordict.get(k.action, None)
        if pixels is None or actions is None:
            raise KeyError(f"LeWMLoss needs keys {k.pixels!r} and {k.action!r}")
        # With the open-loop term the clip is longer than LeWM's window: teacher forcing and the regulariser
        # read its first history + 1 frames, the rollout term all of them (one encoder pass).
        window = min(pixels.shape[1], self.world_model.history + 1) if self.open_loop_steps else None
        loss_pred, td = prediction_loss(self.world_model, pixels, actions, reduction=self.reduction,
                                        tensordict_keys=self._module_keys(), teacher_frames=window)
        if window is not None:
            loss_open = self.open_loop_coeff * open_loop_loss(
                self.world_model, td.get(k.embedding), td.get(k.action), self.open_loop_steps,
                stop_gradient_targets=self.open_loop_stop_gradient)
            td = td[:, :window]
        z = td.get(k.embedding)
        out = TensorDict({keys.LOSS_PREDICTION: loss_pred,
                          keys.EMBEDDING_STD: z.detach().float().std(0).mean(0).mean()}, batch_size=[])
        if window is not None:
            out.set(keys.LOSS_OPEN_LOOP, loss_open)
        if self.lambdareg is None:
            out.set(keys.LOSS_LAMBDAREG, torch.zeros((), device=loss_pred.device))
            out.set(keys.LAMBDAREG_STATISTIC, torch.zeros((), device=loss_pred.device))
        else:
            out.update(self.lambdareg(td))  # reads the embedding key the encoder wrote
        return out

    def _module_keys(self) -> dict[str, NestedKey]:
        k = self.tensor_keys
        return {"pixels": k.pixels, "action": k.action, "embedding": k.embedding,
                "action_embedding": k.action_embedding, "predicted_embedding": k.predicted_embedding}


def prediction_loss(world_model, pixels: Tensor, actions: Tensor, *, reduction: str = "mean",
                    tensordict_keys: dict[str, NestedKey] | None = None,
                    teacher_frames: int | None = None) -> tuple[Tensor, TensorDictBase]:
    """LeWM's teacher-forced prediction term, through the world model's TensorDictModules: the MSE between
    ``pred_proj(predictor(z_{1..T-1}, a_{1..T-1}))`` and ``z_{2..T}`` (``loss_prediction`` of
    :class:`LeWMLoss`, which calls it; so does :func:`aniso_rl.eval.teacher_forced_loss`).

    Args:
        world_model: a :class:`~aniso_rl.modules.LeWorldModel`, used in the mode it is in.
        pixels: float ``[B, T, 3, H, W]``; actions: ``[B, T, A]`` z-scored blocks, NaN (an episode's last
            row, whose block is unused) read as 0; 2 <= T <= ``world_model.history + 1``.
        reduction: ``"mean"``, ``"sum"`` or ``"none"`` (the squared errors ``[B, T - 1, D]``), in fp32.
        tensordict_keys: the keys the modules read and write (the names of
            ``world_model.tensordict_keys()``; ``None``: the model's own).
        teacher_frames: the loss over the first this many frames only (2 <= it <= ``history + 1``), every
            frame of the clip still encoded (``LeWMLoss``'s open-loop term reads the rest); ``None``: all T.

    Returns:
        ``(loss, td)``: the loss and the ``[B, T]`` TensorDict the modules wrote into (its embedding key
        holds ``z`` ``[B, T, D]``); the inputs are not modified.

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> model = LeWorldModel(world_model_config("smoke", action_dim=2))
        >>> loss, td = prediction_loss(model, torch.randn(3, 4, 3, 32, 32), torch.randn(3, 4, 2))
        >>> loss.shape, td["embedding"].shape
        (torch.Size([]), torch.Size([3, 4, 32]))
    """
    k = world_model.tensordict_keys() if tensordict_keys is None else tensordict_keys
    if pixels.ndim != 5 or actions.ndim != 3 or pixels.shape[:2] != actions.shape[:2]:
        raise ValueError(f"expected {k['pixels']!r} [B, T, 3, H, W] and {k['action']!r} [B, T, A] with the same "
                         f"B, T; got {tuple(pixels.shape)} and {tuple(actions.shape)}")
    t = pixels.shape[1] if teacher_frames is None else as_int("teacher_frames", teacher_frames, low=2)
    ctx = t - 1
    if not 1 <= ctx <= world_model.history or t > pixels.shape[1]:
        raise ValueError(f"clips of T = {t} frames need 2 <= T <= history + 1 = {world_model.history + 1}"
                         + ("" if teacher_frames is None else f" and <= the clip's {pixels.shape[1]} frames"))
    # A [B, T] TensorDict of its own: the modules write into it, not into the caller's batch, and
    # NaN actions (the last row of every episode in the reference data) are replaced by 0 there.
    td = TensorDict(batch_size=pixels.shape[:2])
    td.set(k["pixels"], pixels)
    td.set(k["action"], torch.nan_to_num(actions, nan=0.0))
    world_model.encoder(td)  # embedding [B, T, D]
    world_model.action_encoder(td)  # action_embedding [B, T, D]
    context = td[:, :ctx]  # frames 1 .. T-1 and their action blocks predict frames 2 .. T
    world_model.predictor(context)  # predicted_embedding [B, T-1, D]
    z, pred = td.get(k["embedding"]), context.get(k["predicted_embedding"])
    return F.mse_loss(pred.float(), z[:, 1:t].float(), reduction=reduction), td
