"""Correspondence quality: geodesic errors, sampling floor, error curves, symmetric flips.

Every function takes the geodesic distances **on the target** from the ground-truth image of
each source sample to all target vertices, ``dist_from_gt`` float ``[n, N_t]`` (or batched
``[B, n, N_t]``): row ``s`` holds ``d_T(pi_gt(s), .)``. That is ``O(n N_t)`` memory, never an
``N x N`` matrix; :func:`ground_truth_distances` computes it (and its mirror twin) with any
solver that has ``distances(sources)`` (e.g. ``unispec_torch.mesh.geodesics.GeodesicSolver``).

Error of the match ``phi(s)`` (a target vertex, ``-1`` = unmatched) of sample ``s``::

    e(s) = d_T(phi(s), pi_gt(s)) / scale

Two normalisations are used, **never mixed**, and every key says which one:

- ``scale = diameter`` (max geodesic distance on the target): the paper's Table 2 and
  Sahillioglu-Yemez convention, ``D_avg = mean_s e(s)``, ``D_max = max_s e(s)`` over the
  *matched* samples;
- ``scale = sqrt(area)`` of the target: the Princeton benchmark (Kim et al. 2011), whose
  cumulative curves (fraction of samples with ``e <= r`` for ``r`` in ``[0, 0.25]``) and AUC
  are the usual secondary figures.

With symmetric flips *allowed* the errors are computed against the ground truth and
against the mirrored ground truth ``sym o pi_gt``, and the map-level choice with the smaller
mean is kept (not a per-point minimum, which would be more lenient than the standard).

Inputs may be numpy arrays or torch tensors (any device); outputs follow the input type
(numpy float64, or torch in the distances' dtype/device). Batched forms take ``mask [B, n]``
(``False`` = padding) and return one value per batch element.

Example:
    >>> import numpy as np
    >>> dist = np.abs(np.arange(5.0)[:, None] - np.arange(5.0)[None, :])  # a path graph
    >>> errors = geodesic_errors(dist, np.array([0, 2, 2, -1, 4]), scale=4.0)
    >>> errors.tolist()[:3], bool(np.isnan(errors[3]))
    ([0.0, 0.25, 0.0], True)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from unispec_torch.errors import MeshError, MeshFileError, TensorError

__all__ = [
    "PRINCETON_THRESHOLDS",
    "geodesic_errors",
    "symmetry_tolerant_errors",
    "sampling_floor",
    "error_curve",
    "auc",
    "symmetric_flip_rate",
    "mean_max_errors",
    "summarize",
    "summarize_batch",
    "ground_truth_distances",
    "evaluate",
    "load_symmetry_map",
    "load_ground_truth",
]

#: Default thresholds of the cumulative error curves (Princeton benchmark plots 0 - 0.25).
PRINCETON_THRESHOLDS = np.linspace(0.0, 0.25, 101)


# ----------------------------------------------------------------------------- helpers
def _as_tensor(x, what: str, *, floating: bool) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        t = x
    else:
        try:
            t = torch.as_tensor(np.asarray(x))
        except (TypeError, ValueError) as exc:
            raise TensorError(f"{what} must be an array or tensor: {exc}") from exc
    if floating:
        if not (t.is_floating_point() or t.dtype in (torch.int32, torch.int64)):
            raise TensorError(f"{what} must be a float array, got {t.dtype}")
        if not t.is_floating_point():
            t = t.to(torch.float64)
    elif t.dtype not in (torch.int8, torch.int16, torch.int32, torch.int64, torch.uint8):
        raise TensorError(f"{what} must hold integer vertex indices, got dtype {t.dtype}")
    return t


def _tensor(x) -> torch.Tensor:
    return x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x))


def _out(t: torch.Tensor, numpy_in: bool):
    return t.detach().cpu().numpy() if numpy_in else t


def _check_inputs(dist_from_gt, predicted, mask=None):
    """Validate and return (dist [B, n, N], predicted [B, n] long, mask [B, n], batched, numpy)."""
    numpy_in = not isinstance(dist_from_gt, torch.Tensor)
    dist = _as_tensor(dist_from_gt, "dist_from_gt", floating=True)
    pred = _as_tensor(predicted, "predicted", floating=False).to(device=dist.device)
    if dist.dim() not in (2, 3):
        raise TensorError(f"dist_from_gt must be [n, N_t] or [B, n, N_t], got {tuple(dist.shape)}")
    batched = dist.dim() == 3
    if not batched:
        dist, pred = dist[None], pred[None] if pred.dim() == 1 else pred
    if pred.dim() != 2 or tuple(pred.shape) != tuple(dist.shape[:2]):
        raise TensorError(
            f"predicted must have shape {tuple(dist.shape[:2]) if batched else (dist.shape[1],)} "
            f"(one target vertex per source sample), got {tuple(pred.shape)}"
        )
    if mask is None:
        mask_t = torch.ones(pred.shape, dtype=torch.bool, device=dist.device)
    else:
        mask_t = _tensor(mask).to(device=dist.device)
        if not batched and mask_t.dim() == 1:
            mask_t = mask_t[None]
        if mask_t.dtype != torch.bool or tuple(mask_t.shape) != tuple(pred.shape):
            raise TensorError(
                f"mask must be bool with shape {tuple(pred.shape)}, got {mask_t.dtype} "
                f"{tuple(mask_t.shape)}"
            )
    pred = pred.long()
    n_target = dist.shape[2]
    live = mask_t & (pred != -1)
    bad = live & ((pred < 0) | (pred >= n_target))
    if bad.any():
        raise TensorError(
            f"{int(bad.sum())} predicted indices are outside [-1, {n_target}) "
            f"(the target has {n_target} vertices; -1 means unmatched)"
        )
    rows = dist[mask_t]
    if torch.isnan(rows).any():
        raise TensorError(f"dist_from_gt contains {int(torch.isnan(rows).sum())} NaN values")
    return dist, pred, mask_t, batched, numpy_in


def _check_scale(scale, batch: int, like: torch.Tensor) -> torch.Tensor:
    s = torch.as_tensor(scale if isinstance(scale, torch.Tensor) else np.asarray(scale, float))
    s = s.to(dtype=like.dtype, device=like.device).reshape(-1)
    if s.numel() == 1:
        s = s.expand(batch)
    if s.numel() != batch:
        raise TensorError(f"scale must be a scalar or have {batch} entries, got {s.numel()}")
    if not torch.isfinite(s).all() or (s <= 0).any():
        raise TensorError(f"scale must be finite and > 0, got {s.tolist()}")
    return s


def _gather_errors(dist, pred, mask, scale):
    index = pred.clamp(min=0)[..., None]
    errors = torch.gather(dist, 2, index)[..., 0] / scale[:, None]
    nan = torch.tensor(float("nan"), dtype=dist.dtype, device=dist.device)
    return torch.where(mask & (pred >= 0), errors, nan)


# ----------------------------------------------------------------------------- errors
def geodesic_errors(dist_from_gt, predicted, scale, *, mask=None):
    """Normalised geodesic error of every match: ``e(s) = dist_from_gt[s, predicted[s]] / scale``.

    Args:
        dist_from_gt: float ``[n, N_t]`` or ``[B, n, N_t]``, target geodesic distances from the
            ground-truth vertex of each source sample (``inf`` across components is allowed).
        predicted: int ``[n]`` or ``[B, n]``, matched target vertex per sample, ``-1`` = unmatched.
        scale: the normaliser (``diameter`` or ``sqrt(area)`` of the target): float, or ``[B]``.
        mask: optional bool ``[n]`` / ``[B, n]``, ``False`` for padding samples.

    Returns:
        float ``[n]`` or ``[B, n]``, NaN where unmatched or masked.

    Raises:
        TensorError: wrong shapes/dtypes, indices outside ``[-1, N_t)``, NaN distances,
            non-positive scale.
    """
    dist, pred, mask_t, batched, numpy_in = _check_inputs(dist_from_gt, predicted, mask)
    errors = _gather_errors(dist, pred, mask_t, _check_scale(scale, dist.shape[0], dist))
    return _out(errors if batched else errors[0], numpy_in)


def symmetry_tolerant_errors(dist_from_gt, dist_from_sym_gt, predicted, scale, *, mask=None):
    """Errors with symmetric flips allowed: the map-level better of gt and ``sym o gt``.

    For each map (batch element) both error vectors are computed and the one with the smaller
    mean over the matched samples is returned whole (Princeton / BIM convention).

    Args:
        dist_from_gt, dist_from_sym_gt: float ``[n, N_t]`` / ``[B, n, N_t]``; the second holds
            distances from the *mirror* of each ground-truth vertex.
        predicted, scale, mask: as in :func:`geodesic_errors`.

    Returns:
        float ``[n]`` / ``[B, n]`` (NaN where unmatched or masked).
    """
    numpy_in = not isinstance(dist_from_gt, torch.Tensor)
    direct = torch.as_tensor(geodesic_errors(dist_from_gt, predicted, scale, mask=mask))
    flipped = torch.as_tensor(geodesic_errors(dist_from_sym_gt, predicted, scale, mask=mask))
    if flipped.shape != direct.shape:
        raise TensorError(
            f"dist_from_sym_gt gives errors {tuple(flipped.shape)}, "
            f"dist_from_gt {tuple(direct.shape)}"
        )
    use_flip = _nanmean(flipped) < _nanmean(direct)  # NaN (nothing matched) compares False
    return _out(torch.where(use_flip[..., None], flipped, direct), numpy_in)


def _nanmean(errors: torch.Tensor) -> torch.Tensor:
    """Mean over the last axis ignoring NaN; NaN where nothing is matched."""
    return torch.nanmean(errors, dim=-1)


def _nanmax(errors: torch.Tensor) -> torch.Tensor:
    filled = torch.where(torch.isnan(errors), torch.full_like(errors, -float("inf")), errors)
    out = filled.max(dim=-1).values
    return torch.where(torch.isinf(out) & (out < 0), torch.full_like(out, float("nan")), out)


def mean_max_errors(errors):
    """``(D_avg, D_max)`` over the matched (non-NaN) entries of the last axis.

    Args:
        errors: float ``[n]`` or ``[B, n]`` (NaN = unmatched / padding).

    Returns:
        two floats (or two ``[B]`` tensors/arrays); NaN when nothing is matched.
    """
    numpy_in = not isinstance(errors, torch.Tensor)
    e = _as_tensor(errors, "errors", floating=True)
    mean, worst = _nanmean(e), _nanmax(e)
    if e.dim() == 1:
        return float(mean), float(worst)
    return _out(mean, numpy_in), _out(worst, numpy_in)


def sampling_floor(dist_from_gt, target_samples, scale=1.0, *, return_assignment=False):
    """Errors of the best possible assignment of source samples to target samples.

    Solves ``min_pi sum_s dist_from_gt[s, target_samples[pi(s)]]`` over one-to-one
    assignments (``scipy.optimize.linear_sum_assignment``): the error that remains when the
    matcher is perfect but the two sample sets do not correspond exactly.

    Args:
        dist_from_gt: float ``[n, N_t]`` (one pair; loop over a batch).
        target_samples: int ``[m]`` target vertex indices of the target's samples.
        scale: normaliser of the returned errors.
        return_assignment: also return the chosen target vertex per sample (int64 ``[n]``,
            ``-1`` when ``n > m`` left the sample without a partner).

    Returns:
        float ``[n]`` errors (NaN for samples left over when ``n > m``), numpy or torch like
        the input; with ``return_assignment`` a pair ``(errors, vertices)``.
    """
    from scipy.optimize import linear_sum_assignment

    numpy_in = not isinstance(dist_from_gt, torch.Tensor)
    dist = _as_tensor(dist_from_gt, "dist_from_gt", floating=True)
    if dist.dim() != 2:
        raise TensorError(f"sampling_floor needs dist_from_gt [n, N_t], got {tuple(dist.shape)}")
    samples = _as_tensor(target_samples, "target_samples", floating=False).long().reshape(-1)
    n_target = dist.shape[1]
    if samples.numel() == 0:
        raise TensorError("target_samples is empty")
    if (samples < 0).any() or (samples >= n_target).any():
        raise TensorError(f"target_samples must index the {n_target} target vertices")
    cost = dist[:, samples.to(dist.device)].detach().cpu().to(torch.float64).numpy()
    if np.isnan(cost).any():
        raise TensorError("dist_from_gt contains NaN at the target samples")
    # inf (other component) would break the solver; a large finite cost keeps it a last resort
    finite = np.isfinite(cost)
    if not finite.all():
        cost = np.where(finite, cost, 1e6 * (cost[finite].max() if finite.any() else 1.0))
    rows, cols = linear_sum_assignment(cost)
    vertices = np.full(dist.shape[0], -1, dtype=np.int64)
    vertices[rows] = samples.cpu().numpy()[cols]
    errors = geodesic_errors(dist, torch.as_tensor(vertices, device=dist.device), scale)
    errors = _out(errors, numpy_in)
    if return_assignment:
        return errors, vertices if numpy_in else torch.as_tensor(vertices, device=dist.device)
    return errors


# ----------------------------------------------------------------------------- curves
def error_curve(errors, thresholds=None, *, mask=None):
    """Cumulative error curve: fraction of samples with ``e <= r`` for each threshold ``r``.

    Unmatched samples (NaN) count as failures: they are in the denominator but below no
    threshold, so dropping matches cannot inflate the curve. Masked (padding) entries are
    excluded from both.

    Args:
        errors: float ``[n]`` or ``[B, n]`` (one normalisation!), NaN = unmatched.
        thresholds: float ``[T]`` ascending; default :data:`PRINCETON_THRESHOLDS` (0 to 0.25).
        mask: optional bool like ``errors``.

    Returns:
        ``(thresholds [T], fraction [T] or [B, T])``, numpy or torch like ``errors``.
    """
    numpy_in = not isinstance(errors, torch.Tensor)
    e = _as_tensor(errors, "errors", floating=True)
    thr = _tensor(PRINCETON_THRESHOLDS if thresholds is None else thresholds)
    thr = thr.to(dtype=e.dtype, device=e.device)
    if thr.dim() != 1 or thr.numel() < 2 or (thr[1:] < thr[:-1]).any():
        raise TensorError("thresholds must be a 1-D ascending array with at least 2 values")
    single = e.dim() == 1
    if single:
        e = e[None]
    if e.dim() != 2:
        raise TensorError(f"errors must be [n] or [B, n], got {tuple(e.shape)}")
    if mask is None:
        m = torch.ones_like(e, dtype=torch.bool)
    else:
        m = _tensor(mask).to(e.device)
        if m.dtype != torch.bool or m.numel() != e.numel():
            raise TensorError(f"mask must be bool like errors {tuple(e.shape)}, got {m.dtype}")
        m = m.reshape(e.shape)
    below = (e[:, :, None] <= thr[None, None, :]) & m[:, :, None]  # NaN compares False
    count = m.sum(dim=1).clamp(min=1).to(e.dtype)
    fraction = below.sum(dim=1).to(e.dtype) / count[:, None]
    return _out(thr, numpy_in), _out(fraction[0] if single else fraction, numpy_in)


def auc(thresholds, fraction):
    """Normalised area under an error curve: ``∫ fraction dr / (r_max - r_min)``, in ``[0, 1]``.

    Args:
        thresholds: float ``[T]``; fraction: float ``[T]`` or ``[B, T]`` (trapezoidal rule).

    Returns:
        float, or ``[B]`` for a batch of curves.
    """
    numpy_in = not isinstance(fraction, torch.Tensor)
    thr = _as_tensor(thresholds, "thresholds", floating=True)
    frac = _as_tensor(fraction, "fraction", floating=True).to(thr.dtype)
    if thr.dim() != 1 or frac.shape[-1] != thr.shape[0]:
        raise TensorError(
            f"fraction's last axis ({frac.shape[-1]}) must match thresholds ({thr.shape[0]})"
        )
    span = thr[-1] - thr[0]
    if span <= 0:
        raise TensorError("thresholds must span a positive range")
    area = torch.trapezoid(frac, thr, dim=-1) / span
    return float(area) if area.dim() == 0 else _out(area, numpy_in)


# ----------------------------------------------------------------------------- flips
def symmetric_flip_rate(
    dist_from_gt, dist_from_sym_gt, predicted, *, min_separation=0.05, scale=None, mask=None
):
    """Fraction of matches that landed on the mirror side.

    A matched sample is *flipped* when ``d(phi(s), sym(gt(s))) < d(phi(s), gt(s))`` and the
    true point is not near its own mirror, ``d(gt(s), sym(gt(s))) > min_separation * scale``
    (points on or near the symmetry plane are neither flipped nor not: they are left out).

    Args:
        dist_from_gt, dist_from_sym_gt: float ``[n, N_t]`` / ``[B, n, N_t]`` on the target.
        predicted: int ``[n]`` / ``[B, n]`` (``-1`` = unmatched, left out).
        min_separation: relative to ``scale``.
        scale: default the largest finite entry of ``dist_from_gt`` (about the diameter).
        mask: optional padding mask.

    Returns:
        float (or ``[B]``): flipped / eligible matched samples; NaN when none is eligible.
    """
    dist, pred, mask_t, batched, numpy_in = _check_inputs(dist_from_gt, predicted, mask)
    sym, _, _, _, _ = _check_inputs(dist_from_sym_gt, predicted, mask)
    if sym.shape != dist.shape:
        raise TensorError(
            f"dist_from_sym_gt {tuple(sym.shape)} must match dist_from_gt {tuple(dist.shape)}"
        )
    if scale is None:
        finite = torch.where(torch.isfinite(dist) & mask_t[..., None], dist, torch.zeros_like(dist))
        scale = finite.flatten(1).max(dim=1).values.clamp(min=torch.finfo(dist.dtype).tiny)
    scale_t = _check_scale(scale, dist.shape[0], dist)
    one = torch.ones_like(scale_t)
    to_gt = _gather_errors(dist, pred, mask_t, one)
    to_sym = _gather_errors(sym, pred, mask_t, one)
    # the mirror vertex of gt(s) is where its distance row vanishes
    mirror = sym.argmin(dim=2)
    separation = torch.gather(dist, 2, mirror[..., None])[..., 0]
    eligible = mask_t & (pred >= 0) & (separation > min_separation * scale_t[:, None])
    flipped = eligible & (to_sym < to_gt)
    count = eligible.sum(dim=1).to(dist.dtype)
    rate = torch.where(
        count > 0,
        flipped.sum(dim=1).to(dist.dtype) / count.clamp(min=1),
        torch.full_like(count, float("nan")),
    )
    if not batched:
        return float(rate[0])
    return _out(rate, numpy_in)


# ----------------------------------------------------------------------------- summaries
def summarize(
    dist_from_gt,
    predicted,
    *,
    diameter: float,
    sqrt_area: float | None = None,
    target_samples=None,
    dist_from_sym_gt=None,
    thresholds=None,
) -> dict[str, float]:
    """All figures of one pair in a flat dict of floats.

    Keys (``_diameter`` / ``_sqrt_area`` name the normaliser; ``D_avg``/``D_max`` are the
    paper's Table 2 figures, i.e. the ``_diameter`` ones):

    - ``num_samples``, ``matched_fraction``, ``diameter``, ``sqrt_area``;
    - ``D_avg``, ``D_max`` (= ``D_avg_diameter``, ``D_max_diameter``), ``D_avg_sqrt_area``,
      ``D_max_sqrt_area``; ``auc_diameter``, ``auc_sqrt_area`` (curves over ``thresholds``)
      and ``auc`` (= ``auc_sqrt_area``, the Princeton curve's convention);
    - with ``target_samples``: ``floor_D_avg``, ``floor_D_max`` (diameter) and
      ``floor_ratio = D_avg / floor_D_avg`` (the same for either normaliser);
    - with ``dist_from_sym_gt``: ``flip_rate``, ``D_avg_sym``, ``D_max_sym`` (diameter, flips
      allowed), ``auc_sym_diameter``, ``auc_sym_sqrt_area``.

    Keys that need an input not given are NaN, so tables keep their columns.

    Args:
        dist_from_gt: float ``[n, N_t]`` (see the module docstring).
        predicted: int ``[n]`` target vertex per source sample, ``-1`` = unmatched.
        diameter: the target's geodesic diameter (same geodesic engine as ``dist_from_gt``).
        sqrt_area: ``sqrt`` of the target's surface area.
        target_samples: int ``[m]`` the target's sample vertices, for the sampling floor.
        dist_from_sym_gt: float ``[n, N_t]`` from the mirrored ground truth.
        thresholds: curve thresholds (default 0 to 0.25).
    """
    nan = float("nan")
    errors = geodesic_errors(dist_from_gt, predicted, diameter)
    e = torch.as_tensor(errors)
    if e.dim() != 1:
        raise TensorError("summarize takes one pair; use summarize_batch for [B, n, N_t]")
    out: dict[str, float] = {
        "num_samples": float(e.numel()),
        "matched_fraction": float((~torch.isnan(e)).double().mean()),
        "diameter": float(diameter),
        "sqrt_area": nan if sqrt_area is None else float(sqrt_area),
    }
    d_avg, d_max = mean_max_errors(e)
    out.update(D_avg=d_avg, D_max=d_max, D_avg_diameter=d_avg, D_max_diameter=d_max)
    out["auc_diameter"] = auc(*error_curve(e, thresholds))
    e_area = None
    if sqrt_area is not None:
        e_area = torch.as_tensor(geodesic_errors(dist_from_gt, predicted, sqrt_area))
        out["D_avg_sqrt_area"], out["D_max_sqrt_area"] = mean_max_errors(e_area)
        out["auc_sqrt_area"] = auc(*error_curve(e_area, thresholds))
    else:
        out.update(D_avg_sqrt_area=nan, D_max_sqrt_area=nan, auc_sqrt_area=nan)
    out["auc"] = out["auc_sqrt_area"]
    if target_samples is not None:
        floor = torch.as_tensor(sampling_floor(dist_from_gt, target_samples, diameter))
        out["floor_D_avg"], out["floor_D_max"] = mean_max_errors(floor)
        out["floor_ratio"] = d_avg / out["floor_D_avg"] if out["floor_D_avg"] > 0 else nan
    else:
        out.update(floor_D_avg=nan, floor_D_max=nan, floor_ratio=nan)
    if dist_from_sym_gt is not None:
        out["flip_rate"] = symmetric_flip_rate(
            dist_from_gt, dist_from_sym_gt, predicted, scale=diameter
        )
        sym_e = torch.as_tensor(
            symmetry_tolerant_errors(dist_from_gt, dist_from_sym_gt, predicted, diameter)
        )
        out["D_avg_sym"], out["D_max_sym"] = mean_max_errors(sym_e)
        out["auc_sym_diameter"] = auc(*error_curve(sym_e, thresholds))
        if sqrt_area is not None:
            # the same map-level choice, rescaled: e_sqrt_area = e_diameter * diameter / sqrt_area
            out["auc_sym_sqrt_area"] = auc(*error_curve(sym_e * (diameter / sqrt_area), thresholds))
        else:
            out["auc_sym_sqrt_area"] = nan
    else:
        out.update(
            flip_rate=nan, D_avg_sym=nan, D_max_sym=nan, auc_sym_diameter=nan, auc_sym_sqrt_area=nan
        )
    return out


def summarize_batch(
    dist_from_gt, predicted, scale, *, mask=None, dist_from_sym_gt=None, thresholds=None
) -> dict[str, torch.Tensor]:
    """Training-time figures of a padded batch, one value per pair (torch, no Python loop).

    Args:
        dist_from_gt: float ``[B, n, N_t]`` (padded rows/columns are ignored through ``mask``
            and never indexed by valid predictions).
        predicted: long ``[B, n]``, ``-1`` = unmatched.
        scale: ``[B]`` or float: one normaliser for the whole batch (diameter *or* sqrt(area);
            the keys do not say which, the caller does).
        mask: bool ``[B, n]``, ``False`` for padding samples.
        dist_from_sym_gt: optional ``[B, n, N_t]`` for ``flip_rate`` and ``auc_sym``.

    Returns:
        dict of ``[B]`` tensors: ``D_avg``, ``D_max``, ``matched_fraction``, ``auc`` and, with
        ``dist_from_sym_gt``, ``flip_rate`` and ``auc_sym``.
    """
    dist = _tensor(dist_from_gt)
    if dist.dim() != 3:
        raise TensorError(f"summarize_batch needs dist [B, n, N_t], got {tuple(dist.shape)}")
    errors = geodesic_errors(dist, predicted, scale, mask=mask)
    _, pred, mask_t, _, _ = _check_inputs(dist, predicted, mask)
    d_avg, d_max = mean_max_errors(errors)
    valid = mask_t.sum(dim=1).clamp(min=1).to(errors.dtype)
    out = {
        "D_avg": d_avg,
        "D_max": d_max,
        "matched_fraction": ((pred >= 0) & mask_t).sum(dim=1).to(errors.dtype) / valid,
        "auc": auc(*error_curve(errors, thresholds, mask=mask_t)),
    }
    if dist_from_sym_gt is not None:
        out["flip_rate"] = torch.as_tensor(
            symmetric_flip_rate(dist, dist_from_sym_gt, predicted, mask=mask_t, scale=scale)
        )
        sym_e = symmetry_tolerant_errors(dist, dist_from_sym_gt, predicted, scale, mask=mask_t)
        out["auc_sym"] = auc(*error_curve(sym_e, thresholds, mask=mask_t))
    return out


# ----------------------------------------------------------------------------- ground truth
def ground_truth_distances(solver, source_samples, ground_truth, symmetry=None):
    """Target geodesics from the true image (and its mirror) of each source sample.

    Args:
        solver: anything with ``distances(sources) -> float64 [len(sources), N_t]`` on the
            target (``GeodesicSolver``).
        source_samples: int ``[n]`` source vertex indices.
        ground_truth: int64 ``[N_s]`` target vertex of every source vertex
            (:func:`load_ground_truth`).
        symmetry: optional int64 ``[N_t]`` mirror vertex of every target vertex
            (:func:`load_symmetry_map`).

    Returns:
        ``(dist_from_gt [n, N_t], dist_from_sym_gt [n, N_t] or None)``, float64 numpy.
    """
    samples = np.asarray(source_samples, dtype=np.int64).reshape(-1)
    gt = np.asarray(ground_truth, dtype=np.int64).reshape(-1)
    if samples.size and (samples.min() < 0 or samples.max() >= len(gt)):
        raise TensorError(f"source_samples must index the {len(gt)} source vertices")
    true_vertices = gt[samples]
    dist = np.asarray(solver.distances(true_vertices), dtype=np.float64)
    if symmetry is None:
        return dist, None
    sym = np.asarray(symmetry, dtype=np.int64).reshape(-1)
    if len(sym) != dist.shape[1]:
        raise MeshError(f"symmetry map has {len(sym)} entries, the target {dist.shape[1]} vertices")
    return dist, np.asarray(solver.distances(sym[true_vertices]), dtype=np.float64)


def evaluate(
    target,
    source_samples,
    predicted,
    *,
    ground_truth="identity",
    n_source: int | None = None,
    symmetry=None,
    target_samples=None,
    solver=None,
    diameter: float | None = None,
    thresholds=None,
) -> dict[str, float]:
    """One-call evaluation of a sparse map against ground truth: :func:`summarize` from meshes.

    Args:
        target: the target ``TriMesh``.
        source_samples: int ``[n]`` source vertex indices.
        predicted: int ``[n]`` matched target vertex per sample, ``-1`` = unmatched.
        ground_truth: ``"identity"``, a map file, or int ``[N_s]`` (see :func:`load_ground_truth`).
        n_source: source vertex count (needed unless the ground truth is an array).
        symmetry: optional int64 ``[N_t]`` mirror map of the target (or a ``.sym`` path), for
            the flip rate and the flips-allowed figures.
        target_samples: optional int ``[m]`` for the sampling floor.
        solver: a prebuilt target geodesic solver (default: ``GeodesicSolver(target)``, heat).
        diameter: the target's diameter (default: :func:`geodesic_diameter` of the solver).

    Returns:
        the :func:`summarize` dict, plus ``time_eval_s``.

    Example:
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> import numpy as np
        >>> source, target = synthetic_pair(0, resolution=1)
        >>> samples = np.arange(0, source.num_vertices, 50)
        >>> out = evaluate(target, samples, samples, n_source=source.num_vertices)
        >>> out["D_avg"], out["matched_fraction"]
        (0.0, 1.0)
    """
    import math
    import time

    from unispec_torch.mesh.geodesics import GeodesicSolver, geodesic_diameter

    start = time.perf_counter()
    if isinstance(ground_truth, (str, Path)):
        if n_source is None:
            raise MeshError("n_source is required when the ground truth is 'identity' or a file")
        gt = load_ground_truth(ground_truth, n_source, target.num_vertices)
    else:
        gt = load_ground_truth(
            np.asarray(ground_truth),
            len(np.asarray(ground_truth)) if n_source is None else n_source,
            target.num_vertices,
        )
    if isinstance(symmetry, (str, Path)):
        symmetry = load_symmetry_map(symmetry, target.num_vertices)
    solver = GeodesicSolver(target) if solver is None else solver
    dist, dist_sym = ground_truth_distances(solver, source_samples, gt, symmetry=symmetry)
    if diameter is None:
        diameter = geodesic_diameter(solver)
    out = summarize(
        dist,
        np.asarray(predicted),
        diameter=float(diameter),
        sqrt_area=math.sqrt(float(target.area)),
        target_samples=target_samples,
        dist_from_sym_gt=dist_sym,
        thresholds=thresholds,
    )
    out["time_eval_s"] = time.perf_counter() - start
    return out


def _read_indices(path) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise MeshFileError(f"map file not found: {path}")
    try:
        if path.suffix == ".npy":
            values = np.load(path, allow_pickle=False)
        else:
            values = np.loadtxt(path, dtype=np.float64, ndmin=1)
    except (OSError, ValueError) as exc:
        raise MeshFileError(f"cannot read index map {path}: {exc}") from exc
    values = np.asarray(values).reshape(-1)
    if values.size == 0:
        raise MeshFileError(f"index map {path} is empty")
    if not np.isfinite(values).all() or (values != np.round(values)).any():
        raise MeshFileError(f"index map {path} must hold integers, one per line")
    return values.astype(np.int64)


def load_symmetry_map(path, num_vertices: int | None = None) -> np.ndarray:
    """Read a left/right symmetry file (TOSCA ``.sym``: one **1-based** index per line).

    Args:
        path: text file, line ``i`` = 1-based index of vertex ``i``'s mirror image.
        num_vertices: the mesh's vertex count, checked against the file when given.

    Returns:
        int64 ``[N]``, 0-based mirror vertex of every vertex (not necessarily an involution:
        TOSCA's michael.sym is not).

    Raises:
        MeshFileError: missing/unreadable/non-integer file.
        MeshError: wrong length, or an index outside ``1..N`` (a 0 means a 0-based file).
    """
    values = _read_indices(path)
    n = len(values) if num_vertices is None else int(num_vertices)
    if len(values) != n:
        raise MeshError(f"symmetry map {path} has {len(values)} entries, the mesh {n} vertices")
    if values.min() < 1 or values.max() > n:
        hint = " (it looks 0-based; .sym files are 1-based)" if values.min() == 0 else ""
        raise MeshError(
            f"symmetry map {path} has indices outside 1..{n}: min {values.min()}, "
            f"max {values.max()}{hint}"
        )
    return values - 1


def load_ground_truth(source, n_source: int, n_target: int, *, one_based: bool | None = None):
    """Ground-truth target vertex of every source vertex.

    Args:
        source: ``"identity"`` (shared vertex order, needs ``n_source == n_target``), a path to
            a text file (one target index per source vertex, per line) or ``.npy`` file, or an
            integer array.
        n_source, n_target: vertex counts of the two meshes.
        one_based: index base of a file; ``None`` infers it (a ``0`` means 0-based, an index
            equal to ``n_target`` means 1-based) and refuses to guess when neither occurs.

    Returns:
        int64 ``[n_source]`` 0-based target vertex indices.

    Raises:
        MeshFileError: missing/unreadable file, or an undecidable base.
        MeshError: length or range mismatch with the meshes.
    """
    if isinstance(source, str) and source == "identity":
        if n_source != n_target:
            raise MeshError(
                f"identity ground truth needs equal vertex counts, got {n_source} and {n_target}"
            )
        return np.arange(n_source, dtype=np.int64)
    if isinstance(source, (str, Path)):
        values = _read_indices(source)
        if one_based is None:
            if values.min() == 0:
                one_based = False
            elif values.max() == n_target:
                one_based = True
            else:
                raise MeshFileError(
                    f"cannot tell whether {source} is 0- or 1-based (no 0 and no {n_target}); "
                    "pass one_based=True or False"
                )
        what = str(source)
    else:
        values = np.asarray(source)
        if values.dtype.kind not in "iu":
            raise MeshError(f"ground truth array must be integer, got {values.dtype}")
        values = values.astype(np.int64).reshape(-1)
        what = "ground truth array"
    if one_based:
        values = values - 1
    if len(values) != n_source:
        raise MeshError(f"{what} has {len(values)} entries, the source {n_source} vertices")
    if values.min() < 0 or values.max() >= n_target:
        raise MeshError(
            f"{what} has target indices outside 0..{n_target - 1} "
            f"(min {values.min()}, max {values.max()}, after base conversion)"
        )
    return values
