"""Vertex refinement: each sparse match moved to the target vertex that best agrees with the
geodesic distances to the other matches (:func:`refine_matches`).

Only the samples' distance fields are known (``[n, N]`` per shape), so every reference pair
has one end on a sample and the other on a refined vertex; the two directions are refined
alternately, in windows of a few sample spacings that follow the matches.
"""

from __future__ import annotations

import numpy as np

from unispec_torch.errors import TensorError

#: windows with more candidates than this are searched coarse to fine when the mesh's
#: one-rings are given (large meshes: about 2,600 candidates per window at 53K vertices,
#: at most 904 at 5K, where the search stays exhaustive)
COARSE_TO_FINE_ABOVE = 1500
#: candidates of the coarse pass; the best few start a descent along the mesh edges
COARSE_CANDIDATES = 512
_DESCENT_STARTS = 3


def _windows(dist, centers, radius):
    """Candidate vertices within about ``radius`` of each center vertex (-1 = none).

    Only the samples' distance fields are known, so the ball around a vertex ``v`` is taken
    from the field of its nearest sample ``k``: ``{c : d(k, c) < radius + d(k, v)}`` contains
    the ball (triangle inequality) and is the ball itself when ``v`` is a sample.
    """
    out = [None] * len(centers)
    valid = np.nonzero(centers >= 0)[0]
    if len(valid) == 0:
        return out
    nearest = dist[:, centers[valid]].argmin(0)
    for q, k in zip(valid, nearest):
        out[q] = np.nonzero(dist[k] < radius + dist[k, centers[q]])[0]
    return out


def _window_cost(db, vertices, da_q, w_q):
    rows = db[vertices]
    rows -= da_q
    np.abs(rows, out=rows)
    return rows @ w_q


