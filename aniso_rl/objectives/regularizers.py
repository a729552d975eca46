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
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from .. import keys
from ..validation import as_int, as_real
from .functional import Quadrature, epps_pulley_statistic, lewm_quadrature, sample_directions

__all__ = ["GaussianTarget", "SIGReg", "LambdaReg"]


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

    ``step`` is a buffer (saved in the state_dict, so a resumed run draws the same directions); each
    call in training mode without an explicit ``step`` uses the buffer and then increments it. Its value
    is mirrored on the host (:meth:`host_step`), so seeding the directions reads no device memory.

    Inputs: z [T, N, D] (T slices) or [N, D]. Output: the scalar statistic (mean over directions and
    slices).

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
    ):
        super().__init__()
        if check_finite not in (None, True, False):
            raise TypeError(f"check_finite must be None, True or False, got {check_finite!r}")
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
        self._step_mirror: tuple[Tensor, int, int] | None = None  # (buffer, its version, its value)

    def directions(self, dim: int, step: int | None = None, *, device=None) -> Tensor:
        """The [D, M] unit directions used at ``step`` (defaults to the current step buffer)."""
        if self.seed is None:
            return sample_directions(dim, self.num_directions, device=device)
        step = self.host_step() if step is None else int(step)
        return sample_directions(dim, self.num_directions, seed=self.seed + step, device=device)

    def statistic(self, z: Tensor, step: int | None = None) -> Tensor:
        """The statistic of ``z`` as is (no standardisation), without touching the step buffer."""
        _check_embeddings(z, local_min=1 if self.process_group is not None else 2, check_finite=self.check_finite)
        # bf16 autocast would run the projections and cos/sin in bf16 (3 significant digits): the
        # statistic is a sum of 17 x 1024 squared small differences, so compute it in float32.
        with torch.autocast(device_type=z.device.type, enabled=False):
            z32 = z.float() if z.dtype in (torch.float16, torch.bfloat16) else z
            a = self.directions(z.shape[-1], step, device=z.device)
            quad = Quadrature(self.knots, self.weights, self.spacing)
            return epps_pulley_statistic(z32, a, quad, process_group=self.process_group)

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

    def forward(self, z: Tensor, step: int | None = None) -> Tensor:
        return self.statistic(z, self._next_step(step))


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

    def forward(self, z: Tensor, step: int | None = None) -> Tensor:
        _check_embeddings(z, local_min=1 if self.process_group is not None else 2, check_finite=self.check_finite)
        return self.statistic(self.standardize(z), self._next_step(step))


def _check_embeddings(z: Tensor, local_min: int = 2, check_finite: bool | None = None) -> None:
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
    if check_finite and not bool(torch.isfinite(z).all()):
        raise ValueError("embeddings contain NaN or inf (the regulariser would be NaN); on a GPU this is "
                         "checked only with check_finite=True")
