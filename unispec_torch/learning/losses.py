"""Losses on the soft correspondence between the samples of two shapes.

Both take the ``[B, n, m]`` soft matrix ``P`` (the USE layer's Sinkhorn output, or the
ablation's feature softmax), normalise its rows to distributions over the target samples
(``P~ = P / P 1``) and the two :class:`~unispec_torch.learning.shapes.ShapeBatch` es:

- :func:`supervised_loss` (ground truth on the template points): the expected geodesic
  error ``mean_i sum_j P~_ij d_T(y_i, t_j) / sqrt(A_T)``, with ``y_i`` the true image of
  source sample ``i`` (through the template point nearest to it) and ``t_j`` the target
  samples. It is 0 only when all the mass sits on target samples at the true image, and its
  scale is the collection metric's.
- :func:`distortion_loss` (no ground truth): the geodesic distortion of the soft map,
  ``mean_{i,k} |d_S(s_i, s_k) - (P~ D_T P~^T)_ik| / sqrt(A_S)``: an isometry keeps geodesic
  distances. It is blind to the left-right mirror (a mirror is an isometry too).

:func:`point_supervised_loss` works one level finer, on per-vertex features: the soft map of
``R`` ground-truth points of the source onto *every* target vertex, ``P = softmax_v(cos(f_S(x_r),
f_T(v)) / tau)``, and its expected geodesic error ``mean_r sum_v P_rv d_T(y_r, v) / sqrt(A_T)``
with ``y_r`` the true image of ``x_r``. The sample-level losses see the 200 target samples
only (a map is right when its mass sits on the sample nearest the truth, up to a sample
spacing); this one is scored as the collection metric scores the nearest-neighbour map.

Example:
    >>> from unispec_torch.mesh.synthetic import synthetic_pair
    >>> from unispec_torch.learning.shapes import collate_shapes, prepare_shape
    >>> s, t = (collate_shapes([prepare_shape(m, num_eigenpairs=8, num_samples=10)])
    ...         for m in synthetic_pair(0, resolution=0))
    >>> P = torch.full((1, 10, 10), 0.1)
    >>> float(distortion_loss(P, s, t)) > 0
    True
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from unispec_torch.errors import TensorError

__all__ = [
    "ground_truth_indices",
    "supervised_loss",
    "distortion_loss",
    "point_supervised_loss",
    "cosine_softmax",
    "check_soft",
]


def check_soft(soft, source, target, name: str = "soft") -> None:
    """``soft`` must be a ``[B, n_s, n_t]`` tensor for the two batches' sample counts."""
    B, n = source.sample_mask.shape
    m = target.sample_mask.shape[1]
    if not isinstance(soft, Tensor):
        raise TensorError(f"{name} must be a [B, n, m] tensor, got {type(soft).__name__} "
                          f"(a CorrespondenceResult built with soft=False has soft=None)")
    if soft.shape != (B, n, m):
        hint = ""
        if soft.dim() == 3 and (soft.shape[1] == source.mask.shape[1]
                                or soft.shape[2] == target.mask.shape[1]):
            hint = " (that is per-vertex: gather the features at the samples first)"
        raise TensorError(f"{name} must be [B, n, m] = [{B}, {n}, {m}] (samples of source and "
                          f"target), got {list(soft.shape)}{hint}")


def ground_truth_indices(source, target) -> tuple[Tensor, Tensor]:
    """True target vertex of every source sample: long ``[B, n]`` and bool mask ``[B, n]``.

    Uses the records' template points (``sample_points`` on the source, ``points`` on the
    target); samples whose template point has no vertex on the target are masked out.
    """
    B, n = source.sample_mask.shape
    index = np.zeros((B, n), dtype=np.int64)
    mask = np.zeros((B, n), dtype=bool)
    for b, (rs, rt) in enumerate(zip(source.records, target.records)):
        if rs.sample_points is None or rt.points is None:
            raise TensorError(f"pair {b} ({rs.name} -> {rt.name}) has no template points: "
                              f"prepare the shapes with points= (a collection's .vts)")
        if len(rt.points) <= int(rs.sample_points.max(initial=-1)):
            raise TensorError(f"pair {b}: {rs.name} and {rt.name} have different templates")
        gt = rt.points[rs.sample_points]
        index[b, : len(gt)] = np.maximum(gt, 0)
        mask[b, : len(gt)] = gt >= 0
    device = source.sample_mask.device
    return torch.as_tensor(index, device=device), torch.as_tensor(mask, device=device)


def _rows(soft: Tensor) -> Tensor:
    return soft / soft.sum(-1, keepdim=True).clamp_min(1e-12)


def _sqrt_area(batch) -> Tensor:
    return batch.mass.sum(-1).sqrt()


