"""SIGReg and Lambda-Reg as ``nn.Module`` regularisers, and the learnable diagonal Gaussian target.

Shape letters: T time slices, N samples per slice, D latent dim, M directions.

* :class:`SIGReg` is LeWM's regulariser: the sliced Epps-Pulley statistic of the embeddings against
  N(0, I), 1024 fresh unit directions per call (shared across time slices), LeWM's 17-knot quadrature.
  Directions come from an explicit generator seeded with ``seed + step`` (Algorithm 1 seeds with the
  global step), so runs are reproducible and every DDP rank draws the same directions.
* :class:`GaussianTarget` is AnisoWM's target Lambda = diag(v), v = D softmax(alpha) (paper Eq.
  ``target_parameterization``): trace D by construction, cond <= kappa after ``clip_()``.
* :class:`LambdaReg` evaluates SIGReg's statistic on z * v^(-1/2) (paper Eq. ``targetregularizer``).
  The standardisation happens only here; prediction and planning use the raw z. kappa = 1 is SIGReg
  exactly (the logits are pinned at 0, so v = 1 and the standardisation is skipped: bit-for-bit equal).

What defines a regulariser travels with its state_dict: ``num_directions`` (SIGReg) and ``kappa``
(GaussianTarget) are written as entries next to the buffers, and loading a state_dict whose
``num_directions``, ``kappa``, D (the logits' shape) or quadrature (``num_knots``, ``t_max``: the
``knots`` / ``weights`` buffers) differ raises (``load_state_dict``'s RuntimeError, with or without
``strict``). State dicts without these entries (older files) load; their quadrature and D are still
checked.
"""

from __future__ import annotations

import math
import warnings

import torch
from torch import Tensor, nn

from .. import keys
from ..validation import as_int, as_real
from .functional import (Quadrature, _check_mask, _statistic_and_counts, expected_statistic, lewm_quadrature,
                         sample_directions)

__all__ = ["GaussianTarget", "SIGReg", "LambdaReg"]

# The collapse warning: the statistic within 1 % of (or above) its point-mass value r_N(0) = N sum_k w_k
# (1 - exp(-t_k^2 / 2))^2 (0.40205 N for LeWM's quadrature), with the embeddings' mean per-dim variance
# below 0.0025 (std 0.05). A centred Gaussian is within 1 % of r_N(0) up to a variance of 0.0026-0.0033
# (N = 128..8), and again from 3.5-6.3 on (too spread: r_N falls to its minimum near 1, then rises past
# r_N(0)), which the variance test excludes, as it excludes a batch offset from 0 with some spread (an
# untrained LeWM smoke model in eval mode: std 0.09, statistic 1.05 r_N(0)).
COLLAPSE_RTOL = 1e-2
COLLAPSE_MAX_VARIANCE = 2.5e-3


