"""Scoring learned features with the collection metric (template points, / sqrt(area)).

A dense map from per-vertex features is the nearest neighbour in feature space,
``phi(v) = argmin_w ||f_S(v) - f_T(w)||`` (:func:`~unispec_torch.dense.nearest_neighbor`),
the way DiffusionNet-based pipelines read their features out; it is scored on the
ground-truth points by ``template_point_errors`` (mean geodesic error / sqrt(target area),
flips against the ``.sym.vts`` mirror).

Repeated validation solves the same target geodesics every epoch, so
:class:`DistanceTable` serves them from one all-pairs matrix per target (computed once by the
heat method, cached on disk: ``N^2`` float32, 100 MB for 5K vertices) through the solver
interface the metric takes (``.mesh``, ``.distances(sources)``), for the template points
(every ``stride``-th, :func:`scored_points`) or for all vertices.

Example:
    >>> import numpy as np, torch
    >>> from unispec_torch.mesh.synthetic import synthetic_pair
    >>> from unispec_torch.learning.shapes import prepare_shape
    >>> s, t = (prepare_shape(m, num_eigenpairs=8, num_samples=4,
    ...                       points=np.arange(m.num_vertices)) for m in synthetic_pair(0, 0))
    >>> f = torch.as_tensor(s.mesh.vertices, dtype=torch.float32)
    >>> score_features(f, f, s, DistanceTable(s.mesh)).mean
    0.0
"""

from __future__ import annotations

import hashlib

import numpy as np
import torch
from torch import Tensor

from unispec_torch.dense import nearest_neighbor
from unispec_torch.errors import TensorError
from unispec_torch.mesh import GeodesicSolver
from unispec_torch.metrics import PointErrors, dense_point_predictions, template_point_errors

__all__ = [
    "DistanceTable",
    "feature_point_map",
    "scored_points",
    "score_features",
    "score_map",
    "pipeline_point_map",
]


class DistanceTable:
    """Geodesic distances from a fixed set of source vertices, behind the solver interface.

    Args:
        mesh: :class:`~unispec_torch.mesh.TriMesh`.
        sources: int vertices the table holds rows for (default: all, ``N^2`` float32).
        cache: optional :class:`~unispec_torch.mesh.cache.OperatorCache`.
        chunk_size: sources per heat-method call while building the table.
    """

    def __init__(self, mesh, sources=None, *, cache=None, chunk_size: int = 512) -> None:
        self.mesh = mesh
        n = mesh.num_vertices
        rows = np.arange(n) if sources is None else np.unique(np.asarray(sources, np.int64))
        rows = rows[rows >= 0]

        def build():
            solver = GeodesicSolver(mesh)
            out = np.empty((len(rows), n), dtype=np.float32)
            for start in range(0, len(rows), chunk_size):
                out[start : start + chunk_size] = solver.distances(rows[start : start + chunk_size])
            return {"table": out}

        digest = hashlib.sha1(rows.tobytes()).hexdigest()[:16]
        params = {"method": "heat", "sources": digest, "version": 1}
        data = cache.get_or_compute(mesh, "geodesic_table", params, build) if cache else build()
        self.table = np.asarray(data["table"])
        self.lookup = np.full(n, -1, dtype=np.int64)
        self.lookup[rows] = np.arange(len(rows))

    def distances(self, sources) -> np.ndarray:
        """float64 ``[len(sources), N]``; every source must be one of the table's."""
        index = self.lookup[np.asarray(sources, dtype=np.int64)]
        if (index < 0).any():
            raise TensorError("a source vertex is not in this DistanceTable")
        return self.table[index].astype(np.float64)


