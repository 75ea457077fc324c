"""The field's collection metric: geodesic error on template points, normalised by sqrt(area).

On FAUST_r, SCAPE_r, TOSCA_r (Ren et al. 2018) a map is scored on the points a collection's
``.vts`` files list: for ground-truth point ``k`` with true target vertex ``y_k`` and
predicted target vertex ``phi_k``,

    e_k = d_T(phi_k, y_k) / sqrt(area_T),

and a table prints ``100 * mean_k e_k`` per pair, then the mean over the pairs. A point is
*flipped* when its prediction is closer to the mirror ``y~_k`` of the truth (``.sym.vts``)
than to the truth, counted only where the two are more than ``min_separation`` apart in
space (points near the symmetry plane are neither). Distances come from the target's
geodesic solver, one solve per distinct predicted vertex, ``chunk_size`` at a time: never an
``N x N`` matrix. On FAUST_r the 5,000 points name about 3,500 distinct vertices, so a
benchmark may score a fixed subset of the points (:func:`~unispec_torch.benchmark.
run_benchmark`, ``num_points``) and says so.

The same function scores a dense map (``predicted = point_map[gt_source]``) and sparse
matches (only the points whose source vertex was matched; the rest are NaN and count as
failures in the PCK curve, :func:`~unispec_torch.metrics.error_curve`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from unispec_torch.errors import TensorError

__all__ = [
    "PointErrors",
    "dense_point_predictions",
    "sparse_point_predictions",
    "template_point_errors",
]


@dataclass
class PointErrors:
    """Per-point errors of one map.

    Attributes:
        errors: float64 ``[G]`` (NaN where unmatched or without ground truth).
        flipped: bool ``[G]`` or None (no mirror given); eligible: bool ``[G]`` or None.
        scale: the normaliser used (``sqrt(area_T)`` unless given).
    """

    errors: np.ndarray
    flipped: np.ndarray | None
    eligible: np.ndarray | None
    scale: float

    @property
    def mean(self) -> float:
        """Mean over the scored points (unmatched points excluded; see ``matched``)."""
        valid = np.isfinite(self.errors)
        return float(self.errors[valid].mean()) if valid.any() else float("nan")

    @property
    def matched(self) -> float:
        return float(np.isfinite(self.errors).mean()) if len(self.errors) else float("nan")

    @property
    def flip_rate(self) -> float:
        if self.flipped is None or not self.eligible.any():
            return float("nan")
        return float(self.flipped.sum() / self.eligible.sum())


def _indices(x, name: str, length: int | None = None) -> np.ndarray:
    x = np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x)
    if x.ndim != 1 or (x.size and x.dtype.kind not in "iu"):
        raise TensorError(f"{name} must be a 1-d integer array, got {x.dtype} {x.shape}")
    if length is not None and len(x) != length:
        raise TensorError(f"{name} has {len(x)} entries, expected {length}")
    return x.astype(np.int64)


def _distances_at(solver, sources: np.ndarray, columns: list, chunk_size: int) -> list:
    """``d(sources[g], c[g])`` for every g and every array ``c`` of ``columns``, one solve per
    distinct source, ``chunk_size`` sources per solver call."""
    out = [np.full(len(sources), np.nan) for _ in columns]
    distinct, inverse = np.unique(sources, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(len(distinct) + 1))
    for start in range(0, len(distinct), chunk_size):
        stop = min(start + chunk_size, len(distinct))
        dist = solver.distances(distinct[start:stop])  # [c, N_t]
        members = order[bounds[start] : bounds[stop]]
        for values, column in zip(out, columns):
            values[members] = dist[inverse[members] - start, column[members]]
    return out


def template_point_errors(
    solver,
    predicted,
    gt_target,
    *,
    scale: float | None = None,
    sym_target=None,
    min_separation: float = 0.05,
    chunk_size: int = 256,
    from_image: bool = True,
) -> PointErrors:
    """Geodesic errors of predicted target vertices on ground-truth points.

    Args:
        solver: the target's :class:`~unispec_torch.mesh.GeodesicSolver` (its mesh gives
            ``sqrt(area)`` when ``scale`` is None).
        predicted: int ``[G]`` predicted target vertex per point, ``-1`` = unmatched.
        gt_target: int ``[G]`` true target vertex per point, ``-1`` = unknown (partial ground
            truth: the point is not scored).
        scale: the normaliser (default ``sqrt`` of the target's surface area).
        sym_target: optional int ``[G]`` target vertex of each point's mirror (``.sym.vts``;
            ``-1`` = unknown).
        min_separation: truth-to-mirror straight-line distance (units of ``scale``) below
            which a point is not counted for flips.
        chunk_size: distinct sources per solver call (memory ``chunk_size x N_t``).
        from_image: solve from the predicted vertices (one pass; the default), or from the
            true points and their mirrors (two passes, for a solver that only holds rows for
            those, e.g. a table of the template points; the separation is then geodesic).

    Returns:
        :class:`PointErrors`.

    Raises:
        TensorError: shapes, dtypes or indices out of range; a non-positive scale.

    Example:
        >>> from unispec_torch.mesh import GeodesicSolver
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> import numpy as np
        >>> _, target = synthetic_pair(0, resolution=0)
        >>> gt = np.arange(0, target.num_vertices, 7)
        >>> out = template_point_errors(GeodesicSolver(target), gt, gt)
        >>> out.mean, out.matched
        (0.0, 1.0)
    """
    gt = _indices(gt_target, "gt_target")
    pred = _indices(predicted, "predicted", len(gt))
    num_vertices = int(solver.mesh.num_vertices) if hasattr(solver, "mesh") else None
    for name, values in (("predicted", pred), ("gt_target", gt)):
        if values.size and (values.min() < -1 or (num_vertices and values.max() >= num_vertices)):
            raise TensorError(
                f"{name} holds indices outside -1..{num_vertices - 1 if num_vertices else '?'}"
            )
    if scale is None:
        if not hasattr(solver, "mesh"):
            raise TensorError("scale is required when the solver carries no mesh")
        scale = float(np.sqrt(solver.mesh.area))
    if not (np.isfinite(scale) and scale > 0):
        raise TensorError(f"scale must be a positive finite number, got {scale}")
    errors = np.full(len(gt), np.nan)
    scored = (gt >= 0) & (pred >= 0)
    sym = None if sym_target is None else _indices(sym_target, "sym_target", len(gt))
    flipped = eligible = None
    both = scored if sym is None else scored & (sym >= 0)
    if from_image:
        # one solve per distinct *predicted* vertex gives both d(phi, y) and d(phi, y~)
        columns = [gt] if sym is None else [gt, np.where(sym >= 0, sym, 0)]
        rows = _distances_at(solver, pred[scored], [c[scored] for c in columns], chunk_size)
        errors[scored] = rows[0] / scale
        if sym is not None:
            to_mirror = np.full(len(gt), np.nan)
            to_mirror[scored] = rows[1] / scale
            # straight-line separation: a lower bound of the geodesic one, so no point near
            # the symmetry plane is counted (and no second pass of solves is needed)
            vertices = solver.mesh.vertices
            separation = np.zeros(len(gt))
            gap = vertices[gt[both]] - vertices[sym[both]]
            separation[both] = np.linalg.norm(gap, axis=1) / scale
    else:
        columns = [pred] if sym is None else [pred, np.where(sym >= 0, sym, 0)]
        rows = _distances_at(solver, gt[scored], [c[scored] for c in columns], chunk_size)
        errors[scored] = rows[0] / scale
        if sym is not None:
            separation = np.zeros(len(gt))
            separation[scored] = rows[1] / scale
            to_mirror = np.full(len(gt), np.nan)
            (to_mirror[both],) = _distances_at(solver, sym[both], [pred[both]], chunk_size)
            to_mirror[both] /= scale
    if sym is not None:
        eligible = both & (separation > min_separation)
        flipped = eligible & (to_mirror < errors)
    return PointErrors(errors, flipped, eligible, float(scale))


def dense_point_predictions(gt_source, point_map) -> np.ndarray:
    """Predictions on ground-truth points from a dense map: ``int64 [G]``, the image of the
    point's source vertex, -1 where the point has none (``gt_source`` -1: a vertex the mesh
    repair removed; a plain ``point_map[gt_source]`` would read the last vertex there).

    Example:
        >>> dense_point_predictions([2, -1, 0], np.array([5, 6, 7]))
        array([ 7, -1,  5])
    """
    gt = _indices(gt_source, "gt_source")
    point_map = _indices(point_map, "point_map")
    if gt.max(initial=-1) >= len(point_map):
        raise TensorError(
            f"gt_source holds vertex {int(gt.max())} but point_map covers {len(point_map)}"
        )
    return np.where(gt >= 0, point_map[np.maximum(gt, 0)], -1)


def sparse_point_predictions(gt_source, source_vertices, matches) -> np.ndarray:
    """Predictions on ground-truth points from sparse matches: ``int64 [G]``, the match of
    the point's source vertex where that vertex was a matched sample, else -1."""
    gt = _indices(gt_source, "gt_source")
    vertices = _indices(source_vertices, "source_vertices")
    targets = _indices(matches, "matches", len(vertices))
    size = max(int(gt.max(initial=-1)), int(vertices.max(initial=-1))) + 1
    lookup = np.full(size, -1, dtype=np.int64)
    lookup[vertices] = targets
    out = np.full(len(gt), -1, dtype=np.int64)
    out[gt >= 0] = lookup[gt[gt >= 0]]
    return out