class GaussianTarget(nn.Module):
    """Learnable diagonal target covariance with trace D and condition number <= kappa.

    Args:
        dim: latent dimension D.
        kappa: anisotropy bound (>= 1). ``kappa = 1`` fixes the isotropic target I_D.

    The logits alpha [D] start at 0 (Lambda = I). After each optimizer update call :meth:`clip_`, which
    projects alpha into [-(1/2) log kappa, (1/2) log kappa]^D: then max v / min v = exp(max alpha -
    min alpha) <= kappa, and the parameterisation covers the whole admissible family (paper App.
    "target parameterization"). In training the loss owns that call:
    :meth:`LambdaRegLoss.attach(optimizer) <aniso_rl.objectives.LambdaRegLoss.attach>` (and
    ``LeWMLoss.attach``) registers it as an optimizer step post-hook.

    Example:
        >>> target = GaussianTarget(8, kappa=2.0)
        >>> opt = torch.optim.SGD(target.parameters(), lr=10.0)
        >>> (target.variances() ** 2).sum().backward(); opt.step()
        >>> target.clip_()
        >>> round(float(target.variances().sum()), 4), float(target.condition_number()) <= 2.0 + 1e-6
        (8.0, True)
    """

    def __init__(self, dim: int, kappa: float = 2.0):
        super().__init__()
        kappa = as_real("kappa", kappa, low=1.0)  # np.float32(2.0) and torch.tensor(2.) are fine
        dim = as_int("dim", dim, low=1)
        self.dim = int(dim)
        self.kappa = float(kappa)
        self.alpha = nn.Parameter(torch.zeros(dim))

    @property
    def bound(self) -> float:
        """The logit box half-width (1/2) log kappa."""
        return 0.5 * math.log(self.kappa)

    @property
    def is_isotropic(self) -> bool:
        return self.kappa == 1.0

    def variances(self) -> Tensor:
        """v = D softmax(alpha) [D]: the diagonal of Lambda (sums to D)."""
        return self.dim * torch.softmax(self.alpha, dim=0)

    def condition_number(self) -> Tensor:
        v = self.variances()
        return v.max() / v.min()

    @torch.no_grad()
    def diagnostics(self) -> dict[str, Tensor]:
        """Detached ``target_condition_number``, ``target_variance_min``, ``target_variance_max``."""
        v = self.variances()
        return {keys.TARGET_CONDITION_NUMBER: v.max() / v.min(), keys.TARGET_VARIANCE_MIN: v.min(),
                keys.TARGET_VARIANCE_MAX: v.max()}

    @torch.no_grad()
    def clip_(self) -> None:
        """Project the logits into the admissible box (call after every optimizer update)."""
        self.alpha.clamp_(-self.bound, self.bound)

    def extra_repr(self) -> str:
        return f"dim={self.dim}, kappa={self.kappa}"

    def _save_to_state_dict(self, destination, prefix, keep_vars):
        super()._save_to_state_dict(destination, prefix, keep_vars)
        # kappa bounds the logits (the box clip_() projects into): a state_dict of another kappa would
        # load into this box silently, so it is written (float64: Python's float exactly) and checked.
        destination[prefix + "kappa"] = torch.tensor(self.kappa, dtype=torch.float64)

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                              error_msgs):
        saved = state_dict.pop(prefix + "kappa", None)  # absent in older state_dicts
        if saved is not None and float(saved) != self.kappa:
            error_msgs.append(f"{prefix}kappa: the state_dict's target has kappa = {float(saved):g}, this one "
                              f"kappa = {self.kappa:g} (build the regulariser with the checkpoint's kappa)")
        # D: the logits' shape, which load_state_dict already refuses as a size mismatch.
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                                      error_msgs)