def feature_point_map(features_s: Tensor, features_t: Tensor, query=None) -> np.ndarray:
    """Nearest neighbour in feature space: int64 ``[Q]`` target vertex per query vertex.

    Args:
        features_s: ``[N_s, C]``; features_t: ``[N_t, C]`` (same dtype / device).
        query: source vertices to map (int ``[Q]``, default all; ``-1`` entries give ``-1``).
    """
    if features_s.dim() != 2 or features_t.dim() != 2 or features_s.shape[1] != features_t.shape[1]:
        raise TensorError(
            f"features_s [N_s, C] and features_t [N_t, C] expected, got "
            f"{list(features_s.shape)} / {list(features_t.shape)}"
        )
    if query is None:
        return nearest_neighbor(features_s, features_t).cpu().numpy()
    query = np.asarray(query, dtype=np.int64)
    out = np.full(len(query), -1, dtype=np.int64)
    ok = query >= 0
    index = torch.as_tensor(query[ok], device=features_s.device)
    out[ok] = nearest_neighbor(features_s[index], features_t).cpu().numpy()
    return out


def scored_points(record, stride: int = 1) -> np.ndarray:
    """Target vertices a :class:`DistanceTable` needs to score maps onto ``record`` on every
    ``stride``-th template point: the points and their mirrors."""
    points = [record.points[::stride]]
    if record.sym_points is not None:
        points.append(record.sym_points[::stride])
    return np.concatenate(points)


def score_map(point_map, source, target, solver, *, stride: int = 1) -> PointErrors:
    """Collection metric of a dense map ``int [N_s]`` between two
    :class:`~unispec_torch.learning.shapes.ShapeRecord` s with template points, on every
    ``stride``-th point (1: all, the published protocol)."""
    point_map = np.asarray(point_map, dtype=np.int64)
    if source.points is None or target.points is None:
        raise TensorError("source and target need template points (prepare_shape(points=...))")
    predicted = dense_point_predictions(source.points[::stride], point_map)
    sym = None if target.sym_points is None else target.sym_points[::stride]
    # the table holds rows for the template points and their mirrors: solve from the truth
    return template_point_errors(
        solver, predicted, target.points[::stride], sym_target=sym, from_image=False
    )


def score_features(
    features_s: Tensor, features_t: Tensor, source, target, solver, *, stride: int = 1
) -> PointErrors:
    """:func:`score_map` of the :func:`feature_point_map` of two shapes' features."""
    return score_map(
        feature_point_map(features_s, features_t), source, target, solver, stride=stride
    )


def pipeline_point_map(
    features_s: Tensor, features_t: Tensor, source, target, *, layer=None, **dense_options
) -> np.ndarray:
    """Dense map of the correspondence pipeline run on given per-vertex features.

    The features at the records' FPS samples are the signatures of the USE layer
    (``layer``, default :class:`~unispec_torch.nn.UnifiedSpectralCorrespondence` with the
    library's defaults), its exact assignment gives the sparse matches, and
    :func:`~unispec_torch.dense.dense_correspondence` (landmark functional map + ZoomOut on
    the records' eigenpairs) turns them into a vertex map. The same function serves learned
    features and the HKS, so the two are compared in one pipeline.

    Args:
        features_s: ``[N_s, C]``; features_t: ``[N_t, C]``.
        source, target: :class:`~unispec_torch.learning.shapes.ShapeRecord`.
        layer: a correspondence module with ``hard=True``.
        dense_options: keywords of :func:`~unispec_torch.dense.dense_correspondence`.

    Returns:
        int64 ``[N_s]``.
    """
    from unispec_torch.dense import dense_correspondence
    from unispec_torch.nn import UnifiedSpectralCorrespondence

    layer = layer or UnifiedSpectralCorrespondence()
    dtype, device = features_s.dtype, features_s.device

    def side(record, features):
        samples = torch.as_tensor(record.samples, device=device)
        dist = torch.as_tensor(
            record.sample_vertex_dist[:, record.samples], dtype=dtype, device=device
        )
        return samples, features[samples][None], dist[None]

    samples_s, fs, ds = side(source, features_s)
    samples_t, ft, dt = side(target, features_t)
    with torch.no_grad():
        index = layer(fs, ft, ds, dt).index[0]
    matched = index >= 0
    ops = [
        torch.as_tensor(getattr(r, name), dtype=dtype, device=device)
        for r in (source, target)
        for name in ("evals", "evecs", "mass")
    ]
    dense = dense_correspondence(
        *ops,
        samples_s[matched],
        samples_t[index[matched]],
        faces_t=torch.as_tensor(target.mesh.faces, device=device),
        **dense_options,
    )
    return dense.point_map.cpu().numpy()