def _coarse_to_fine(db, da_q, w_q, cand, neighbors, inside):
    """``(vertex, cost)``: the best of ``COARSE_CANDIDATES`` spread over the window, then a
    steepest descent along the one-rings (inside the window) from the best few."""
    coarse = cand[:: -(-len(cand) // COARSE_CANDIDATES)]
    coarse_cost = _window_cost(db, coarse, da_q, w_q)
    best, best_cost = -1, np.inf
    for k in np.argsort(coarse_cost, kind="stable")[:_DESCENT_STARTS]:
        v, c = int(coarse[k]), float(coarse_cost[k])
        while True:
            ring = neighbors.indices[neighbors.indptr[v] : neighbors.indptr[v + 1]]
            ring = ring[inside[ring]]
            if len(ring) == 0:
                break
            ring_cost = _window_cost(db, ring, da_q, w_q)
            j = int(np.argmin(ring_cost))
            if not ring_cost[j] < c:
                break
            v, c = int(ring[j]), float(ring_cost[j])
        if c < best_cost:
            best, best_cost = v, c
    return best, best_cost


def _refine_side(
    query_dist,
    other_dist,
    ref_query_vertices,
    ref_other_rows,
    windows,
    weights,
    scale,
    neighbors=None,
):
    """For each query row q: the vertex v in ``windows[q]`` (other shape) minimising
    ``sum_r w_qr |query_dist[q, ref_query_vertices[r]] - other_dist[ref_other_rows[r], v]|``
    with ``w_qr = weights[r] exp(-(query_dist[q, ref]/scale)^2 / 2)`` (normalised).

    ``neighbors``: the other shape's ``[N_other, N_other]`` CSR edge graph
    (:func:`~unispec_torch.mesh.geodesics.edge_graph`, its rows are the one-rings); with it,
    windows above ``COARSE_TO_FINE_ABOVE`` candidates are searched by :func:`_coarse_to_fine`
    (the cost is
    smooth over the surface; exhaustive search of such windows was 9.3 of the 11.5 s
    refinement on michael, docs/results.md, "Speed")."""
    nq = len(windows)
    out = np.full(nq, -1, dtype=np.int64)
    cost = np.full(nq, np.inf)
    if len(ref_query_vertices) == 0:
        return out, cost
    da = query_dist[:, ref_query_vertices].astype(np.float32)  # [nq, R]
    # [N_other, R]: the rows of a window are contiguous
    db = np.ascontiguousarray(other_dist[ref_other_rows].T, dtype=np.float32)
    w = weights.astype(np.float32) * np.exp(-0.5 * (da / scale) ** 2)  # [nq, R]
    total = w.sum(1)
    inside = None if neighbors is None else np.zeros(len(db), dtype=bool)
    for q in range(nq):
        cand = windows[q]
        if cand is None or len(cand) == 0 or not total[q] > 0:
            continue
        if inside is not None and len(cand) > COARSE_TO_FINE_ABOVE:
            inside[cand] = True
            out[q], best = _coarse_to_fine(db, da[q], w[q], cand, neighbors, inside)
            inside[cand] = False
            cost[q] = best / float(total[q])
            continue
        c = _window_cost(db, cand, da[q], w[q])
        k = int(np.argmin(c))
        out[q] = cand[k]
        cost[q] = float(c[k]) / float(total[q])
    return out, cost


def refine_matches(
    dist_s: np.ndarray,
    dist_t: np.ndarray,
    sample_map: np.ndarray,
    target_samples: np.ndarray,
    *,
    radius_s: float,
    radius_t: float,
    scale: float = 0.15,
    passes: int = 2,
    reliability: np.ndarray | None = None,
    source_samples: np.ndarray | None = None,
    follow: bool = False,
    start: tuple[np.ndarray, np.ndarray] | None = None,
    neighbors: tuple | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move each match to the target vertex that best agrees with the other matches.

    Both directions are refined alternately so that every reference pair has one end on a
    sample (whose distance field is known) and the other on a refined vertex: first each
    matched target sample ``j`` gets the source vertex ``u_j`` near its matched source sample
    minimising ``sum_i w |d_T(j, t_i) - d_S(i, u)|``; then each source sample ``i`` gets the
    target vertex ``v_i`` within ``radius_t`` of its matched sample minimising
    ``sum_j w |d_S(i, u_j) - d_T(j, v)|``. ``w`` favours references within about ``scale``
    (geodesics of distant points change more under a non-isometric deformation).

    With ``follow`` the search windows of each pass are centred on the previous pass's
    vertices instead of the initial samples, so a match can travel ``passes * radius``: the
    errors left by the assignment are spatially coherent (a region slightly slid), and a
    window pinned to the assigned sample cannot undo a slide longer than its radius.

    Args:
        dist_s: float ``[n, N_s]`` source-sample distance fields / source ``d_max``.
        dist_t: float ``[m, N_t]`` target-sample distance fields / target ``d_max``.
        sample_map: int64 ``[n]`` target sample per source sample (-1 unmatched), injective.
        target_samples: int64 ``[m]`` target vertex of each target sample.
        radius_s, radius_t: search radii (units of ``d_max``).
        scale: locality of the reference weights; passes: alternations.
        reliability: optional float ``[n]`` weight of each source sample as a reference.
        source_samples: int64 ``[n]`` source vertex of each source sample (needed by
            ``follow``; default: the nearest vertex of each source field, its zero).
        follow: re-centre the windows on the current vertices every pass.
        start: optional ``(target vertex per source sample [n], source vertex per target
            sample [m])`` (-1: none) where the first pass's windows are centred instead of
            the assigned samples (and ``sample_map``'s pairs), e.g. from
            :func:`unispec_torch.dense.spectral_transfer`.
        neighbors: optional ``(source, target)`` CSR edge graphs
            (:func:`~unispec_torch.mesh.geodesics.edge_graph`; None for a side: exhaustive):
            large windows are then searched coarse to fine instead of exhaustively.

    Returns:
        ``(matches [n] target vertex or -1, cost [n], source_vertex_of_target [m] or -1)``.
    """
    n, m = len(dist_s), len(dist_t)
    sample_map = np.asarray(sample_map, dtype=np.int64)
    if sample_map.shape != (n,):
        raise TensorError(f"sample_map must be [{n}], got {sample_map.shape}")
    if source_samples is None:
        source_samples = np.asarray(dist_s).argmin(1)
    source_samples = np.asarray(source_samples, dtype=np.int64)
    matched = np.nonzero(sample_map >= 0)[0]
    inverse = np.full(m, -1, dtype=np.int64)
    inverse[sample_map[matched]] = matched
    rel = np.ones(n) if reliability is None else np.asarray(reliability, dtype=np.float64)
    if start is None:
        current = np.where(sample_map >= 0, target_samples[np.maximum(sample_map, 0)], -1)
        source_of_target = np.where(inverse >= 0, source_samples[np.maximum(inverse, 0)], -1)
    else:
        current, source_of_target = (np.asarray(x, dtype=np.int64).copy() for x in start)
        if current.shape != (n,) or source_of_target.shape != (m,):
            raise TensorError(
                f"start must be ([{n}], [{m}]) vertex arrays, got "
                f"({current.shape}, {source_of_target.shape})"
            )
        # every target sample is a reference end; its reliability: the source sample
        # nearest to its start vertex
        inverse = np.where(
            source_of_target >= 0, dist_s[:, np.maximum(source_of_target, 0)].argmin(0), -1
        )
    windows_s = _windows(dist_s, source_of_target, radius_s)
    windows_t = _windows(dist_t, current, radius_t)
    rings_s, rings_t = (None, None) if neighbors is None else neighbors
    cost = np.full(n, np.inf)
    passes = max(1, passes)
    for step in range(passes):
        # target sample j -> source vertex; references: (target vertex t_i, source sample i)
        matched = np.nonzero(current >= 0)[0]
        u, _ = _refine_side(
            dist_t, dist_s, current[matched], matched, windows_s, rel[matched], scale, rings_s
        )
        source_of_target = u
        refs = np.nonzero(u >= 0)[0]
        ref_w = np.where(inverse[refs] >= 0, rel[np.maximum(inverse[refs], 0)], 0.0)
        v, cost = _refine_side(dist_s, dist_t, u[refs], refs, windows_t, ref_w, scale, rings_t)
        current = v
        if follow and step < passes - 1:
            windows_s = _windows(dist_s, source_of_target, radius_s)
            windows_t = _windows(dist_t, current, radius_t)
    return current, cost, source_of_target