class SIGReg(nn.Module):
    """LeWM's SIGReg: the sliced Epps-Pulley statistic of embeddings against N(0, I).

    Args:
        num_directions: M, projection directions per call (LeWM: 1024).
        num_knots: K quadrature knots on [0, t_max] (LeWM: 17 on [0, 3]).
        t_max: the quadrature range.
        seed: base seed; the directions of a call use ``seed + step``. ``None`` draws from the global
            RNG (LeWM's unseeded behaviour; not reproducible, differs across DDP ranks).
        process_group: a ``torch.distributed`` group (or ``"world"``) to all-reduce the characteristic
            function over; then N is the global batch and the value equals the single-device one.
        check_finite: raise ``ValueError`` on NaN / inf embeddings. ``None`` (default): check CPU
            tensors only; on an accelerator reading the values would be a host sync per call, so a NaN
            there propagates into the statistic (the :class:`~aniso_rl.training.Trainer` raises
            ``FloatingPointError`` on a non-finite loss at its next log step or checkpoint).
            ``True``: always check (one sync per call on a GPU). ``False``: never.
        warn_collapse: warn (``RuntimeWarning``, once per module) when the embeddings sit at the
            collapse point: the statistic within 1 % of, or above, its point-mass value
            ``r_N(0) = N sum_k w_k (1 - exp(-t_k^2 / 2))^2`` (:func:`~aniso_rl.objectives.expected_statistic`
            at s = 0: 0.40205 N, 51.46 at N = 128; the mean over slices of N_t r_1(0) with a mask) while
            the embeddings' mean per-dim variance is below 0.0025 (std 0.05). There the statistic's
            gradient on each sample is proportional to its distance from the others, so the regulariser
            cannot spread a collapsed batch (a BatchNorm projector in front can, docs/plugin.md).
            ``None`` (default): check CPU tensors only (the values are on the host); ``True``: also on
            an accelerator (one host read per call until it warns); ``False``: never.

    ``step`` is a buffer (saved in the state_dict, so a resumed run draws the same directions); each
    call in training mode without an explicit ``step`` uses the buffer and then increments it. Its value
    is mirrored on the host (:meth:`host_step`), so seeding the directions reads no device memory.

    Inputs: z [T, N, D] (T slices) or [N, D], and optionally ``mask`` bool [T, N] (or [N]): rows marked
    ``False`` are left out of their slice (see :func:`~aniso_rl.objectives.epps_pulley_statistic`;
    their values may be anything, NaN included, and get zero gradient). Output: the scalar statistic
    (mean over directions and slices).

    Example:
        >>> reg = SIGReg(num_directions=256)
        >>> z = torch.randn(4, 128, 32)
        >>> float(reg(z, step=0)) == float(reg(z, step=0))
        True
    """

    def __init__(
        self,
        num_directions: int = 1024,
        num_knots: int = 17,
        t_max: float = 3.0,
        *,
        seed: int | None = 0,
        process_group=None,
        check_finite: bool | None = None,
        warn_collapse: bool | None = None,
    ):
        super().__init__()
        if check_finite not in (None, True, False):
            raise TypeError(f"check_finite must be None, True or False, got {check_finite!r}")
        if warn_collapse not in (None, True, False):
            raise TypeError(f"warn_collapse must be None, True or False, got {warn_collapse!r}")
        num_directions = as_int("num_directions", num_directions, low=1)
        num_knots = as_int("num_knots", num_knots, low=2)
        t_max = as_real("t_max", t_max, low=0.0, low_inclusive=False)  # 0 or NaN: a degenerate quadrature
        self.num_directions = int(num_directions)
        self.seed = seed
        self.process_group = process_group
        knots, weights, self.spacing = lewm_quadrature(num_knots, t_max)
        self.register_buffer("knots", knots)
        self.register_buffer("weights", weights)
        self.register_buffer("step", torch.zeros((), dtype=torch.int64))
        self.check_finite = check_finite
        self.warn_collapse = warn_collapse
        self._collapse_warned = False
        # r_1(0) = sum_k w_k (1 - exp(-t_k^2 / 2))^2: the statistic of a point mass at 0, per sample.
        self._point_mass_per_sample = float(expected_statistic(0.0, 1, lewm_quadrature(num_knots, t_max,
                                                                                       dtype=torch.float64)))
        self._step_mirror: tuple[Tensor, int, int] | None = None  # (buffer, its version, its value)

    def directions(self, dim: int, step: int | None = None, *, device=None) -> Tensor:
        """The [D, M] unit directions used at ``step`` (defaults to the current step buffer)."""
        if self.seed is None:
            return sample_directions(dim, self.num_directions, device=device)
        step = self.host_step() if step is None else int(step)
        return sample_directions(dim, self.num_directions, seed=self.seed + step, device=device)

    def statistic(self, z: Tensor, step: int | None = None, mask: Tensor | None = None) -> Tensor:
        """The statistic of ``z`` as is (no standardisation), without touching the step buffer."""
        z, mask = self._prepare(z, mask)
        return self._statistic(z, step, mask)

    def _prepare(self, z: Tensor, mask: Tensor | None) -> tuple[Tensor, Tensor | None]:
        """Check the embeddings (and mask); masked-out rows set to 0, so nothing downstream sees NaN."""
        mask = _check_embeddings(z, local_min=1 if self.process_group is not None else 2,
                                 check_finite=self.check_finite, mask=mask)
        if mask is not None:
            # where, not a product: 0 * NaN is NaN, in the forward and in the logits' gradient
            z = z.masked_fill(~mask.unsqueeze(-1), 0.0)
        return z, mask

    def _statistic(self, z: Tensor, step: int | None, mask: Tensor | None) -> Tensor:
        # bf16 autocast would run the projections and cos/sin in bf16 (3 significant digits): the
        # statistic is a sum of 17 x 1024 squared small differences, so compute it in float32.
        with torch.autocast(device_type=z.device.type, enabled=False):
            z32 = z.float() if z.dtype in (torch.float16, torch.bfloat16) else z
            a = self.directions(z.shape[-1], step, device=z.device)
            quad = Quadrature(self.knots, self.weights, self.spacing)
            stat, counts = _statistic_and_counts(z32, a, quad, mask=mask, process_group=self.process_group)
            stat = stat.mean()
            self._check_collapse(z32, mask, stat, counts)
            return stat

    def point_mass_statistic(self, n: float) -> float:
        """r_N(0) = N sum_k w_k (1 - exp(-t_k^2 / 2))^2: the statistic of N samples at one point, 0.

        The least value over point masses (|exp(i t a) - phi(t)|^2 >= (1 - phi(t))^2 for any point a),
        and where a collapsed batch settles: its gradient moves the point to 0 but cannot spread it.

        Example:
            >>> round(SIGReg().point_mass_statistic(128), 2)
            51.46
        """
        return float(n) * self._point_mass_per_sample

    def _check_collapse(self, z: Tensor, mask: Tensor | None, stat: Tensor, counts: list[float]) -> None:
        if self._collapse_warned or self.warn_collapse is False:
            return
        if self.warn_collapse is None and z.device.type != "cpu":
            return  # reading the statistic would be a host sync per call
        n_mean = sum(counts) / len(counts)
        value, collapsed = float(stat.detach()), self.point_mass_statistic(n_mean)
        if not value >= (1.0 - COLLAPSE_RTOL) * collapsed:  # (NaN: not a collapse, the Trainer reports it)
            return
        variance = _mean_variance(z.detach(), mask)
        if not variance < COLLAPSE_MAX_VARIANCE:  # spread: too wide (r_N is back at r_N(0)), or offset from 0
            return
        self._collapse_warned = True
        warnings.warn(
            f"{type(self).__name__}: the embeddings have collapsed: the statistic {value:.4g} is at its value "
            f"for a point mass, r_N(0) = {collapsed:.4g} (N = {n_mean:g}), with a mean per-dim variance of "
            f"{variance:.3g} (the target's is 1). Near a point mass the gradient that spreads the samples is "
            f"proportional to their spread, so the regulariser cannot lift a collapsed batch; put a "
            f"BatchNorm projector (aniso_rl.modules.MLPProjector) between the encoder and the regulariser, as "
            f"LeWM does (docs/plugin.md). Warned once.",
            RuntimeWarning, stacklevel=2)

    def host_step(self) -> int:
        """The ``step`` buffer's value as a Python int, without reading device memory on every call.

        ``int(self.step)`` of a CUDA buffer is a host sync (it waits for the whole queued step). The
        value is mirrored here and re-read (one sync) only when the buffer was replaced (``.to()``,
        assignment) or written in place by anyone else (``load_state_dict``, ``step.fill_``, DDP's
        buffer broadcast): its version counter then differs from the mirrored one.
        """
        buf = self.step
        mirror = self._step_mirror
        try:
            version = buf._version
        except RuntimeError:  # an inference-mode tensor has no version counter: read it every time
            return int(buf)
        if mirror is None or mirror[0] is not buf or mirror[1] != version:
            mirror = self._step_mirror = (buf, version, int(buf))
        return mirror[2]

    def _next_step(self, step: int | None) -> int:
        if step is not None:
            return int(step)
        current = self.host_step()
        if self.training:
            self.step += 1
            if self._step_mirror is not None and self._step_mirror[0] is self.step:
                self._step_mirror = (self.step, self.step._version, current + 1)
        return current

    def forward(self, z: Tensor, step: int | None = None, mask: Tensor | None = None) -> Tensor:
        z, mask = self._prepare(z, mask)
        return self._statistic(z, self._next_step(step), mask)

    # ---- checkpoints: what defines the regulariser ---------------------------------------------------
    def _save_to_state_dict(self, destination, prefix, keep_vars):
        super()._save_to_state_dict(destination, prefix, keep_vars)
        # M changes the objective (its variance and the directions drawn from each seed) but is no
        # tensor's shape: written so that loading into another M fails (the knots carry K and t_max).
        destination[prefix + "num_directions"] = torch.tensor(self.num_directions, dtype=torch.int64)

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                              error_msgs):
        saved = state_dict.pop(prefix + "num_directions", None)  # absent in older state_dicts
        if saved is not None and int(saved) != self.num_directions:
            error_msgs.append(f"{prefix}num_directions: the state_dict's regulariser has num_directions = "
                              f"{int(saved)}, this one {self.num_directions} (build it with the checkpoint's)")
        knots, weights = state_dict.get(prefix + "knots"), state_dict.get(prefix + "weights")
        if isinstance(knots, Tensor) and isinstance(weights, Tensor) and not (
                _same_values(knots, self.knots) and _same_values(weights, self.weights)):
            theirs = f"{knots.numel()} knots on [0, {float(knots[-1]):g}]" if knots.numel() else "no knots"
            error_msgs.append(f"{prefix}knots: the state_dict's regulariser has {theirs}, this one "
                              f"{self.knots.numel()} on [0, {float(self.knots[-1]):g}] (num_knots / t_max differ)")
            # reported once (not again as a size mismatch or a missing key), and not copied over this quadrature
            ours = {prefix + "knots", prefix + "weights"}
            for key in ours:
                state_dict.pop(key)
            super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys,
                                          unexpected_keys, error_msgs)
            missing_keys[:] = [k for k in missing_keys if k not in ours]
            return
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                                      error_msgs)