def supervised_loss(soft: Tensor, source, target, *, mirror_tolerant: bool = False) -> Tensor:
    """Expected geodesic error of the soft map (module docstring): a scalar.

    Args:
        soft: ``[B, n, m]`` non-negative, differentiable.
        source, target: :class:`~unispec_torch.learning.shapes.ShapeBatch` with template
            points (``prepare_shape(..., points=...)``).
        mirror_tolerant: per pair, the smaller of the loss against the truth and against its
            mirror (``sym_points``): for an intrinsic network that cannot tell left from
            right. Off by default: DiffusionNet's gradient features can.
    """
    check_soft(soft, source, target)
    gt, mask = ground_truth_indices(source, target)
    rows = _rows(soft)
    scale = _sqrt_area(target).view(-1, 1)

    def expected(index):
        # d_T(y_i, t_j) = sample_vertex_dist[b, j, y_i]
        table = target.sample_vertex_dist  # [B, m, N_t]
        d = torch.gather(table, 2, index.unsqueeze(1).expand(-1, table.shape[1], -1))
        return (rows * d.transpose(1, 2)).sum(-1) / scale  # [B, n]

    per_sample = expected(gt)
    count = mask.sum(-1)
    per_pair = (per_sample * mask).sum(-1) / count.clamp_min(1)
    if mirror_tolerant:
        sym = []
        for rs, rt in zip(source.records, target.records):
            if rt.sym_points is None:
                raise TensorError(f"{rt.name} has no mirror points (.sym.vts)")
            sym.append(rt.sym_points[rs.sample_points])
        sym = torch.as_tensor(np.stack(sym), device=gt.device)
        sym_mask = mask & (sym >= 0)
        mirrored = (expected(sym.clamp_min(0)) * sym_mask).sum(-1) / sym_mask.sum(-1).clamp_min(1)
        per_pair = torch.minimum(per_pair, mirrored)
    return per_pair[count > 0].mean()


def distortion_loss(soft: Tensor, source, target) -> Tensor:
    """Geodesic distortion of the soft map (module docstring; no ground truth): a scalar."""
    check_soft(soft, source, target)
    rows = _rows(soft)
    pulled = rows @ target.sample_dist @ rows.transpose(1, 2)  # [B, n, n]
    pair_mask = source.sample_mask.unsqueeze(2) & source.sample_mask.unsqueeze(1)
    diff = (source.sample_dist - pulled).abs() / _sqrt_area(source).view(-1, 1, 1)
    return (diff * pair_mask).sum() / pair_mask.sum().clamp_min(1)


def cosine_softmax(features_s: Tensor, features_t: Tensor, temperature: float,
                   mask_t: Tensor | None = None) -> Tensor:
    """Row softmax of cosine similarities / ``temperature``: ``[B, n, m]`` from features
    ``[B, n, C]`` and ``[B, m, C]``; columns outside the bool ``mask_t [B, m]`` get 0."""
    logits = F.normalize(features_s, dim=-1) @ F.normalize(features_t, dim=-1).transpose(1, 2)
    logits = logits / temperature
    if mask_t is not None:
        logits = logits.masked_fill(~mask_t.unsqueeze(1), float("-inf"))
    return torch.softmax(logits, -1)


def point_supervised_loss(features_s: Tensor, features_t: Tensor, points_s: Tensor,
                          truth_dist: Tensor, *, mask_t: Tensor | None = None,
                          scale: Tensor | None = None, temperature: float = 0.07) -> Tensor:
    """Expected geodesic error of the per-vertex soft map (module docstring): a scalar.

    Args:
        features_s: float ``[B, N_s, C]`` per-vertex source features; features_t: float
            ``[B, N_t, C]``.
        points_s: long ``[B, R]`` source vertices (``0 <= p < N_s``, no ``-1``: draw only
            points known on both shapes) with a known true image, ``R >= 1``.
        truth_dist: float ``[B, R, N_t]`` geodesic distance on the target from the true image
            of each point to every target vertex (padding columns are masked by ``mask_t``).
        mask_t: bool ``[B, N_t]`` real target vertices (default: all).
        scale: float ``[B]`` > 0 normaliser, e.g. ``sqrt`` of the target area (default 1).
        temperature: of the cosine softmax (finite, > 0).
    """
    if features_s.dim() != 3 or features_t.dim() != 3 or features_s.shape[0] != \
            features_t.shape[0] or features_s.shape[2] != features_t.shape[2]:
        raise TensorError(f"features_s [B, N_s, C] and features_t [B, N_t, C] expected, got "
                          f"{list(features_s.shape)} / {list(features_t.shape)}")
    B, N_t = features_t.shape[:2]
    if points_s.dim() != 2 or points_s.shape[0] != B or points_s.dtype != torch.long:
        raise TensorError(f"points_s must be long [B, R] with B = {B}, got "
                          f"{points_s.dtype} {list(points_s.shape)}")
    R = points_s.shape[1]
    if truth_dist.shape != (B, R, N_t):
        raise TensorError(f"truth_dist must be [B, R, N_t] = [{B}, {R}, {N_t}], got "
                          f"{list(truth_dist.shape)}")
    if R == 0:
        raise TensorError("points_s holds no point (R = 0)")
    if int(points_s.min()) < 0 or int(points_s.max()) >= features_s.shape[1]:
        raise TensorError(f"points_s must lie in [0, {features_s.shape[1]}) (no -1), got "
                          f"[{int(points_s.min())}, {int(points_s.max())}]")
    if not (np.isfinite(temperature) and temperature > 0):
        raise TensorError(f"temperature must be finite and positive, got {temperature}")
    if mask_t is not None:
        if mask_t.shape != (B, N_t) or mask_t.dtype != torch.bool:
            raise TensorError(f"mask_t must be bool [B, N_t] = [{B}, {N_t}], got "
                              f"{mask_t.dtype} {list(mask_t.shape)}")
        if not bool(mask_t.any(-1).all()):
            raise TensorError("mask_t leaves a pair without target vertices")
    if scale is not None and (scale.shape != (B,) or not bool((scale > 0).all())):
        raise TensorError(f"scale must be positive [B] = [{B}], got {list(scale.shape)}")
    index = points_s.unsqueeze(-1).expand(-1, -1, features_s.shape[-1])
    soft = cosine_softmax(torch.gather(features_s, 1, index), features_t, temperature, mask_t)
    expected = (soft * truth_dist.to(soft.dtype)).sum(-1)  # [B, R]
    if scale is not None:
        expected = expected / scale.to(expected).view(-1, 1)
    return expected.mean()
