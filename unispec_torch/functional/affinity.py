"""Affinities (paper sections 6.1-6.2): Gaussian signature affinity ``R~``, its
Scott-Longuet-Higgins orthogonalisation ``R = max(U V^T, 0)``, the within-shape spatial
affinities ``P``, ``Q`` and the coupling balance ``beta``.

Batched with bool masks (True = valid); padded rows and columns of every output are 0 and
padding never changes a valid entry.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch
from torch import Tensor

from unispec_torch._threads import single_blas_thread
from unispec_torch.errors import TensorError
from unispec_torch.functional._validation import (
    as_batch_scalar,
    check_float,
    check_mask,
    check_same_device,
    check_shape,
    exp_neg_flushed,
    flush_tiny,
    masked_lower_median,
    pair_mask,
    pair_mask_if_padded,
    power_of_two_scale,
    squares_are_safe,
    zero_padding,
)


def _negative_slack(x: Tensor, valid: Tensor) -> float:
    """How far below 0 a non-negative input may be (rounding, finite-difference probes)."""
    finite = x.detach().masked_fill(~valid | ~torch.isfinite(x.detach()), 0.0)
    return 1e-5 * max(float(finite.abs().amax()) if finite.numel() else 0.0, 1.0)


def normalized_sq_distances(
    x: Tensor, y: Tensor, mask_x: Tensor, mask_y: Tensor
) -> tuple[Tensor, Tensor]:
    """``(d2 [B, n, m], s [B])`` with ``d2 * s^2`` the squared distances of
    :func:`pairwise_sq_distances`: computed on ``x / s``, ``y / s`` for ``s`` the power of two
    above the largest valid entry (:func:`power_of_two_scale`), so squares never overflow
    and callers can form scale-free ratios (``d2 * (s / sigma)^2``) without ``inf / inf``."""
    s = power_of_two_scale((x, mask_x), (y, mask_y))
    x = zero_padding(x, mask_x) / s.view(-1, 1, 1)
    y = zero_padding(y, mask_y) / s.view(-1, 1, 1)
    mx = mask_x.unsqueeze(-1).to(x.dtype)
    my = mask_y.unsqueeze(-1).to(y.dtype)
    count = mx.sum(1, keepdim=True) + my.sum(1, keepdim=True)
    centre = ((x * mx).sum(1, keepdim=True) + (y * my).sum(1, keepdim=True)) / count
    x = (x - centre) * mx
    y = (y - centre) * my
    d2 = (x * x).sum(-1).unsqueeze(-1) + (y * y).sum(-1).unsqueeze(-2) - 2.0 * x @ y.mT
    d2 = d2.clamp_min(0.0)
    valid = pair_mask_if_padded(mask_x, mask_y)
    return (d2 if valid is None else d2 * valid), s


def pairwise_sq_distances(x: Tensor, y: Tensor, mask_x: Tensor, mask_y: Tensor) -> Tensor:
    """Squared Euclidean distances ``[B, n, m]`` between rows of ``x [B,n,C]`` and ``y [B,m,C]``.

    Both sets are centred on the joint mean of their valid rows first, which keeps the
    ``|x|^2 + |y|^2 - 2 x.y`` expansion accurate in float32; the result is clamped at 0 and
    is 0 on padded entries (``inf`` where a squared distance exceeds the dtype's range).
    """
    d2, s = normalized_sq_distances(x, y, mask_x, mask_y)
    return d2 * (s * s).view(-1, 1, 1)


def _check_pair(x: Tensor, y: Tensor, mask_x, mask_y, names=("x", "y")) -> tuple[Tensor, Tensor]:
    check_float(x, names[0], ndim=3, finite=False)
    check_float(y, names[1], ndim=3, finite=False)
    check_same_device((names[0], x), (names[1], y))
    B, n, C = x.shape
    check_shape(y, names[1], (B, None, C))
    mask_x = check_mask(mask_x, f"mask_{names[0]}", B, n, x.device)
    mask_y = check_mask(mask_y, f"mask_{names[1]}", B, y.shape[1], y.device)
    check_float(x, names[0], mask=mask_x.unsqueeze(-1))
    check_float(y, names[1], mask=mask_y.unsqueeze(-1))
    return zero_padding(x, mask_x), zero_padding(y, mask_y), mask_x, mask_y


def median_nn_bandwidth(
    x: Tensor,
    y: Tensor,
    *,
    mask_x: Tensor | None = None,
    mask_y: Tensor | None = None,
    rel_floor: float = 1e-2,
) -> Tensor:
    """Median nearest-neighbour distance across the two shapes' signatures: ``[B]``.

    For every valid ``x_i`` its nearest valid ``y_j`` and for every valid ``y_j`` its nearest
    valid ``x_i`` (``n + m`` values); the lower median of those. The result is floored at
    ``rel_floor`` times the joint spread of the signatures so that identical signature sets
    (a shape matched to a copy of itself, where every distance is 0) get a small positive
    bandwidth instead of 0. Differentiable.

    Args:
        x: ``[B, n, C]``; y: ``[B, m, C]``; mask_x: bool ``[B, n]``; mask_y: bool ``[B, m]``.

    Returns:
        ``[B]`` bandwidths > 0 (unless every signature is identical: then 1).

    Example:
        >>> median_nn_bandwidth(torch.tensor([[[0.0], [1.0]]]), torch.tensor([[[0.1], [1.3]]]))
        tensor([0.1000])
    """
    x, y, mask_x, mask_y = _check_pair(x, y, mask_x, mask_y)
    # in units of s (a power of two): 1e160-sized signatures would overflow the squares
    d2, s = normalized_sq_distances(x, y, mask_x, mask_y)
    x, y = x / s.view(-1, 1, 1), y / s.view(-1, 1, 1)
    valid = pair_mask_if_padded(mask_x, mask_y)
    if valid is not None:
        d2 = d2.masked_fill(~valid, torch.finfo(d2.dtype).max)
    nn = torch.cat([d2.amin(-1), d2.amin(-2)], -1)
    nn_mask = torch.cat([mask_x, mask_y], -1)
    # sqrt after the median (same order); the clamp keeps the sqrt gradient finite at 0
    median = masked_lower_median(nn, nn_mask).clamp_min(torch.finfo(d2.dtype).tiny).sqrt()
    mx = mask_x.unsqueeze(-1).to(x.dtype)
    my = mask_y.unsqueeze(-1).to(y.dtype)
    count = mx.sum(1) + my.sum(1)
    mean = ((x * mx).sum(1) + (y * my).sum(1)) / count
    spread2 = (
        ((x - mean.unsqueeze(1)) ** 2 * mx).sum((1, 2))
        + ((y - mean.unsqueeze(1)) ** 2 * my).sum((1, 2))
    ) / count.squeeze(-1)
    floor = rel_floor * spread2.detach().sqrt()
    sigma = torch.maximum(median, floor)
    return torch.where(sigma > 0, sigma * s, torch.ones_like(sigma))


def gaussian_affinity(
    x: Tensor,
    y: Tensor,
    sigma: Tensor | float | None = None,
    *,
    mask_x: Tensor | None = None,
    mask_y: Tensor | None = None,
    warn_empty: bool = True,
) -> Tensor:
    """Gaussian affinity ``R~_ij = exp(-||x_i - y_j||^2 / (2 sigma^2))`` (paper section 6.2).

    Computed directly as ``exp`` of a non-positive exponent: it never overflows and never
    makes NaN. Entries below ``eps^2`` of the dtype (5e-32 in float64, 1.4e-14 in float32)
    are set to 0 (they are below rounding in every later sum, and subnormal tails slow
    LAPACK down 10-100x). For ``sigma`` much smaller than the signature spacing (the
    paper's ``sigma = 0.005``) entries vanish, possibly whole rows; that is the literal
    paper behaviour and is kept (reproducible as the ``paper`` preset). Such rows
    are reported with a :class:`RuntimeWarning` (``warn_empty``) and later give zero rows of
    ``R`` (isolated nodes, handled by :func:`unified_spectral_embedding`).

    Args:
        x: ``[B, n, C]``; y: ``[B, m, C]``.
        sigma: float, ``[B]`` tensor, or None = :func:`median_nn_bandwidth`.
        mask_x: bool ``[B, n]``; mask_y: bool ``[B, m]``.

    Returns:
        ``[B, n, m]`` in ``[0, 1]``, 0 on padded rows/columns.

    Example:
        >>> gaussian_affinity(torch.zeros(1, 2, 3), torch.zeros(1, 4, 3), 1.0).shape
        torch.Size([1, 2, 4])
    """
    x, y, mask_x, mask_y = _check_pair(x, y, mask_x, mask_y)
    B = x.shape[0]
    if sigma is None:
        sigma = median_nn_bandwidth(x, y, mask_x=mask_x, mask_y=mask_y)
    sigma = as_batch_scalar(sigma, "sigma", B, x)
    # d2 / sigma^2 as (d2 / s^2) (s / sigma)^2: no inf / inf at any input scale; a 0
    # distance stays 0 even when (s / sigma)^2 overflows
    d2, s = normalized_sq_distances(x, y, mask_x, mask_y)
    exponent = d2 * (s * s).view(B, 1, 1) / (2.0 * sigma.view(B, 1, 1) ** 2)
    safe = squares_are_safe(s) & squares_are_safe(sigma)
    if not bool(safe.all()):
        ratio2 = ((s / sigma) ** 2).view(B, 1, 1)
        rescaled = 0.5 * torch.where(d2 > 0, d2 * ratio2, 0.0)
        exponent = torch.where(safe.view(B, 1, 1), exponent, rescaled)
    affinity = exp_neg_flushed(exponent)
    valid = pair_mask_if_padded(mask_x, mask_y)
    if valid is not None:
        affinity = affinity * valid
    if warn_empty:
        _warn_empty_rows(affinity, mask_x, mask_y, "gaussian_affinity")
    return affinity


def _warn_empty_rows(affinity: Tensor, mask_x: Tensor, mask_y: Tensor, where: str) -> None:
    empty_rows = int(((affinity.amax(-1) <= 0) & mask_x).sum())
    empty_cols = int(((affinity.amax(-2) <= 0) & mask_y).sum())
    if empty_rows or empty_cols:
        warnings.warn(
            f"{where}: {empty_rows} row(s) and {empty_cols} column(s) are entirely zero "
            "(the bandwidth is far below the signature spacing); they become isolated nodes",
            RuntimeWarning,
            stacklevel=3,
        )


def spatial_affinity(
    distances: Tensor,
    w: float | Tensor = 0.05,
    *,
    mask: Tensor | None = None,
) -> Tensor:
    """Within-shape affinity ``p_ij = exp(-d_ij^2 / (2 sigma^2))``, ``sigma = w d_max``.

    ``d_max`` is the largest finite distance among the valid samples of each shape. The
    diagonal is set to 0: self-loops cancel in ``L = D - A`` but would inflate ``D``.
    ``+inf`` distances (different connected components) give 0. The paper uses
    ``w = 0.005``, which makes ``P`` numerically the identity (background notes section 11);
    ``w`` about the sample spacing over ``d_max`` (0.03 - 0.1 for 200 samples) is useful.

    Args:
        distances: ``[B, n, n]`` symmetric geodesic distances among samples (>= 0).
        w: float or ``[B]`` tensor, the relative width.
        mask: bool ``[B, n]``.

    Returns:
        ``[B, n, n]``, zero diagonal, 0 on padded rows/columns.

    Example:
        >>> d = torch.tensor([[[0.0, 1.0], [1.0, 0.0]]])
        >>> spatial_affinity(d, 1.0)
        tensor([[[0.0000, 0.6065],
                 [0.6065, 0.0000]]])
    """
    check_float(distances, "distances", ndim=3, finite=False)
    B, n, _ = distances.shape
    check_shape(distances, "distances", (B, n, n))
    mask = check_mask(mask, "mask", B, n, distances.device)
    valid = pair_mask_if_padded(mask, mask)
    check_float(distances, "distances", mask=valid, allow_inf=True)
    d = distances if valid is None else distances.masked_fill(~valid, 0.0)
    # valid entries are finite or +inf; a finite sum means there is no inf to take out
    has_inf = d.numel() and not bool(torch.isfinite(d.detach().sum()))
    finite_d = d.masked_fill(torch.isinf(d), 0.0) if has_inf else d
    if finite_d.numel():
        low, high = finite_d.detach().aminmax()
        if bool(low < -1e-5 * max(float(torch.maximum(high, -low)), 1.0)):  # _negative_slack
            raise TensorError("distances must be >= 0")
    w = as_batch_scalar(w, "w", B, distances)
    d_max = finite_d.amax((1, 2))
    if bool((d_max <= 0).any()):
        raise TensorError("distances: a shape has d_max = 0 (all valid samples coincide)")
    eye = torch.eye(n, dtype=torch.bool, device=distances.device)
    drop = eye if valid is None else ~valid | eye
    sigma = (w * d_max).view(B, 1, 1)
    exponent = (d * d) / (2.0 * sigma * sigma)
    safe = squares_are_safe(d_max) & squares_are_safe(sigma.view(B))
    if not bool(safe.all()):
        # (d / d_max)^2 / w^2 where d^2 / (w d_max)^2 would overflow (1e200 distances)
        r = d / d_max.view(B, 1, 1)
        rescaled = (r * r) / (2.0 * (w * w).view(B, 1, 1))
        exponent = torch.where(safe.view(B, 1, 1), exponent, rescaled)
    return exp_neg_flushed(exponent).masked_fill(drop, 0.0)


#: On the CPU, float32 polar factors come from a float64 eigensolve of the Gram matrix when
#: ``rtol`` is at least this: the squared singular values are then resolved to a relative
#: ``eps_64 / rtol^2`` <= 2e-4 at the threshold (1.6e-6 at the float32 default 1.2e-5, where
#: a float32 SVD is off by ``eps_32 / rtol`` = 1e-2), and it took 0.15-0.2 s against 0.4 s
#: for 32 matrices of 200 x 200 (docs/results.md, "Layers"). Below it (towards
#: ``sqrt(eps_64)``) the Gram route would keep noise directions at full weight: the SVD.
GRAM_MIN_RTOL = 1e-6


def _safe_inverse(s: Tensor, keep: Tensor) -> Tensor:
    """``1 / s`` where ``keep``, else 0 (no division by the dropped singular values)."""
    return torch.where(keep, 1.0 / torch.where(keep, s, torch.ones_like(s)), 0.0)


def _singular_triplets_by_gram(x: Tensor, rtol: float):
    """``(u [B, n, k], s [B, k], v [B, m, k], keep [B, k])``, ``k = min(n, m)``, float64, of
    ``x [B, n, m]`` from ``eigh`` of the smaller Gram matrix in float64; the other side's
    singular vectors as ``x v / s`` (or ``x^T u / s``), 0 where ``s <= rtol * s_max``."""
    x = x.double()
    wide = x.shape[-2] < x.shape[-1]
    y = x.mT if wide else x  # [B, rows >= cols]
    evals, right = torch.linalg.eigh(y.mT @ y)
    s = evals.clamp_min(0.0).sqrt()
    keep = s > rtol * s.amax(-1, keepdim=True)
    left = (y @ right) * _safe_inverse(s, keep).unsqueeze(-2)
    return (right, s, left, keep) if wide else (left, s, right, keep)


def _polar_factor_by_gram(x: Tensor, rtol: float) -> Tensor:
    """``U_r V_r^T`` of ``x [..., n, m]`` (float32, CPU) without the singular triplets: the
    forward-only form of :func:`_singular_triplets_by_gram`, ``Y (V S^-1 V^T)`` for ``Y``
    the taller of ``x``, ``x^T``, in NumPy float64 (OpenBLAS; its float64 products took 13
    against torch's 21 ms for 32 of 200 x 200 here, docs/results.md, "Layers")."""
    wide = x.shape[-2] < x.shape[-1]
    y = (x.mT if wide else x).detach().resolve_neg().numpy().astype(np.float64)  # rows >= cols
    with single_blas_thread():
        evals, right = np.linalg.eigh(np.matmul(np.swapaxes(y, -1, -2), y))
        s = np.sqrt(np.clip(evals, 0.0, None))
        keep = s > rtol * s.max(-1, keepdims=True)
        s_inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
        factor = np.matmul(y, np.matmul(right * s_inv[..., None, :], np.swapaxes(right, -1, -2)))
    factor = torch.from_numpy(factor.astype(np.float32))
    return factor.mT.contiguous() if wide else factor


class _PolarFactor(torch.autograd.Function):
    """``U_r V_r^T`` of ``X = U S V^T`` over the singular values above ``rtol * s_max``.

    Backward (exact for the kept part, finite for repeated singular values): with
    ``K = U^T G V``, ``Gamma_ij = (K_ij - K_ji) / (s_i + s_j)``,

        dX = U Gamma V^T + (I - U U^T) G V S^-1 V^T + U S^-1 U^T G (I - V V^T),

    the last two terms being the rectangular / rank-deficient parts. Directions that would
    lift a thresholded singular value above the threshold are a discontinuity of the
    thresholded factor and get no gradient.
    """

    @staticmethod
    def forward(ctx, x: Tensor, rtol: float):
        gram = x.dtype == torch.float32 and x.device.type == "cpu" and rtol >= GRAM_MIN_RTOL
        gram = gram and min(x.shape[-2:]) > 0  # float64 eigh not yet timed on GPUs
        # NumPy's products run on one BLAS thread: with more torch threads torch's route was
        # as fast (138 against 132 ms at two); a non-finite input keeps torch's error
        numpy_route = not ctx.needs_input_grad[0] and torch.get_num_threads() == 1
        if gram and numpy_route and bool(torch.isfinite(x.detach().sum())):
            return _polar_factor_by_gram(x, rtol)
        if gram:
            u, s, v, keep = _singular_triplets_by_gram(x, rtol)
        else:
            u, s, vh = torch.linalg.svd(x, full_matrices=False)
            keep = s > rtol * s[..., :1]
            v = vh.mT
        u = u * keep.unsqueeze(-2)
        v = v * keep.unsqueeze(-2)
        factor = (u @ v.mT).to(x.dtype)
        u, s, v = u.to(x.dtype), s.to(x.dtype), v.to(x.dtype)
        ctx.save_for_backward(u, s, v, keep)
        return factor

    @staticmethod
    def backward(ctx, grad: Tensor):
        u, s, v, keep = ctx.saved_tensors
        k = u.mT @ grad @ v
        both = keep.unsqueeze(-1) & keep.unsqueeze(-2)
        denom = torch.where(both, s.unsqueeze(-1) + s.unsqueeze(-2), torch.ones_like(k))
        gamma = torch.where(both, (k - k.mT) / denom, torch.zeros_like(k))
        s_inv = _safe_inverse(s, keep)
        gv = grad @ v
        ug = u.mT @ grad
        left = (gv - u @ (u.mT @ gv)) * s_inv.unsqueeze(-2)  # (I - UU^T) G V S^-1
        right = s_inv.unsqueeze(-1) * (ug - (ug @ v) @ v.mT)  # S^-1 U^T G (I - VV^T)
        dx = u @ gamma @ v.mT + left @ v.mT + u @ right
        return dx, None


def default_singular_rtol(dtype: torch.dtype) -> float:
    """``max(1e-10, 100 eps)``: 1e-10 in float64, 1.2e-5 in float32.

    Below about ``100 eps · s_max`` the singular directions of a float32 affinity are
    round-off, yet the polar factor would give them full weight. Measured on cat0 -> cat1 and
    michael1 -> michael2 (200 samples): with a fixed 1e-10, the float32 hard matches of the
    bare unified step agreed with float64 on 95-96% of the samples; with this threshold on 100%,
    with the same errors (D_avg 0.039 / 0.049 against 0.040 / 0.047 in float64).
    """
    if not dtype.is_floating_point:
        raise TensorError(f"default_singular_rtol needs a floating dtype, got {dtype}")
    return max(1e-10, 100.0 * torch.finfo(dtype).eps)


def polar_factor(x: Tensor, *, rtol: float | None = None) -> Tensor:
    """Orthogonal polar factor ``U V^T`` of a batch of matrices ``[B, n, m]`` (n != m allowed).

    Singular values at or below ``rtol * s_max`` are treated as 0 (their directions are left
    out), so a rank-deficient matrix gives a partial isometry; ``rtol=None`` takes
    :func:`default_singular_rtol` of ``x``'s dtype. float64 input, or any input off the CPU:
    an SVD. float32 on the CPU: ``eigh`` of the smaller Gram matrix ``X^T X`` (or ``X X^T``)
    in float64, so ``U V^T = X V S^-1 V^T`` (more accurate than a float32 SVD and twice as
    fast here, for ``rtol >=`` :data:`GRAM_MIN_RTOL`; a smaller ``rtol``: the SVD). Custom
    backward: exact and finite for repeated singular values (only ``1 / (s_i + s_j)``
    appears). No validation.

    Example:
        >>> polar_factor(torch.tensor([[[2.0, 0.0], [0.0, -3.0]]]))
        tensor([[[ 1.,  0.],
                 [ 0., -1.]]])
    """
    return _PolarFactor.apply(x, default_singular_rtol(x.dtype) if rtol is None else rtol)


def slh_orthogonalize(
    affinity: Tensor,
    *,
    mask_x: Tensor | None = None,
    mask_y: Tensor | None = None,
    clip: bool = True,
    rtol: float | None = None,
) -> Tensor:
    """Scott & Longuet-Higgins orthogonalisation: ``R = max(U V^T, 0)`` of ``R~ = U S V^T``.

    ``U V^T`` is the (semi-)orthogonal matrix closest to ``R~`` (it maximises
    ``tr(P^T R~)``). Singular values at or below ``rtol * s_max`` are dropped (otherwise
    numerically tiny directions, e.g. from an underflowing ``R~``, enter with full weight).
    Zero padding adds only zero singular values, so it never changes the result. The
    gradient is exact and finite for repeated singular values (custom backward, see
    :func:`polar_factor`).

    Args:
        affinity: ``[B, n, m]`` ``R~`` (>= 0, e.g. :func:`gaussian_affinity`).
        mask_x: bool ``[B, n]``; mask_y: bool ``[B, m]``.
        clip: set negative entries to 0 (the paper's ``max(R*, 0)``).
        rtol: relative singular-value threshold; ``None``: :func:`default_singular_rtol`
            (1e-10 in float64, 1.2e-5 in float32, where smaller ones are round-off).

    Returns:
        ``[B, n, m]``; 0 on padded rows/columns. An all-zero ``R~`` gives all zeros.

    Example:
        >>> slh_orthogonalize(torch.tensor([[[0.5, 2.0], [2.0, 0.5]]])).round(decimals=3)
        tensor([[[0., 1.],
                 [1., 0.]]])
    """
    check_float(affinity, "affinity", ndim=3, finite=False)
    B, n, m = affinity.shape
    mask_x = check_mask(mask_x, "mask_x", B, n, affinity.device)
    mask_y = check_mask(mask_y, "mask_y", B, m, affinity.device)
    valid = pair_mask_if_padded(mask_x, mask_y)
    check_float(affinity, "affinity", mask=valid)
    x = affinity if valid is None else affinity.masked_fill(~valid, 0.0)
    # an all-zero matrix has no polar factor: keep those items at 0 instead of 0/0
    peak = x.detach().abs().amax((1, 2))
    nonzero = peak > 0
    if not bool(nonzero.all()):
        eye = torch.eye(n, m, dtype=x.dtype, device=x.device)
        x = torch.where(nonzero.view(B, 1, 1), x, eye)
        peak = torch.where(nonzero, peak, 1.0)
        valid = nonzero.view(B, 1, 1) if valid is None else valid & nonzero.view(B, 1, 1)
    x = flush_tiny(x, peak.view(B, 1, 1))
    r = polar_factor(x, rtol=rtol)
    if valid is not None:
        r = r * valid
    return r.clamp_min(0.0) if clip else r


def balance(
    P: Tensor,
    Q: Tensor,
    R: Tensor,
    *,
    mask_s: Tensor | None = None,
    mask_t: Tensor | None = None,
) -> Tensor:
    """Coupling scale ``beta = mean deg(P, Q) / mean deg(R)`` per pair: ``[B]``.

    Mean degrees over the valid nodes of both shapes: ``(sum P + sum Q) / (n + m)`` against
    ``2 sum R / (n + m)`` (each entry of ``R`` adds to one degree on each side). Using
    ``beta R`` keeps the spatial degrees from swamping the cross terms, which otherwise
    lets anti-aligned ``[v; -v]`` modes into the bottom eigenvectors (background notes
    section 11). An all-zero ``R`` or all-zero ``P`` and ``Q`` gives ``beta = 1``.

    Args:
        P: ``[B, n, n]``; Q: ``[B, m, m]``; R: ``[B, n, m]``; masks bool ``[B, n]``, ``[B, m]``.

    Returns:
        ``[B]``, dtype of ``R``.

    Example:
        >>> balance(torch.ones(1, 2, 2), torch.ones(1, 2, 2), 0.5 * torch.eye(2)[None])
        tensor([4.])
    """
    B, n, m = R.shape
    mask_s = check_mask(mask_s, "mask_s", B, n, R.device)
    mask_t = check_mask(mask_t, "mask_t", B, m, R.device)
    if bool(mask_s.all()) and bool(mask_t.all()):  # nothing to mask: plain sums
        spatial = P.sum((1, 2)) + Q.sum((1, 2))
        cross = 2.0 * R.sum((1, 2))
    else:
        P, Q, R = zero_padding(P, mask_s), zero_padding(Q, mask_t), zero_padding(R, mask_s)
        spatial = (P * pair_mask(mask_s, mask_s)).sum((1, 2)) + (Q * pair_mask(mask_t, mask_t)).sum(
            (1, 2)
        )
        cross = 2.0 * (R * pair_mask(mask_s, mask_t)).sum((1, 2))
    ok = (cross > 0) & (spatial > 0)
    return torch.where(ok, spatial / torch.where(ok, cross, torch.ones_like(cross)), 1.0)