def _same_values(saved: Tensor, own: Tensor) -> bool:
    """``saved`` equals ``own`` in ``own``'s dtype (a float32 checkpoint into a float64 module compares equal)."""
    return saved.shape == own.shape and torch.equal(saved.detach().to(device=own.device, dtype=own.dtype), own)


def _mean_variance(z: Tensor, mask: Tensor | None) -> float:
    """Mean over slices and dims of the per-slice variance of ``z`` [T, N, D] (valid rows only)."""
    z = z.double()
    if mask is None:
        return float(z.var(1).mean()) if z.shape[1] > 1 else 0.0
    m = mask.unsqueeze(-1).to(z.dtype)
    n = m.sum(1)  # [T, 1]
    mean = (z * m).sum(1) / n.clamp_min(1)
    var = ((z - mean.unsqueeze(1)).square() * m).sum(1) / (n - 1).clamp_min(1)
    return float(var.mean())


class LambdaReg(SIGReg):
    """Lambda-Reg: SIGReg's statistic on z Lambda^(-1/2) with a learnable :class:`GaussianTarget`.

    Args:
        dim: latent dimension D.
        kappa: anisotropy bound (>= 1); 1 reproduces :class:`SIGReg` exactly.
        **sigreg_kwargs: see :class:`SIGReg`.

    The only parameters are the target logits ``target.alpha`` [D]; they get gradient only from this
    regulariser. Wrapped in a :class:`~aniso_rl.objectives.LambdaRegLoss` (or a ``LeWMLoss``),
    ``loss.attach(optimizer)`` calls ``target.clip_()`` after every optimizer step; used bare, call it
    yourself after each step.

    Example:
        >>> reg = LambdaReg(32, kappa=2.0, num_directions=256)
        >>> z = torch.randn(4, 128, 32)
        >>> v = reg.target.variances().detach()
        >>> bool(torch.equal(reg(z, step=3), SIGReg(num_directions=256)(z * v.rsqrt(), step=3)))
        True
    """

    def __init__(self, dim: int, kappa: float = 2.0, **sigreg_kwargs):
        super().__init__(**sigreg_kwargs)
        self.target = GaussianTarget(dim, kappa)

    @property
    def kappa(self) -> float:
        return self.target.kappa

    def standardize(self, z: Tensor) -> Tensor:
        """z * v^(-1/2) along the last dim (identity at kappa = 1)."""
        if z.shape[-1] != self.target.dim:
            raise ValueError(f"embeddings have D = {z.shape[-1]}, the target has D = {self.target.dim}")
        if self.target.is_isotropic:
            return z
        return z * self.target.variances().to(z.dtype).rsqrt()

    def forward(self, z: Tensor, step: int | None = None, mask: Tensor | None = None) -> Tensor:
        z, mask = self._prepare(z, mask)
        check = self.check_finite if self.check_finite is not None else self.target.alpha.device.type == "cpu"
        if check and not self.target.is_isotropic and not bool(torch.isfinite(self.target.alpha).all()):
            # The embeddings passed _prepare's check: a NaN statistic here is the target's, and the message
            # must say so (an optimizer step with a NaN gradient writes NaN logits; clip_ keeps NaN).
            raise ValueError("the learned target's logits (target.alpha) hold NaN / inf: the target variances, "
                             "and so the statistic, are NaN whatever the embeddings (a non-finite gradient "
                             "reached the logits)")
        return self._statistic(self.standardize(z), self._next_step(step), mask)


