"""Geodesic distances from source vertices: heat method, Dijkstra, fast marching.

:class:`GeodesicSolver` precomputes once per mesh and then answers ``distances(sources)``
(float64 ``[S, N]``, memory ``O(S·N)``: never an ``N × N`` matrix) and ``pairwise(indices)``.
Distances between different connected components are ``inf``.

Methods and their accuracy (mean relative error against great circles on a 10K-vertex
icosphere, from the tests and the benchmark notes):

* ``"heat"`` (default): the heat method (Crane, Weischedel & Wachs 2013): diffuse for
  ``t = t_coef · h²`` (``h`` the mean edge length), normalise the gradient, solve a Poisson
  problem. Backend ``"potpourri3d"`` (C++, intrinsic Delaunay "robust" mode, about 0.7%)
  is run per connected component (its output across components is finite garbage); when it
  fails (e.g. it rejects the input) the ``"scipy"`` backend is used: the same method on the
  same intrinsic Delaunay triangulation (:mod:`unispec_torch.mesh.intrinsic`) with both
  systems prefactored (CHOLMOD, else SuperLU), batched over sources (0.9% from potpourri3d's
  distances on michael1, 0.3% with potpourri3d's own Poisson shift). Smooth, slightly
  over-smoothed near the source; not exactly symmetric (``pairwise`` symmetrises).
* ``"dijkstra"``: shortest paths along mesh edges (``scipy.sparse.csgraph``). Exact on
  the edge graph, overestimates surface geodesics by a few percent (zig-zag paths).
* ``"exact"``: first-order fast marching (potpourri3d ``MeshFastMarchingDistanceSolver``),
  about 1% on the icosphere; the name follows the architecture contract: it is the
  "exact-style" front propagation, not the MMP exact polyhedral algorithm (not available).

Example:
    >>> import trimesh
    >>> from unispec_torch.mesh import load_mesh, GeodesicSolver, geodesic_diameter
    >>> sphere = load_mesh(trimesh.creation.icosphere(subdivisions=4))
    >>> solver = GeodesicSolver(sphere)
    >>> solver.distances([0, 5]).shape
    (2, 2562)
    >>> round(geodesic_diameter(solver), 1)       # pi for the unit sphere
    3.1
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from unispec_torch.errors import ConfigError, SamplingError
from unispec_torch.mesh.intrinsic import intrinsic_delaunay, intrinsic_operators
from unispec_torch.mesh.io import TriMesh, connected_components
from unispec_torch.mesh.operators import _floor_mass
from unispec_torch.mesh.sparse_cholesky import SparseCholesky

__all__ = ["GeodesicSolver", "geodesic_diameter", "edge_graph"]

logger = logging.getLogger(__name__)

_METHODS = ("heat", "dijkstra", "exact")
_BACKENDS = ("auto", "potpourri3d", "scipy")
#: Sources per batch in the scipy heat backend ([batch, F, 3] gradients in memory).
_HEAT_BATCH = 32


def edge_graph(mesh: TriMesh) -> sp.csr_matrix:
    """Symmetric sparse ``[N, N]`` graph of mesh edges weighted by their Euclidean length."""
    edges = mesh.edges
    length = np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]], axis=1)
    # zero-length edges would vanish from a sparse graph (disconnecting it): keep them tiny
    length = np.maximum(length, 1e-300)
    n = mesh.num_vertices
    graph = sp.coo_matrix((length, (edges[:, 0], edges[:, 1])), shape=(n, n))
    return (graph + graph.T).tocsr()


class _ScipyHeat:
    """The heat method on the intrinsic Delaunay triangulation, both systems prefactored
    (block-diagonal over components, so several components need no special care beyond the
    ``inf`` mask): what potpourri3d's robust solver computes, batched over sources.

    Gradient and integrated divergence are sparse matrices on the intrinsic faces (``G [2F,
    N]``, ``D = G^T A [N, 2F]``), so a batch of sources is two multi-right-hand-side solves
    (:class:`~unispec_torch.mesh.sparse_cholesky.SparseCholesky`) and two sparse products.
    With the extrinsic gradient instead (and the same Laplacian) michael1's distances were
    1.2% off potpourri3d's; with the intrinsic one 0.9%, and 0.3% with potpourri3d's Poisson
    shift ``1e-6 I``, not used here: it screens the more, the more vertices a mesh has
    (docs/results.md, "Speed").
    """

    def __init__(self, mesh: TriMesh, t_coef: float):
        triangulation = intrinsic_delaunay(mesh.vertices, mesh.faces)
        stiffness, mass, self.gradient, area = intrinsic_operators(
            triangulation, mesh.num_vertices
        )
        mass = _floor_mass(mass)
        # the mean length of the input's edges, as potpourri3d's solver (its distances were
        # closest with it: docs/results.md, "Speed")
        edges = mesh.edges
        h = float(np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]],
                                 axis=1).mean())
        self.num_vertices = mesh.num_vertices
        self.divergence = (self.gradient.T @ sp.diags(np.repeat(area, 2))).tocsr()
        mass_matrix = sp.diags(mass)
        self.heat_solver = SparseCholesky(mass_matrix + t_coef * h * h * stiffness)
        # L is singular (constants): a shift far below lambda_1 ~ 4 pi / area makes it definite
        # without screening the Poisson problem (relative to max(L_ii / m_i) it is not: one
        # sliver triangle makes that 1e7 times larger and the distances shrink)
        shift = 1e-8 * 4.0 * np.pi / float(mass.sum())
        self.poisson_solver = SparseCholesky(stiffness + shift * mass_matrix)

    def __call__(self, sources: np.ndarray) -> np.ndarray:
        out = np.empty((len(sources), self.num_vertices))
        for start in range(0, len(sources), _HEAT_BATCH):
            batch = sources[start : start + _HEAT_BATCH]
            columns = np.arange(len(batch))
            rhs = np.zeros((self.num_vertices, len(batch)))
            rhs[batch, columns] = 1.0
            heat = self.heat_solver.solve(rhs)  # [N, B]
            grad = (self.gradient @ heat).reshape(-1, 2, len(batch))  # [F, 2, B]
            norm = np.sqrt(np.einsum("fxb,fxb->fb", grad, grad))[:, None, :]
            field = -np.divide(grad, norm, out=np.zeros_like(grad), where=norm > 0)
            div = self.divergence @ field.reshape(-1, len(batch))  # [N, B]
            phi = self.poisson_solver.solve(div)
            out[start : start + len(batch)] = (phi - phi[batch, columns][None, :]).T
        return out


class GeodesicSolver:
    """Reusable geodesic distance solver for one mesh.

    Args:
        mesh: :class:`~unispec_torch.mesh.io.TriMesh`.
        method: ``"heat"``, ``"dijkstra"`` or ``"exact"`` (see the module docstring).
        t_coef: heat-method time step factor (``t = t_coef · h²``).
        backend: heat-method backend: ``"auto"`` (potpourri3d, falling back to scipy),
            ``"potpourri3d"`` or ``"scipy"`` (batched: many sources cost little more than one).

    Attributes:
        num_components, component_labels (int64 ``[N]``), backend (the one in use).
    """

    def __init__(
        self,
        mesh: TriMesh,
        *,
        method: str = "heat",
        t_coef: float = 1.0,
        backend: str = "auto",
    ):
        if method not in _METHODS:
            raise ConfigError(f"unknown geodesic method {method!r}; use one of {_METHODS}")
        if backend not in _BACKENDS:
            raise ConfigError(f"unknown heat backend {backend!r}; use one of {_BACKENDS}")
        if not (np.isfinite(t_coef) and t_coef > 0):
            raise ConfigError(f"t_coef must be a positive number, got {t_coef!r}")
        self.mesh = mesh
        self.method = method
        self.t_coef = float(t_coef)
        self.num_vertices = mesh.num_vertices
        self.num_components, self.component_labels = connected_components(mesh)
        self.backend = None
        self._parts = []  # per component: (global vertex ids, local solver)
        if method == "dijkstra":
            self._graph = edge_graph(mesh)
            self.backend = "scipy"
        elif method == "heat" and backend == "scipy":
            self._scipy = _ScipyHeat(mesh, self.t_coef)
            self.backend = "scipy"
        else:
            try:
                self._build_pp3d_parts()
                self.backend = "potpourri3d"
            except Exception as exc:  # pp3d rejects some inputs; scipy handles them
                if method == "exact" or backend == "potpourri3d":
                    raise
                logger.warning("potpourri3d failed (%s); using the scipy heat method", exc)
                self._scipy = _ScipyHeat(mesh, self.t_coef)
                self.backend = "scipy"

    def _build_pp3d_parts(self) -> None:
        import potpourri3d as pp3d

        for label in range(self.num_components):
            if self.num_components == 1:
                ids = np.arange(self.num_vertices)
                part = self.mesh
            else:
                part = self.mesh.submesh(self.component_labels == label)
                ids = np.flatnonzero(self.component_labels == label)
            if self.method == "heat":
                solver = pp3d.MeshHeatMethodDistanceSolver(
                    part.vertices, part.faces, t_coef=self.t_coef
                )
            else:
                solver = _FastMarching(part, pp3d)
            self._parts.append((ids, solver))

    def _check_sources(self, sources) -> np.ndarray:
        sources = np.asarray(sources)
        if sources.ndim == 0:
            sources = sources[None]
        if sources.ndim != 1 or not np.issubdtype(sources.dtype, np.integer):
            raise SamplingError(
                f"sources must be a 1-d integer array of vertex indices, got "
                f"shape {sources.shape} dtype {sources.dtype}"
            )
        bad = (sources < 0) | (sources >= self.num_vertices)
        if bad.any():
            raise SamplingError(
                f"{int(bad.sum())} source indices outside [0, {self.num_vertices}) "
                f"(first: {int(sources[bad][0])})"
            )
        return sources.astype(np.int64)

    def distances(self, sources) -> np.ndarray:
        """Geodesic distances from each source to every vertex.

        Args:
            sources: int ``[S]`` vertex indices (a scalar is one source).

        Returns:
            float64 ``[S, N]``; 0 at the source, ``inf`` on other components, >= 0.
        """
        sources = self._check_sources(sources)
        if self.method == "dijkstra":
            # the graph is symmetric: directed=True skips scipy's per-call transpose
            return dijkstra(self._graph, directed=True, indices=sources)
        if self.backend == "scipy":
            out = self._scipy(sources)
            out[self.component_labels[sources][:, None] != self.component_labels[None, :]] = np.inf
        else:
            out = np.full((len(sources), self.num_vertices), np.inf)
            for row, s in enumerate(sources):
                ids, solver = self._parts[self.component_labels[s]]
                local = int(np.searchsorted(ids, s))
                out[row, ids] = solver.compute_distance(local)
        np.maximum(out, 0.0, out=out)
        out[np.arange(len(sources)), sources] = 0.0
        return out

    def pairwise(self, indices) -> np.ndarray:
        """Symmetric float64 ``[n, n]`` distances among ``indices`` (zero diagonal).

        The heat method is not exactly symmetric; the two directions are averaged.
        """
        indices = self._check_sources(indices)
        d = self.distances(indices)[:, indices]
        d = 0.5 * (d + d.T)
        np.fill_diagonal(d, 0.0)
        return d

    def __repr__(self) -> str:
        return (
            f"GeodesicSolver(method={self.method!r}, backend={self.backend!r}, "
            f"N={self.num_vertices}, components={self.num_components})"
        )


class _FastMarching:
    def __init__(self, mesh: TriMesh, pp3d):
        self._solver = pp3d.MeshFastMarchingDistanceSolver(mesh.vertices, mesh.faces)
        # one incident face and corner per vertex, to express a vertex as a surface point
        corner_of = np.full(mesh.num_vertices, -1, dtype=np.int64)
        face_of = np.full(mesh.num_vertices, -1, dtype=np.int64)
        for c in range(3):
            face_of[mesh.faces[:, c]] = np.arange(mesh.num_faces)
            corner_of[mesh.faces[:, c]] = c
        self._face_of, self._corner_of = face_of, corner_of

    def compute_distance(self, vertex: int) -> np.ndarray:
        bary = [0.0, 0.0, 0.0]
        bary[int(self._corner_of[vertex])] = 1.0
        point = (int(self._face_of[vertex]), bary)
        return np.asarray(self._solver.compute_distance([[point]])).ravel()


def geodesic_diameter(solver: GeodesicSolver, samples=None) -> float:
    """Largest finite geodesic distance, estimated by a double sweep.

    Without ``samples`` the sweep starts at the vertex of the largest component nearest to
    its centroid: the farthest vertex ``a`` from it, then the farthest vertex from ``a``; the
    result is the largest distance seen (a lower bound, tight on convex-like shapes). With
    ``samples`` (int ``[n]``) it is the largest distance from the samples, refined by one
    sweep from the farthest vertex found.

    Returns:
        float (0.0 for a single vertex).
    """
    labels = solver.component_labels
    if samples is None:
        vertices = solver.mesh.vertices
        members = np.flatnonzero(labels == 0)
        centre = vertices[members].mean(axis=0)
        start = members[np.argmin(np.linalg.norm(vertices[members] - centre, axis=1))]
        d = solver.distances([start])[0]
    else:
        d = solver.distances(samples)
        d = np.where(np.isfinite(d), d, -np.inf).max(axis=0)
    far = int(np.argmax(np.where(np.isfinite(d), d, -np.inf)))
    d_far = solver.distances([far])[0]
    best = max(np.max(d[np.isfinite(d)]), np.max(d_far[np.isfinite(d_far)]))
    if samples is None:
        far2 = int(np.argmax(np.where(np.isfinite(d_far), d_far, -np.inf)))
        d2 = solver.distances([far2])[0]
        best = max(best, float(np.max(d2[np.isfinite(d2)])))
    return float(best)
