"""``LambdaRegLoss``: Lambda-Reg as a standalone, pluggable TorchRL ``LossModule``.

It reads embeddings from a TensorDict (it never runs an encoder), so it can be added to any pipeline
whose encoder writes its latent into the TensorDict (Dreamer-style world models, TD-MPC-style agents,
PPO/SAC pixel encoders): sum its ``loss_lambdareg`` with the pipeline's own ``loss_*`` terms. The
project's own loss is its first user: :class:`~aniso_rl.objectives.LeWMLoss` runs the world model's
modules and hands the embedding key the encoder writes to a composed ``LambdaRegLoss``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives import LossModule

from .. import keys
from ..validation import as_int, as_real
from .regularizers import LambdaReg, SIGReg

__all__ = ["LambdaRegLoss", "check_one_trajectory_per_slice", "slice_embeddings", "unflatten_slices"]

# What SliceSampler(pad_output=True) writes: True on real steps, False on the padding (repeats of a
# short slice's last step). TorchRL's LossModule.loss_mask_key "auto" also looks here.
SLICE_SAMPLER_MASK = ("collector", "mask")


def slice_embeddings(z: Tensor, time_dim: int | None) -> Tensor:
    """Arrange embeddings [*batch, D] as statistic slices [T, N, D].

    ``time_dim`` indexes ``z`` (negative values count from the end; it may not be the feature dim):
    each index along it is one slice, every other leading dim is flattened into N. ``None`` makes all
    leading dims one slice (T = 1). LeWM uses [B, T, D] with ``time_dim=-2``: T = 4 slices of N = B.
    """
    if z.ndim < 2:
        raise ValueError(f"embeddings must be [*batch, D] with at least one batch dim, got {tuple(z.shape)}")
    if time_dim is None:
        return z.reshape(1, -1, z.shape[-1])
    dim = time_dim % z.ndim if -z.ndim <= time_dim < z.ndim else None
    if dim is None or dim == z.ndim - 1:
        raise ValueError(
            f"time_dim={time_dim} is not a batch dim of embeddings with shape {tuple(z.shape)} "
            f"(for [N, D] inputs without a time dim pass time_dim=None)"
        )
    if z.ndim == 2:
        raise ValueError(
            f"embeddings of shape {tuple(z.shape)} have no time dim besides N; pass time_dim=None "
            f"for one slice, slice_len=T for a flat [B * T] SliceSampler batch, or give [*batch, T, D]"
        )
    return z.movedim(dim, 0).reshape(z.shape[dim], -1, z.shape[-1])


def unflatten_slices(z: Tensor, slice_len: int) -> Tensor:
    """Reshape a flat batch of slices [B * T, D] (``SliceSampler``'s default layout) to [B, T, D].

    The sampler concatenates B slices of T = ``slice_len`` consecutive frames, slice after slice, so
    row b of the result is slice b in time order.

    Example:
        >>> unflatten_slices(torch.randn(512, 32), 4).shape
        torch.Size([128, 4, 32])
    """
    if not isinstance(z, Tensor) or z.ndim != 2:
        shape = tuple(z.shape) if isinstance(z, Tensor) else type(z).__name__
        raise ValueError(f"slice_len reshapes a flat batch of embeddings [B * T, D], got {shape}; for "
                         f"embeddings already shaped [B, T, D] (e.g. output_layout='batch_time') leave "
                         f"slice_len=None")
    if z.shape[0] % slice_len:
        raise ValueError(f"a flat batch of {z.shape[0]} embeddings is not a whole number of slices of "
                         f"slice_len={slice_len}: sample with SliceSampler(slice_len={slice_len}, "
                         f"strict_length=True) and a batch_size that is a multiple of {slice_len}")
    return z.reshape(z.shape[0] // slice_len, slice_len, z.shape[-1])


def check_one_trajectory_per_slice(trajectory: Tensor, slice_len: int, mask: Tensor | None = None, *,
                                   key: NestedKey = keys.EPISODE) -> None:
    """Raise ``ValueError`` if a slice of a flat batch holds rows of several trajectories.

    ``trajectory``: the ids [B * T] (or [B * T, 1]) of a flat batch cut into slices of ``slice_len``
    rows; ``mask`` (optional, [B * T] or [B, T] bool): only the valid rows are compared (padding
    repeats its slice's last step anyway). The error names the first offending slice, its rows and
    its ids.

    Example:
        >>> check_one_trajectory_per_slice(torch.tensor([1, 1, 1, 1, 6, 6, 6, 7]), 4)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: slice 1 (rows 4-7 of the flat batch) spans trajectories [6, 6, 6, 7] (key 'episode'): ...
    """
    ids = trajectory
    while ids.ndim > 1 and ids.shape[-1] == 1:
        ids = ids.squeeze(-1)
    if ids.ndim != 1 or ids.shape[0] % slice_len:
        raise ValueError(f"the trajectory ids {key!r} of a flat batch must be [B * T] with T = slice_len = "
                         f"{slice_len}, got shape {tuple(trajectory.shape)}")
    ids = ids.reshape(-1, slice_len)
    valid = torch.ones_like(ids, dtype=torch.bool) if mask is None else mask.reshape(ids.shape)
    first = ids.gather(1, valid.to(torch.uint8).argmax(1, keepdim=True))  # the first valid row's id
    bad = ((ids != first) & valid).any(1)
    if bool(bad.any()):
        b = int(bad.to(torch.uint8).argmax())
        raise ValueError(
            f"slice {b} (rows {b * slice_len}-{(b + 1) * slice_len - 1} of the flat batch) spans trajectories "
            f"{ids[b].tolist()} (key {key!r}): the statistic's time slices would mix steps of different "
            f"episodes. SliceSampler(strict_length=False) returns shorter slices for short episodes, and a "
            f"flat batch cut every slice_len={slice_len} rows joins them. Sample with strict_length=True "
            f"(the default), or pad_output=True (its mask leaves the padding out), or "
            f"output_layout='batch_time' without slice_len.")


class LambdaRegLoss(LossModule):
    """Lambda-Reg (AnisoWM) or SIGReg (``kappa=1``, LeWM) on embeddings read from a TensorDict.

    Args:
        dim: latent dimension D.
        kappa: anisotropy bound of the learnable target (>= 1; 1 = SIGReg exactly). Paper: 2.
        coeff: the weight lambda of the regulariser (LeWM / AnisoWM: 0.09). A schedulable buffer:
            ``loss.coeff = 0.05`` changes it in place. Its effective weight grows with N (below).
        time_dim: the dim of the embedding tensor holding time: one statistic per slice, averaged
            (LeWM: [B, T, D] with ``time_dim=-2``). ``None``: all samples form one slice.
        slice_len: T, for the flat batches of a TorchRL ``SliceSampler`` (``rb.sample()`` returns
            [B * T] by default, slice after slice): the embeddings [B * T, D] are reshaped to
            [B, T, D] (B * T must be divisible by T, and each slice must have T frames:
            ``strict_length=True``, the sampler's default), then sliced along ``time_dim``.
            ``None`` (default): the embeddings keep their shape, e.g. [B, T, D] from
            ``SliceSampler(..., output_layout="batch_time")``.
        check_finite: raise ``ValueError`` on NaN / inf embeddings (valid rows only): ``None``
            (default) checks only CPU tensors (free there) and skips the check on accelerators, where
            it would be a host sync per call: a NaN then makes ``loss_lambdareg`` NaN, which the
            :class:`~aniso_rl.training.Trainer` reports as ``FloatingPointError`` at its next log step
            or checkpoint. ``True``: always check (one sync per call); ``False``: never.
        warn_collapse: warn once when the embeddings sit at the collapse point (the statistic at its
            point-mass value r_N(0) = 0.40205 N): see :class:`~aniso_rl.objectives.SIGReg`. ``None``
            (default): on CPU tensors; ``True``: also on accelerators; ``False``: never.
        num_directions, num_knots, seed, process_group: see :class:`~aniso_rl.objectives.SIGReg`.

    Keys (``set_keys``): ``embedding`` (default ``"embedding"``, nested keys allowed) and
    ``trajectory`` (default ``"episode"``, SliceSampler's ``traj_key``; read only with ``slice_len``).

    Padding (TorchRL's ``loss_mask_key``): rows whose mask is ``False`` are left out of the
    statistic. The default key is ``("collector", "mask")``, what ``SliceSampler(pad_output=True)``
    (and ``output_layout="batch_time"`` with ``strict_length=False``) writes, used only when present
    in the input; ``"auto"`` adds TorchRL's ``"shifted_valid"``, a key names another bool entry,
    ``None`` disables it. The mask has the embeddings' batch shape (a trailing singleton allowed) and
    is sliced like them, so each time slice t has its own count N_t of valid rows: its statistic is
    N_t sum_k w_k |ecf_t - cf|^2 over those rows alone, bit for bit what that slice would give
    without its padding, whatever the padded rows hold (NaN included; they get zero gradient). With
    ``process_group`` the counts are summed over the ranks. A slice needs 2 valid rows. A partial
    mask is gathered slice by slice (a few host syncs per call on an accelerator); an all-``True``
    mask gives the unmasked result bit for bit.

    Episodes: with ``slice_len`` and a ``trajectory`` entry in the input, a slice whose (valid) rows
    come from more than one trajectory raises ``ValueError`` naming it:
    ``SliceSampler(strict_length=False)`` returns short slices for short episodes, and cutting its
    flat batch every ``slice_len`` rows would join them across episodes (rows of episodes
    [6, 6, 6, 7]). This reads the ids (one host sync per call on an accelerator; leave the key out
    of the batch to skip it).

    Shapes: embedding [*batch, D] with ``time_dim`` among the batch dims ([B, T, D]: T slices of
    N = B), or [B * T, D] with ``slice_len=T``. Output: scalars.

    Output TensorDict: ``loss_lambdareg`` = coeff * statistic (the only term with gradient), and
    detached diagnostics ``lambdareg_statistic``, ``target_condition_number``,
    ``target_variance_min``, ``target_variance_max`` (the names are in :mod:`aniso_rl.keys`). At
    kappa = 1 Lambda-Reg is SIGReg, so these are SIGReg's term and statistic; a loss built with
    :meth:`from_regularizer` around a bare ``SIGReg`` writes no ``target_*`` keys (``out_keys`` lists
    exactly the keys written).

    The statistic, and so coeff's effective weight, scales with N, the samples per slice:
    ``N * sum_k w_k |ecf - cf|^2`` is about 1 for Gaussian embeddings at any N (measured 1.03-1.09
    for N = 8..512, D = 192, 1024 directions) but 0.402 N for embeddings collapsed to a point
    (12.9 at N = 32, 51.5 at N = 128; 34 and 133 for a point off the origin). LeWM's lambda = 0.09 was
    tuned at N = 128 per time step (batch 128, ``time_dim=-2``): with N = 32 per slice the pull
    against collapse is 4x weaker; to keep LeWM's balance scale coeff by 128 / N.

    Its only parameters are the target logits: give them their own optimizer group with weight decay 0
    and call ``loss.attach(optimizer)`` once: it projects them into the kappa box after every step
    (:meth:`clip_`, a step post-hook). The loss is the one owner of that hook.

    Example:
        >>> from tensordict import TensorDict
        >>> loss = LambdaRegLoss(dim=32, kappa=2.0, num_directions=128)
        >>> td = TensorDict({"embedding": torch.randn(128, 4, 32, requires_grad=True)}, [128, 4])
        >>> out = loss(td)
        >>> sorted(out.keys())[:2]
        ['lambdareg_statistic', 'loss_lambdareg']
        >>> out["loss_lambdareg"].backward()
        >>> loss.target.alpha.grad.shape
        torch.Size([32])

        Clipping after every optimizer step (a large learning rate would leave the box otherwise):

        >>> opt = torch.optim.SGD(loss.parameters(), lr=1e4)
        >>> handle = loss.attach(opt)
        >>> opt.step()
        >>> bool(loss.target.condition_number() <= 2.0 + 1e-5)
        True

        A flat replay batch ([B * T] from ``SliceSampler(slice_len=4)``, B = 128 slices):

        >>> batch = TensorDict({"embedding": torch.randn(512, 32)}, [512])
        >>> flat = LambdaRegLoss(dim=32, num_directions=128, slice_len=4)(batch)
        >>> shaped = LambdaRegLoss(dim=32, num_directions=128)(batch.reshape(128, 4))
        >>> bool(flat["loss_lambdareg"] == shaped["loss_lambdareg"])
        True

        Padding (``("collector", "mask")`` False) does not enter the statistic, whatever it holds:

        >>> mask = torch.ones(512, dtype=torch.bool); mask[3:64:4] = False  # the 4th step of slices 0-15
        >>> padded = batch.clone(); padded["embedding"][~mask] = float("nan")
        >>> padded["collector", "mask"] = mask
        >>> float(LambdaRegLoss(dim=32, num_directions=128, slice_len=4)(padded)["loss_lambdareg"]) > 0
        True
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable keys: ``embedding`` (the latent z [*batch, D] to regularise), ``trajectory``
        (the trajectory ids of a flat SliceSampler batch, checked with ``slice_len``)."""

        embedding: NestedKey = keys.EMBEDDING
        trajectory: NestedKey = keys.EPISODE

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    _schedulable_buffers = frozenset({"coeff"})
    # TorchRL's loss_mask_key: by default only the padding mask of SliceSampler(pad_output=True), not
    # "auto"'s "shifted_valid" (a value-target flag: the embeddings of those rows are valid samples).
    _loss_mask_key = SLICE_SAMPLER_MASK

    def __init__(
        self,
        dim: int,
        kappa: float = 2.0,
        *,
        coeff: float = 0.09,
        time_dim: int | None = -2,
        slice_len: int | None = None,
        check_finite: bool | None = None,
        warn_collapse: bool | None = None,
        num_directions: int = 1024,
        num_knots: int = 17,
        seed: int | None = 0,
        process_group=None,
    ):
        super().__init__()
        regularizer = LambdaReg(
            dim, kappa, num_directions=num_directions, num_knots=num_knots, seed=seed, process_group=process_group,
            check_finite=check_finite, warn_collapse=warn_collapse,
        )
        self._setup(regularizer, coeff, time_dim, slice_len)

    @classmethod
    def from_regularizer(
        cls, regularizer: SIGReg, *, coeff: float = 0.09, time_dim: int | None = -2, slice_len: int | None = None
    ) -> "LambdaRegLoss":
        """The loss around a regulariser built elsewhere (``coeff``, ``time_dim``, ``slice_len`` as above).

        ``regularizer``: a :class:`~aniso_rl.objectives.LambdaReg` (its target is learned, clipped by
        :meth:`attach`, and reported in the ``target_*`` diagnostics) or a bare
        :class:`~aniso_rl.objectives.SIGReg` (LeWM: no parameters, no ``target_*`` keys; the same
        statistic as ``LambdaReg(kappa=1)``, bit for bit). ``LeWMLoss`` builds its term this way.

        Example:
            >>> from aniso_rl.objectives import SIGReg
            >>> from tensordict import TensorDict
            >>> loss = LambdaRegLoss.from_regularizer(SIGReg(num_directions=64), coeff=0.09)
            >>> td = TensorDict({"embedding": torch.randn(16, 4, 8)}, [16, 4])
            >>> sorted(loss(td).keys())
            ['lambdareg_statistic', 'loss_lambdareg']
        """
        if not isinstance(regularizer, SIGReg):
            raise TypeError(f"regularizer must be SIGReg or LambdaReg, got {type(regularizer).__name__}")
        # An alternative constructor: __init__ builds its own LambdaReg, this one adopts the given module.
        loss = cls.__new__(cls)
        LossModule.__init__(loss)
        loss._setup(regularizer, coeff, time_dim, slice_len)
        return loss

    def _setup(self, regularizer: SIGReg, coeff: float, time_dim: int | None, slice_len: int | None) -> None:
        self.regularizer = regularizer
        self.time_dim = time_dim
        self.slice_len = None if slice_len is None else as_int("slice_len", slice_len, low=1)
        self.register_buffer("coeff", torch.tensor(as_real("coeff", coeff, low=0.0)))  # < 0 rewards collapse

    def __setattr__(self, name: str, value) -> None:
        # ``loss.coeff = value`` (TorchRL's schedulable-buffer assignment) is validated like the constructor's
        # argument: a negative lambda rewards collapse, NaN makes every loss NaN.
        if name == "coeff" and "_buffers" in self.__dict__ and "coeff" in self._buffers:
            value = as_real("coeff", value, low=0.0)
        super().__setattr__(name, value)

    @property
    def in_keys(self):
        return [self.tensor_keys.embedding]

    @property
    def out_keys(self):
        out = [keys.LOSS_LAMBDAREG, keys.LAMBDAREG_STATISTIC]
        if self.target is not None:
            out += [keys.TARGET_CONDITION_NUMBER, keys.TARGET_VARIANCE_MIN, keys.TARGET_VARIANCE_MAX]
        return out

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        # No value estimator: the loss reads only the embedding key.
        pass

    @property
    def target(self):
        """The learned :class:`~aniso_rl.objectives.GaussianTarget` (``None`` around a bare SIGReg)."""
        return getattr(self.regularizer, "target", None)

    def clip_(self) -> None:
        """Project the target logits into the kappa box (a no-op around a bare SIGReg)."""
        if self.target is not None:
            self.target.clip_()

    def attach(self, optimizer: torch.optim.Optimizer):
        """Call :meth:`clip_` after every step of ``optimizer`` (a step post-hook); returns its handle.

        The one way the logits are kept in the box during training (``handle.remove()`` detaches it);
        ``LeWMLoss.attach`` delegates here.
        """
        return optimizer.register_step_post_hook(lambda *_: self.clip_())

    def _valid_mask(self, tensordict: TensorDictBase, z: Tensor) -> Tensor | None:
        """The AND of the ``loss_mask_key`` entries present in the input, [*batch] bool, or ``None``."""
        mask = None
        for key in self._loss_mask_keys():
            m = tensordict.get(key, None)
            if m is None:
                continue
            while m.ndim > z.ndim - 1 and m.shape[-1] == 1:  # TorchRL masks may carry a trailing singleton
                m = m.squeeze(-1)
            if m.dtype != torch.bool:
                raise TypeError(f"LambdaRegLoss: the mask {key!r} must be bool, got {m.dtype}")
            if m.shape != z.shape[:-1]:
                raise ValueError(f"LambdaRegLoss: the mask {key!r} has shape {tuple(m.shape)}, the embeddings "
                                 f"{tuple(z.shape)}: it must be their batch shape {tuple(z.shape[:-1])}")
            mask = m if mask is None else mask & m
        return mask

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        key = self.tensor_keys.embedding
        z = tensordict.get(key, None)
        if z is None:
            raise KeyError(f"LambdaRegLoss: key {key!r} not found in the input TensorDict")
        mask = self._valid_mask(tensordict, z)
        if self.slice_len is not None:
            z = unflatten_slices(z, self.slice_len)
            mask = None if mask is None else mask.reshape(z.shape[:-1])
            trajectory = tensordict.get(self.tensor_keys.trajectory, None)
            if trajectory is not None:
                check_one_trajectory_per_slice(trajectory, self.slice_len, mask, key=self.tensor_keys.trajectory)
        z = slice_embeddings(z, self.time_dim)
        if mask is not None:
            mask = slice_embeddings(mask.unsqueeze(-1), self.time_dim).squeeze(-1)  # [T, N], as z
        statistic = self.regularizer(z, mask=mask)
        out = {keys.LOSS_LAMBDAREG: self.coeff * statistic, keys.LAMBDAREG_STATISTIC: statistic.detach()}
        if self.target is not None:
            out.update(self.target.diagnostics())
        return TensorDict(out, batch_size=[])