def _check_embeddings(z: Tensor, local_min: int = 2, check_finite: bool | None = None,
                      mask: Tensor | None = None) -> Tensor | None:
    """Raise on bad embeddings; returns ``mask`` checked against them (``None`` when all rows are valid)."""
    if not isinstance(z, Tensor):
        raise TypeError(f"embeddings must be a tensor, got {type(z).__name__}")
    if not z.is_floating_point():
        raise TypeError(f"embeddings must be floating point, got {z.dtype} (cast them, e.g. z.float())")
    if z.ndim not in (2, 3):
        raise ValueError(f"embeddings must be [T, N, D] or [N, D], got shape {tuple(z.shape)}")
    if z.shape[-2] < local_min:
        raise ValueError(f"the statistic needs at least N = 2 samples per slice, got N = {z.shape[-2]}")
    if check_finite is None:
        # On the CPU the values are already on the host: the pass costs 0.4 ms for LeWM's [4, 128, 192]
        # (measured on 2 shared cores), < 1 % of the statistic's 48 ms forward.
        # On a GPU, bool() of a device tensor waits for every queued kernel (a host sync per step), so
        # the check is left to the Trainer, which reads the loss once per log interval. Not
        # torch._assert_async: a failed CUDA device assert poisons the context (no checkpoint can be
        # written afterwards) and does not show our message.
        check_finite = z.device.type == "cpu"
    if mask is not None:
        mask = _check_mask(mask, z)  # one host read: a partial mask is gathered per slice anyway
    if check_finite:
        finite = torch.isfinite(z) if mask is None else torch.isfinite(z) | ~mask.unsqueeze(-1)
        if not bool(finite.all()):
            raise ValueError("embeddings contain NaN or inf (the regulariser would be NaN); on a GPU this is "
                             "checked only with check_finite=True")
    return mask
