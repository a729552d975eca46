"""Pure maths of SIGReg / Lambda-Reg: the Epps-Pulley statistic and its finite-batch expectation.

Shape letters: T time slices, N samples per slice, D latent dim, M projection directions, K knots.

The statistic (paper Eq. ``stat``, LeWM's reference computation, docs/lewm.md "Loss")::

    R_N(Z; w) = 1/M sum_l sum_k w_k N | 1/N sum_b exp(i t_k w_l^T z_b) - exp(-t_k^2 / 2) |^2

with LeWM's quadrature: 17 knots t_k = 3k/16 on [0, 3] and weights w_k = c_k (3/16) exp(-t_k^2/2),
c_0 = c_16 = 1, c_k = 2 otherwise (the trapezoid rule on [0, 3], doubled for [-3, 3] by symmetry,
times the Gaussian window). The paper's Algorithm 1 writes ``torch.trapz`` without the doubling; the
factor 2 matters because lambda = 0.09 was tuned with the doubled weights, so we keep LeWM's.

Its expectation for z ~ N(0, C) (paper Eq. ``r``) is ``E_v r_N(v^T C v)`` with::

    r_N(s) = sum_k w_k [1 + (N - 1) exp(-t_k^2 s) - 2 N exp(-t_k^2 (s + 1) / 2) + N exp(-t_k^2)]

minimised at the unique root q in (0, 1) of r_N'(q) = 0 (Lemma 1); q = 0.98443 for N = 128.

At s = 0, N samples at one point: r_N(0) = N sum_k w_k (1 - exp(-t_k^2 / 2))^2 = 0.40205 N (51.46 at
N = 128), the least statistic of any point mass (|exp(i t a) - exp(-t^2 / 2)|^2 >= (1 - exp(-t^2 / 2))^2
for every point a). There the gradient that spreads the samples is proportional to their spread: a
collapsed batch stays collapsed (SIGReg's ``warn_collapse``).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

__all__ = [
    "Quadrature",
    "all_reduce_sum",
    "lewm_quadrature",
    "sample_directions",
    "epps_pulley_statistic",
    "characteristic_sums",
    "expected_statistic",
    "expected_statistic_derivative",
    "expected_statistic_second_derivative",
    "expected_statistic_minimizer",
]


class Quadrature(NamedTuple):
    """Knots ``t`` [K] and weights ``w`` [K] (weights include the Gaussian window).

    ``spacing``: ``dt`` when the knots are ``0, dt, 2 dt, ...`` (enables the angle-addition recurrence
    of :func:`characteristic_sums`), else ``None``.
    """

    knots: Tensor
    weights: Tensor
    spacing: float | None = None


def lewm_quadrature(
    num_knots: int = 17,
    t_max: float = 3.0,
    *,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Quadrature:
    """LeWM's quadrature: doubled trapezoid weights on [0, t_max] times exp(-t^2 / 2).

    Example:
        >>> q = lewm_quadrature()
        >>> q.knots.shape, round(float(q.knots[1]), 4)
        (torch.Size([17]), 0.1875)
    """
    if num_knots < 2:
        raise ValueError(f"num_knots must be >= 2, got {num_knots}")
    t = torch.linspace(0.0, t_max, num_knots, dtype=torch.float64)
    dt = t_max / (num_knots - 1)
    c = torch.full((num_knots,), 2.0, dtype=torch.float64)
    c[0] = c[-1] = 1.0
    w = c * dt * torch.exp(-0.5 * t**2)
    return Quadrature(t.to(dtype=dtype, device=device), w.to(dtype=dtype, device=device), float(dt))


def sample_directions(
    dim: int,
    num_directions: int = 1024,
    *,
    seed: int | None = None,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Tensor:
    """Uniform unit directions on the sphere S^{D-1}, as columns of a [D, M] matrix.

    Normalised Gaussian columns are uniform on the sphere. Pass ``seed`` (e.g. the global step, as in
    Algorithm 1) for directions that are reproducible and identical on every DDP rank; or an explicit
    ``generator``; with neither, the global RNG of ``device`` is used (LeWM's unseeded behaviour).

    Devices: seeded directions are drawn from a CPU generator and copied to ``device`` (pinned, queued
    without a host sync on CUDA), so a seed gives the same directions, bit for bit, on every device: a GPU
    run optimises the objective of a CPU run, and a checkpoint resumes on another device with the same
    directions (a CUDA generator draws another stream from the same seed). An explicit ``generator``
    draws on its own device, the result is then copied to ``device``.

    Example:
        >>> A = sample_directions(192, 1024, seed=0)
        >>> A.shape, bool(torch.allclose(A.norm(dim=0), torch.ones(1024)))
        (torch.Size([192, 1024]), True)
    """
    if seed is not None and generator is not None:
        raise ValueError("pass either seed or generator, not both")
    target = None if device is None else torch.device(device)
    if seed is not None:
        generator = torch.Generator().manual_seed(int(seed))
    draw_on = target if generator is None else generator.device
    a = torch.randn(dim, num_directions, generator=generator, dtype=dtype, device=draw_on)
    a = a / a.norm(p=2, dim=0, keepdim=True)
    if target is None or a.device == target:
        return a
    if a.device.type == "cpu" and target.type == "cuda":
        # From pinned memory the copy is queued behind the step's kernels; from pageable memory the
        # driver may wait for them (one host sync per training step).
        return a.pin_memory().to(target, non_blocking=True)
    return a.to(target)


def all_reduce_sum(x: Tensor, process_group) -> Tensor:
    """The sum of ``x`` over the ranks of ``process_group`` (``None``: the default group), differentiable.

    The autograd-aware all-reduce: its backward all-reduces (sums) the incoming gradients, so each rank's
    local samples get W x dL/dz and DDP's gradient averaging (/W) yields the gradient of the
    single-device objective on the global batch. Used by the regularisers' statistic and by
    :class:`~aniso_rl.training.distributed.GlobalBatchNorm1d`.
    """
    import warnings

    import torch.distributed.nn.functional as dist_fn

    with warnings.catch_warnings():
        # Deprecated in favour of _functional_collectives, whose all_reduce has no autograd here.
        warnings.simplefilter("ignore", FutureWarning)
        return dist_fn.all_reduce(x, group=process_group)


class _EquispacedCharacteristicSums(torch.autograd.Function):
    """sum_n cos(k dt x_n), sum_n sin(k dt x_n) for k = 0..K-1 by the angle-addition recurrence.

    cos((k+1) a) = cos(k a) cos(a) - sin(k a) sin(a), sin((k+1) a) = sin(k a) cos(a) + cos(k a) sin(a):
    two transcendental evaluations per element instead of 2K (K = 17 in LeWM), and the [T, N, M, K]
    tensor is never materialised (each k is reduced over N as it is produced). The backward,
    d/dx_n = sum_k k dt (-g_cos_k sin(k dt x_n) + g_sin_k cos(k dt x_n)), re-runs the recurrence from the
    saved cos(dt x), sin(dt x). Float32 error: the recurrence adds ~1 ulp per step, ~2e-6 relative at
    k = 16 (tests/objectives: equal to the direct cos/sin to float tolerance, values and gradients).
    """

    @staticmethod
    def forward(ctx, x: Tensor, dt: float, num_knots: int):
        t_, n, m = x.shape
        cos_sum, sin_sum = x.new_empty(t_, m, num_knots), x.new_empty(t_, m, num_knots)
        cos_sum[..., 0], sin_sum[..., 0] = n, 0.0
        c1, s1 = torch.cos(x * dt), torch.sin(x * dt)
        ck, sk = c1, s1
        for k in range(1, num_knots):
            if k > 1:
                ck, sk = torch.addcmul(ck * c1, sk, s1, value=-1.0), torch.addcmul(sk * c1, ck, s1)
            cos_sum[..., k], sin_sum[..., k] = ck.sum(1), sk.sum(1)
        ctx.save_for_backward(c1, s1)
        ctx.dt, ctx.num_knots = dt, num_knots
        return cos_sum, sin_sum

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_cos: Tensor, grad_sin: Tensor):
        c1, s1 = ctx.saved_tensors
        knots = torch.arange(ctx.num_knots, dtype=grad_cos.dtype, device=grad_cos.device) * ctx.dt
        a = (-grad_cos * knots).unsqueeze(1)  # [T, 1, M, K]
        b = (grad_sin * knots).unsqueeze(1)
        ck, sk = c1, s1
        grad = a[..., 1] * sk + b[..., 1] * ck
        for k in range(2, ctx.num_knots):
            ck, sk = torch.addcmul(ck * c1, sk, s1, value=-1.0), torch.addcmul(sk * c1, ck, s1)
            grad = grad.addcmul_(a[..., k], sk).addcmul_(b[..., k], ck)
        return grad, None, None


def characteristic_sums(x: Tensor, knots: Tensor, spacing: float | None = None) -> tuple[Tensor, Tensor]:
    """``(sum_n cos(t_k x_n), sum_n sin(t_k x_n))`` [T, M, K] of projections ``x`` [T, N, M].

    With ``spacing = dt`` (knots ``t_k = k dt``, LeWM's) the angle-addition recurrence is used (~2x faster
    forward + backward at T = 4, N = 128, M = 1024, K = 17: benchmarks/bench_objectives.py); otherwise
    the direct cos / sin of ``x t_k``.

    Example:
        >>> c, s = characteristic_sums(torch.zeros(1, 5, 2), torch.linspace(0, 3, 17), spacing=3 / 16)
        >>> c.shape, float(c[0, 0, 3]), float(s.abs().max())
        (torch.Size([1, 2, 17]), 5.0, 0.0)
    """
    if spacing is not None and knots.numel() >= 2 and x.dtype in (torch.float32, torch.float64):
        return _EquispacedCharacteristicSums.apply(x, float(spacing), knots.numel())
    tx = x.unsqueeze(-1) * knots  # [T, N, M, K]
    return tx.cos().sum(1), tx.sin().sum(1)


def epps_pulley_statistic(
    z: Tensor,
    directions: Tensor,
    quadrature: Quadrature,
    *,
    mask: Tensor | None = None,
    process_group=None,
    reduction: str = "mean",
) -> Tensor:
    """The sliced Epps-Pulley statistic of SIGReg on slices ``z`` [T, N, D] (or [N, D]).

    Computed with cos/sin (no complex tensors). Per slice t and direction l:
    ``N * sum_k w_k [(mean_b cos(t_k x_b) - exp(-t_k^2/2))^2 + (mean_b sin(t_k x_b))^2]`` with
    ``x = z_t @ directions``.

    Args:
        z: samples [T, N, D] (T slices of N samples) or [N, D] (one slice).
        directions: unit directions [D, M], shared by all slices.
        quadrature: knots and weights [K] (see :func:`lewm_quadrature`).
        mask: optional bool [T, N] (or [N]): ``False`` rows are left out (e.g. a replay sampler's
            padding; their values may be anything, NaN included, and get zero gradient). Slice t is
            then the statistic of its N_t valid rows: N_t times the weighted error of their mean, the
            value :func:`epps_pulley_statistic` gives for ``z[t][mask[t]]`` alone, bit for bit (each
            slice is computed on its gathered rows; reading the counts is one host sync on an
            accelerator). An all-``True`` mask gives the unmasked result bit for bit.
        process_group: if given (an initialised ``torch.distributed`` group, or ``"world"`` for the
            default group), the cos/sin sums and the (valid) counts are summed over the ranks, so N_t is
            the global count: the single-device statistic of the concatenated batch (directions must
            be equal on all ranks: seed them from the global step).
        reduction: ``"mean"`` (over directions and slices, a scalar: LeWM's value), ``"none"``
            (per slice and direction, [T, M]) or ``"slice"`` (mean over directions, [T]).

    Returns:
        The statistic (see ``reduction``), in the dtype of ``z``.

    Raises:
        ValueError: fewer than 2 (valid) samples in a slice, or shapes that do not match.

    Example:
        >>> z = torch.randn(4, 128, 16)
        >>> stat = epps_pulley_statistic(z, sample_directions(16, 64, seed=0), lewm_quadrature())
        >>> stat.shape
        torch.Size([])

        Padded rows (``mask`` False) do not enter the statistic, whatever they hold:

        >>> a, q = sample_directions(16, 64, seed=0), lewm_quadrature()
        >>> mask = torch.ones(4, 128, dtype=torch.bool); mask[2:, 100:] = False
        >>> padded = z.clone(); padded[~mask] = float("nan")
        >>> bool(epps_pulley_statistic(padded, a, q, mask=mask, reduction="none")[2].equal(
        ...     epps_pulley_statistic(z[2, :100], a, q, reduction="none")[0]))
        True
    """
    stat, _ = _statistic_and_counts(z, directions, quadrature, mask=mask, process_group=process_group)
    if reduction == "none":
        return stat
    if reduction == "slice":
        return stat.mean(-1)
    if reduction == "mean":
        return stat.mean()
    raise ValueError(f"reduction must be 'mean', 'slice' or 'none', got {reduction!r}")


def _check_mask(mask: Tensor, z: Tensor) -> Tensor | None:
    """The mask [T, N] of ``z`` [T, N, D], or ``None`` when every row is valid (one host read)."""
    if not isinstance(mask, Tensor) or mask.dtype != torch.bool:
        raise TypeError(f"mask must be a bool tensor, got {getattr(mask, 'dtype', type(mask).__name__)}")
    if mask.shape != z.shape[:-1]:
        raise ValueError(f"mask must have the embeddings' batch shape {tuple(z.shape[:-1])}, got {tuple(mask.shape)}")
    # All valid: the unmasked computation, so that a full mask is bit-identical to no mask.
    return None if bool(mask.all()) else mask


def _too_few(counts: list[float], masked: bool) -> None:
    for i, n in enumerate(counts):
        if n < 2:
            what = " valid (mask)" if masked else ""
            raise ValueError(f"the statistic needs at least N = 2 samples per slice, got N = {int(n)}{what} "
                             f"in slice {i}")


def _statistic_and_counts(
    z: Tensor, directions: Tensor, quadrature: Quadrature, *, mask: Tensor | None = None, process_group=None
) -> tuple[Tensor, list[float]]:
    """The per-slice, per-direction statistic [T, M] and each slice's (global, valid) count N_t.

    The computation behind :func:`epps_pulley_statistic` (same arguments); the counts are Python floats
    (already on the host: the check N_t >= 2 reads them), e.g. for the point-mass value N_t r_1(0).
    """
    if z.ndim == 2:
        z = z.unsqueeze(0)
        mask = None if mask is None else mask.unsqueeze(0)
    if z.ndim != 3:
        raise ValueError(f"z must be [T, N, D] or [N, D], got shape {tuple(z.shape)}")
    if directions.ndim != 2 or directions.shape[0] != z.shape[-1]:
        raise ValueError(f"directions must be [D={z.shape[-1]}, M], got {tuple(directions.shape)}")
    if mask is not None:
        mask = _check_mask(mask, z)
    num_slices, n_local = z.shape[0], z.shape[1]
    t, w = quadrature.knots.to(z), quadrature.weights.to(z)
    a = directions.to(z)
    if mask is None:
        if n_local < 2 and process_group is None:
            raise ValueError(f"the statistic needs at least N = 2 samples per slice, got N = {n_local}")
        x = z @ a  # [T, N, M]
        cos_sum, sin_sum = characteristic_sums(x, t, quadrature.spacing)  # [T, M, K]
        counts = [float(n_local)] * num_slices
    else:
        # Each slice on its gathered valid rows (unequal N_t): exactly the computation of that slice alone.
        counts = [float(c) for c in mask.sum(1).tolist()]
        if process_group is None:
            _too_few(counts, masked=True)
        sums = [characteristic_sums(z[i][mask[i]].unsqueeze(0) @ a, t, quadrature.spacing) for i in range(num_slices)]
        cos_sum, sin_sum = torch.cat([c for c, _ in sums]), torch.cat([s for _, s in sums])
    if process_group is not None:
        group = None if process_group == "world" else process_group
        # Sum the characteristic-function sums and the counts: unequal local batches stay exact.
        packed = all_reduce_sum(torch.stack([cos_sum, sin_sum]), group)
        cos_sum, sin_sum = packed[0], packed[1]
        n = torch.tensor(counts, device=z.device)
        import torch.distributed as dist

        dist.all_reduce(n, group=group)
        counts = [float(c) for c in n.tolist()]
        _too_few(counts, masked=mask is not None)
        n = n.to(z.dtype)
        return _from_sums(cos_sum, sin_sum, n[:, None, None], t, w), counts
    if mask is None:
        n = torch.tensor(float(n_local), dtype=z.dtype, device=z.device)
        return _from_sums(cos_sum, sin_sum, n, t, w), counts
    # One slice at a time, as for that slice alone (the vectorised [T, M, K] @ [K] may round otherwise).
    per_slice = [_from_sums(cos_sum[i:i + 1], sin_sum[i:i + 1], torch.tensor(counts[i], dtype=z.dtype,
                                                                                 device=z.device), t, w)
                 for i in range(num_slices)]
    return torch.cat(per_slice), counts


def _from_sums(cos_sum: Tensor, sin_sum: Tensor, n: Tensor, t: Tensor, w: Tensor) -> Tensor:
    """N sum_k w_k |ecf - phi|^2 [T, M] from the sums [T, M, K] and the count(s) ``n``."""
    cos_mean, sin_mean = cos_sum / n, sin_sum / n
    err = (cos_mean - torch.exp(-0.5 * t**2)).square() + sin_mean.square()  # [T, M, K]
    return (err @ w) * (n if n.ndim == 0 else n[..., 0])  # [T, M]


def _as_double(s, quadrature: Quadrature) -> tuple[Tensor, Tensor, Tensor]:
    s = torch.as_tensor(s, dtype=torch.float64)
    a = quadrature.knots.to(torch.float64) ** 2  # a_k = t_k^2
    w = quadrature.weights.to(torch.float64)
    return s.unsqueeze(-1), a, w


def expected_statistic(s, n: int, quadrature: Quadrature | None = None) -> Tensor:
    """r_N(s): the expected statistic of one direction with projected variance ``s`` (paper Eq. r).

    ``s`` may be a float or a tensor of any shape; computed in float64.

    Example:
        >>> r = expected_statistic(torch.tensor([0.5, 1.0]), 128)
        >>> r.shape
        torch.Size([2])
    """
    quadrature = quadrature or lewm_quadrature(dtype=torch.float64)
    s, a, w = _as_double(s, quadrature)
    terms = 1 + (n - 1) * torch.exp(-a * s) - 2 * n * torch.exp(-a * (s + 1) / 2) + n * torch.exp(-a)
    return (terms * w).sum(-1)


def expected_statistic_derivative(s, n: int, quadrature: Quadrature | None = None) -> Tensor:
    """r_N'(s) = sum_k w_k a_k [-(N-1) exp(-a_k s) + N exp(-a_k (s+1)/2)], a_k = t_k^2."""
    quadrature = quadrature or lewm_quadrature(dtype=torch.float64)
    s, a, w = _as_double(s, quadrature)
    terms = a * (-(n - 1) * torch.exp(-a * s) + n * torch.exp(-a * (s + 1) / 2))
    return (terms * w).sum(-1)


def expected_statistic_second_derivative(s, n: int, quadrature: Quadrature | None = None) -> Tensor:
    """r_N''(s) = sum_k w_k a_k^2 [(N-1) exp(-a_k s) - (N/2) exp(-a_k (s+1)/2)]."""
    quadrature = quadrature or lewm_quadrature(dtype=torch.float64)
    s, a, w = _as_double(s, quadrature)
    terms = a**2 * ((n - 1) * torch.exp(-a * s) - 0.5 * n * torch.exp(-a * (s + 1) / 2))
    return (terms * w).sum(-1)


def expected_statistic_minimizer(n: int, quadrature: Quadrature | None = None, tol: float = 1e-14) -> float:
    """q: the unique root of r_N'(q) = 0 in (0, 1) (Lemma 1), by bisection (r_N' increases on [0, 1]).

    Raises ValueError when r_N'(0) >= 0 (the lemma's assumption fails: N too small for the quadrature).

    Example:
        >>> 0.0 < expected_statistic_minimizer(128) < 1.0
        True
    """
    if n <= 2:
        raise ValueError(f"Lemma 1 needs N > 2, got N = {n}")
    quadrature = quadrature or lewm_quadrature(dtype=torch.float64)
    lo, hi = 0.0, 1.0
    if float(expected_statistic_derivative(lo, n, quadrature)) >= 0:
        raise ValueError(f"r_N'(0) >= 0 for N = {n}: no interior minimiser (batch too small)")
    # r_N'(1) = sum_k w_k a_k exp(-a_k) > 0 whenever one positive-weight knot is positive.
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if float(expected_statistic_derivative(mid, n, quadrature)) < 0:
            lo = mid
        else:
            hi = mid
        if hi - lo < tol:
            break
    return 0.5 * (lo + hi)
