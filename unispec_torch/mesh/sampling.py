"""Sparse samples on a mesh: geodesic farthest-point sampling and Hilaga importance sampling.

Both return the sample indices **and** the geodesic distances from the samples to every
vertex (float64 ``[n, N]``), because every caller needs them next (affinities, geodesic
fields, metrics) and FPS computes them anyway: ``farthest_point_sampling(mesh, 200)`` costs
exactly 200 single-source solves.

* :func:`farthest_point_sampling` (Eldar et al. 1997; Moenning & Dodgson 2003): each new
  sample is the vertex farthest from the samples so far; the insertion distances (= the
  covering radii) never increase. Started at :func:`extremity_vertex` by default so two poses
  of one shape start at corresponding points (as Sahillioğlu & Yemez do).
* :func:`importance_sampling`: Hilaga et al. 2001's base-vertex covering, the paper's
  "importance sampling": visit vertices in a seeded random order, make each uncovered vertex
  a base and mark every vertex within geodesic radius ``r`` as covered; ``r`` is bisected
  so that exactly ``n`` bases come out (background notes section 5).

Example:
    >>> import trimesh
    >>> from unispec_torch.mesh import load_mesh, farthest_point_sampling
    >>> sphere = load_mesh(trimesh.creation.icosphere(subdivisions=3))
    >>> idx, dist = farthest_point_sampling(sphere, 10)
    >>> idx.shape, dist.shape
    ((10,), (10, 642))
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra

from unispec_torch.errors import ConfigError, SamplingError
from unispec_torch.mesh.geodesics import GeodesicSolver, edge_graph
from unispec_torch.mesh.io import TriMesh, connected_components

__all__ = ["farthest_point_sampling", "importance_sampling", "extremity_vertex"]

#: Base vertices used to approximate Hilaga's mu (integral of geodesic distance).
_MU_BASES = 16


def _check_count(mesh: TriMesh, n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise SamplingError(f"the number of samples must be an integer, got {n!r}")
    if n < 1:
        raise SamplingError(f"the number of samples must be at least 1, got {n}")
    if n > mesh.num_vertices:
        raise SamplingError(
            f"requested {n} samples but the mesh has only {mesh.num_vertices} vertices"
        )
    return int(n)


def _check_solver(mesh: TriMesh, solver: GeodesicSolver | None) -> GeodesicSolver:
    if solver is None:
        return GeodesicSolver(mesh)
    if solver.num_vertices != mesh.num_vertices:
        raise ConfigError(
            f"the solver belongs to a mesh with {solver.num_vertices} vertices, "
            f"not this one ({mesh.num_vertices})"
        )
    return solver


def _finite_max(values: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(values), values, -np.inf)


def extremity_vertex(mesh: TriMesh, solver: GeodesicSolver | None = None) -> int:
    """A vertex "far from everything": the maximum of Hilaga's ``mu`` on the largest component.

    ``mu(v) = sum_b area(b) · d(v, b)`` over 16 base vertices spread by farthest-point
    sampling (started at the vertex farthest from the vertex nearest the centroid), each owning
    the area of the vertices nearest to it. ``mu`` depends only on intrinsic distances, so on
    two near-isometric poses its maximum lands on corresponding points (up to the shape's own
    symmetries, e.g. left/right), unlike a choice by coordinates or vertex index. As ``mu``
    from a few bases is coarse, the result is then moved to the tip of that limb: among the
    vertices within a fifth of the span (the distance from the ``mu`` maximum to the vertex
    farthest from it, the "opposite end"), the one farthest from the opposite end.

    Args:
        mesh: :class:`TriMesh`.
        solver: distances to use; default: Dijkstra on the edge graph (cheap: 19 sweeps of
            ``O(E log N)``; mu is an average, so the few-percent Dijkstra bias cancels).

    Returns:
        vertex index (int).
    """
    _, labels = connected_components(mesh)
    if solver is None:
        graph = edge_graph(mesh)

        def dist(sources):
            return dijkstra(graph, directed=True, indices=np.asarray(sources))

    else:
        dist = _check_solver(mesh, solver).distances
    members = np.flatnonzero(labels == 0)
    centre = mesh.vertices[members].mean(axis=0)
    seed = int(members[np.argmin(np.linalg.norm(mesh.vertices[members] - centre, axis=1))])
    seed_dist = dist([seed])[0]
    bases = [int(np.argmax(_finite_max(seed_dist)))]
    rows = [dist([bases[0]])[0]]
    nearest = rows[0].copy()
    for _ in range(min(_MU_BASES, len(members)) - 1):
        candidate = np.where(labels == 0, nearest, -np.inf)
        bases.append(int(np.argmax(candidate)))
        rows.append(dist([bases[-1]])[0])
        np.minimum(nearest, rows[-1], out=nearest)
    base_dist = np.stack(rows)  # [B, N]
    owner = np.argmin(np.where(np.isfinite(base_dist), base_dist, np.inf), axis=0)
    area = np.bincount(owner[members], weights=mesh.vertex_areas[members], minlength=len(bases))
    mu = area @ np.where(np.isfinite(base_dist), base_dist, 0.0)
    candidate = int(np.argmax(np.where(labels == 0, mu, -np.inf)))
    # mu from a few bases is coarse near its maximum: move to the tip of that limb, the
    # vertex within a fifth of the span that is farthest from the opposite end of the shape
    from_candidate = dist([candidate])[0]
    opposite = int(np.argmax(_finite_max(from_candidate)))
    from_opposite = dist([opposite])[0]
    limb = from_candidate <= 0.2 * from_candidate[opposite]
    return int(np.argmax(np.where(limb & (labels == 0), from_opposite, -np.inf)))


def farthest_point_sampling(
    mesh: TriMesh,
    n: int,
    *,
    solver: GeodesicSolver | None = None,
    start="extremity",
    seed: int = 0,
    selection: str = "solver",
) -> tuple[np.ndarray, np.ndarray]:
    """Geodesic farthest-point sampling.

    ``s_0 = start``; ``s_{k+1} = argmax_v min_{i <= k} d(s_i, v)``. Vertices on components
    without a sample are at distance ``inf``, so each component is sampled once before any
    component is sampled a second time (as far as ``n`` allows).

    ``selection="solver"`` takes ``d`` from ``solver``, one solve per new sample.
    ``selection="graph"`` takes it from Dijkstra on the edge graph, each search pruned at
    the current covering radius (a new sample only updates its own Voronoi cell), and then
    the returned distances from ``solver`` in one batched call: the same kind of evenly spread
    samples at a fraction of the cost with a batched solver (the ``"scipy"`` heat backend;
    ``docs/results.md``, "Speed").

    Args:
        mesh: :class:`TriMesh`.
        n: number of samples, ``1 <= n <= N``.
        solver: :class:`GeodesicSolver` to reuse (default: a new heat-method solver).
        start: ``"extremity"`` (:func:`extremity_vertex`), ``"random"`` (seeded) or a vertex
            index.
        seed: seed of ``"random"``; with the other starts the result is deterministic anyway.
        selection: ``"solver"`` or ``"graph"``: the distances that pick the samples (above).

    Returns:
        ``(indices, distances)``: int64 ``[n]`` distinct vertex indices in insertion order and
        float64 ``[n, N]`` geodesic distances from each sample (row ``i`` for sample ``i``).

    Raises:
        SamplingError: ``n`` out of range or a bad start index. ConfigError: unknown start.
    """
    n = _check_count(mesh, n)
    solver = _check_solver(mesh, solver)
    if selection not in ("solver", "graph"):
        raise ConfigError(f"selection must be 'solver' or 'graph', got {selection!r}")
    if isinstance(start, str):
        if start == "extremity":
            first = extremity_vertex(mesh)
        elif start == "random":
            first = int(np.random.default_rng(seed).integers(mesh.num_vertices))
        else:
            raise ConfigError(
                f"start must be 'extremity', 'random' or a vertex index, got {start!r}"
            )
    elif isinstance(start, (int, np.integer)) and not isinstance(start, bool):
        if not 0 <= start < mesh.num_vertices:
            raise SamplingError(f"start vertex {start} outside [0, {mesh.num_vertices})")
        first = int(start)
    else:
        raise ConfigError(f"start must be 'extremity', 'random' or a vertex index, got {start!r}")

    if selection == "graph":
        graph = edge_graph(mesh)

        def reach(vertex: int, radius: float) -> np.ndarray:
            # pruned at the covering radius: farther vertices cannot get nearer to the samples;
            # the graph is symmetric, directed=True skips scipy's per-call transpose
            return dijkstra(graph, directed=True, indices=vertex, limit=radius)

        indices, _ = _farthest_point_order(mesh.num_vertices, n, first, reach)
        return indices, solver.distances(indices)
    return _farthest_point_order(
        mesh.num_vertices, n, first, lambda vertex, _: solver.distances([vertex])[0]
    )


def _farthest_point_order(num_vertices: int, n: int, first: int, reach):
    """``(indices int64 [n], rows float64 [n, N])``: the farthest-point order from ``first``,
    ``reach(vertex, covering_radius)`` giving each new sample's distance row (exact below the
    radius, anything >= it beyond)."""
    indices = np.empty(n, dtype=np.int64)
    rows = np.empty((n, num_vertices))
    nearest = np.full(num_vertices, np.inf)
    chosen = np.zeros(num_vertices, dtype=bool)
    current = first
    for i in range(n):
        indices[i] = current
        chosen[current] = True
        rows[i] = reach(current, float(np.max(nearest)))
        np.minimum(nearest, rows[i], out=nearest)
        if i + 1 < n:
            # never pick a vertex twice (coincident vertices have distance 0 to a sample)
            current = int(np.argmax(np.where(chosen, -1.0, nearest)))
    return indices, rows


def importance_sampling(
    mesh: TriMesh,
    n: int,
    *,
    solver: GeodesicSolver | None = None,
    seed: int = 0,
    return_areas: bool = False,
):
    """Hilaga et al. 2001 base-vertex sampling ("importance sampling" in the paper).

    Vertices are visited in a random order drawn from ``seed``; an uncovered vertex becomes a
    base and covers every vertex within geodesic radius ``r`` (truncated Dijkstra on the edge
    graph). ``r`` starts at
    ``sqrt(A / (n π))`` and is bisected until exactly ``n`` bases come out (if the count
    jumps over ``n``, the smallest count above ``n`` is used and the extra bases, last in
    visit order, are dropped).

    Args:
        mesh: :class:`TriMesh`.
        n: number of samples, ``1 <= n <= N``.
        solver: :class:`GeodesicSolver` for the returned distances (default: heat method).
        seed: visiting order.
        return_areas: also return the float64 ``[n]`` area each base stands for (its
            geodesic Voronoi cell under ``solver``; the areas sum to the mesh area).

    Returns:
        ``(indices int64 [n], distances float64 [n, N])`` (``+ (areas,)`` on request).
    """
    n = _check_count(mesh, n)
    solver = _check_solver(mesh, solver)
    graph = edge_graph(mesh)
    order = np.random.default_rng(seed).permutation(mesh.num_vertices)
    vertex_area = mesh.vertex_areas

    def cover(radius: float):
        covered = np.zeros(mesh.num_vertices, dtype=bool)
        bases = []
        for v in order:
            if covered[v]:
                continue
            # the graph is symmetric: directed=True skips scipy's per-call transpose (10x)
            d = dijkstra(graph, directed=True, indices=int(v), limit=radius)
            bases.append(int(v))
            covered |= np.isfinite(d)
            if len(bases) > 4 * n:  # far too many: the radius is too small
                break
        return bases

    radius = float(np.sqrt(mesh.area / (n * np.pi)))
    low, high = 0.0, np.inf  # radii known to give more / fewer than n bases
    best = None
    for _ in range(60):
        bases = cover(radius)
        count = len(bases)
        if count == n:
            best = bases
            break
        if count > n:
            low = radius
            if best is None or len(best) > count:
                best = bases
        else:
            high = radius
        # the count scales like area / r^2: use that guess when it stays inside the bracket
        guess = radius * np.sqrt(count / n)
        radius = guess if low < guess < high else (
            0.5 * (low + high) if np.isfinite(high) else 2.0 * radius
        )
    if best is None:  # cannot happen for n <= N (radius -> 0 gives N bases); be explicit
        raise SamplingError(f"no covering radius gives {n} bases on {mesh!r}")
    indices = np.asarray(best[:n], dtype=np.int64)
    distances = solver.distances(indices)
    if return_areas:
        # the area each base stands for: its geodesic Voronoi cell (sums to the mesh area
        # even when extra bases were dropped)
        owner = np.argmin(distances, axis=0)
        areas = np.bincount(owner, weights=vertex_area, minlength=n)
        return indices, distances, areas
    return indices, distances
