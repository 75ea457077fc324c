"""Anchor correspondences: heat-kernel matching (Ovsjanikov et al. 2010) made orientation-aware.

The paper (section 6.2) builds its geodesic field from "anchor correspondences" found by
one-point isometric matching with the heat kernel (OMMG10). Purely intrinsic quantities
(HKS, geodesic distances) cannot tell an intrinsically symmetric shape's left from its
right, and on the TOSCA pairs a plain implementation put 15-50% of the samples on the mirror
side (background notes sections 13 and 13.1). A mirror map reverses the surface
orientation, so this module uses it:

``orientation of a triple (a, b, c)``
    ``s(a, b, c) = n_c . (g_a(c) x g_b(c))`` with ``g_a(c)`` the unit gradient of the
    geodesic distance to sample ``a`` at sample ``c`` and ``n_c`` the unit vertex normal:
    the signed sine of the angle from ``g_a`` to ``g_b`` around the normal. An isometry keeps
    its sign, a mirror map flips it. It needs consistent face winding on each shape
    (:func:`~unispec_torch.mesh.load_mesh` repairs it and reports the repair).

The search (:func:`find_anchors`) works on the samples:

1. candidate pairs ``(i, j)``: the first ``num_features`` source samples (farthest-point
   order puts extremities first) with, for each, the ``num_candidates`` target samples of
   most similar HKS;
2. every triple of candidate pairs whose three geodesic distances agree within
   ``tolerance * d_max`` **and** whose orientation agrees; the mirrored twin of a correct
   triple fails the second test;
3. each surviving triple induces a map (each source sample to the target sample with the
   nearest geodesic field to the three anchors), scored by the geodesic distortion
   ``mean |d_S(x, x') - d_T(T x, T x')|`` on the first ``num_score`` samples (OMMG10's
   criterion);
4. the best ``num_grow`` triples are grown (with a ``family_disagreement`` test, each of the
   best few *families* of triple maps gets ``min_family`` of those places, so that a family
   ranked just behind a dominant one is grown at all): the induced map (a linear
   assignment on the geodesic field of the current anchors) proposes more anchors, taken
   far from the current ones, locally consistent, within ``grow_tolerance * d_max`` of
   every anchor distance and orientation-consistent with the anchor pairs; anchors whose
   distances disagree with the rest are pruned;
5. the grown set whose map has the lowest global distortion wins: the largest set
   consistent in geodesic distances and in orientation. Except for *twins*: a body turned
   round (left/right and front/back swapped) keeps the orientation and the geodesics as
   well as the truth. When the grown sets form several families of maps that are equally
   good on both counts, the caller's ``family_disagreement`` (the matcher: how well the
   map, carried to 2,000 vertices, keeps the diffused mean curvature) decides.

Everything here is numpy on one pair (``[n, n]`` matrices, ``n`` about 200); distances are
normalised by each shape's own ``d_max`` so nothing depends on units, vertex order or file
names.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.optimize import linear_sum_assignment

from unispec_torch.errors import ConfigError, TensorError

__all__ = [
    "OrientationFrames",
    "AnchorResult",
    "distance_gradients",
    "triple_orientation",
    "orientation_agreement",
    "orientation_disagreement",
    "geodesic_field_assignment",
    "map_distortion",
    "find_anchors",
]


@dataclass
class OrientationFrames:
    """Per-sample orientation data of one shape.

    Attributes:
        gradients: float64 ``[n, n, 3]``: ``gradients[c, a]`` is the unit gradient of the
            geodesic distance to sample ``a``, evaluated at sample ``c``.
        normals: float64 ``[n, 3]`` unit vertex normals at the samples.

    :meth:`turned` caches ``n_c x g_a(c)``, so that a triple's orientation
    ``n_c . (g_a x g_b) = (n_c x g_a) . g_b`` is one gather and one dot product.
    """

    gradients: np.ndarray
    normals: np.ndarray
    _turned: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)

    def turned(self) -> np.ndarray:
        """float64 ``[n, n, 3]``: ``turned[c, a] = n_c x g_a(c)`` (computed once)."""
        if self._turned is None:
            self._turned = _cross(self.normals[:, None, :], self.gradients)
        return self._turned


@dataclass
class AnchorResult:
    """Output of :func:`find_anchors`.

    Attributes:
        source: int64 ``[k]`` anchor sample indices on the source (rows of ``dist_s``).
        target: int64 ``[k]`` the matching target sample indices.
        sample_map: int64 ``[n]``: the map induced by the anchors (target sample per source
            sample, a linear assignment on their geodesic field).
        distortion: mean geodesic distortion of ``sample_map`` (in units of ``d_max``).
        orientation: fraction of well-conditioned sample triples whose orientation
            ``sample_map`` keeps (about 0.8-0.9 for a correct map, 0.1-0.2 for a mirror).
        num_candidates: candidate pairs considered; num_triples: triples consistent in
            distances; num_oriented: of those, consistent in orientation.
        num_proposed: anchors proposed while growing the winning set; num_rejected: of
            those, rejected (distortion or orientation) or pruned.
    """

    source: np.ndarray
    target: np.ndarray
    sample_map: np.ndarray
    distortion: float
    orientation: float
    num_candidates: int = 0
    num_triples: int = 0
    num_oriented: int = 0
    num_proposed: int = 0
    num_rejected: int = 0
    messages: list[str] = field(default_factory=list)

    @property
    def num_anchors(self) -> int:
        return int(len(self.source))


def distance_gradients(
    vertices: np.ndarray, faces: np.ndarray, samples: np.ndarray, sample_distances: np.ndarray
) -> OrientationFrames:
    """Unit gradients of each sample's geodesic distance field, at every sample.

    The gradient of a piecewise-linear field on a face is
    ``sum_k f_k (n x e_k) / (2 A)`` (``e_k`` the edge opposite corner ``k``, counter-clockwise);
    the gradient at a vertex is the area-weighted mean over its incident faces.

    Args:
        vertices: float64 ``[N, 3]``; faces: int64 ``[F, 3]`` consistently wound.
        samples: int64 ``[n]`` vertex indices.
        sample_distances: float64 ``[n, N]`` distances from each sample to every vertex.

    Returns:
        :class:`OrientationFrames` (``gradients [n, n, 3]``, ``normals [n, 3]``).

    Example:
        >>> import numpy as np
        >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]); F = np.array([[0, 1, 2]])
        >>> D = np.linalg.norm(V[:, None] - V[None], axis=-1)
        >>> distance_gradients(V, F, np.arange(3), D).gradients.shape
        (3, 3, 3)
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    samples = np.asarray(samples, dtype=np.int64)
    sample_distances = np.asarray(sample_distances, dtype=np.float64)
    n = len(samples)
    if sample_distances.shape != (n, len(vertices)):
        raise TensorError(
            f"sample_distances must be [{n}, {len(vertices)}], got {sample_distances.shape}"
        )
    position = np.full(len(vertices), -1, dtype=np.int64)
    position[samples] = np.arange(n)
    face_idx, corner = np.nonzero(position[faces] >= 0)  # faces incident to a sample
    fv = faces[face_idx]
    p0, p1, p2 = (vertices[fv[:, k]] for k in range(3))
    cross = np.cross(p1 - p0, p2 - p0)
    double_area = np.linalg.norm(cross, axis=1)
    safe = np.maximum(double_area, 1e-300)
    unit_normal = cross / safe[:, None]
    # gradient of the hat function of corner k: (n x e_k) / (2A)
    opposite = (p2 - p1, p0 - p2, p1 - p0)
    hat = np.stack([np.cross(unit_normal, e) / safe[:, None] for e in opposite], 1)  # [E,3,3]
    values = sample_distances[:, fv]  # [n(a), E, 3]
    face_grad = np.einsum("aek,ekd->aed", values, hat)  # [n(a), E, 3]
    rows = position[fv[np.arange(len(fv)), corner]]  # the sample each incidence belongs to
    grad = np.zeros((n, n, 3))  # [c, a, 3]
    np.add.at(
        grad, rows, double_area[None, :, None].transpose(1, 0, 2) * face_grad.transpose(1, 0, 2)
    )
    normals = np.zeros((n, 3))
    np.add.at(normals, rows, cross)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    grad /= np.maximum(np.linalg.norm(grad, axis=2, keepdims=True), 1e-300)
    return OrientationFrames(gradients=grad, normals=normals)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (``np.cross`` costs more than the product on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


@lru_cache(maxsize=64)
def _pairs(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``a < b`` of ``k`` items (``np.triu_indices(k, 1)``, cached: called often)."""
    return np.triu_indices(k, 1)


def triple_orientation(frames: OrientationFrames, a, b, c) -> np.ndarray:
    """Signed sine ``n_c . (g_a(c) x g_b(c))`` for index arrays ``a, b, c`` (same length).

    Positive and negative mean the two orientations; values near 0 are ill-conditioned
    (``c`` near the geodesic through ``a`` and ``b``).
    """
    a, b, c = (np.asarray(x, dtype=np.int64) for x in (a, b, c))
    return _dot(frames.turned()[c, a], frames.gradients[c, b])


def orientation_agreement(
    frames_s: OrientationFrames,
    frames_t: OrientationFrames,
    sample_map: np.ndarray,
    dist_s: np.ndarray,
    *,
    num_triples: int = 3000,
    min_sine: float = 0.3,
    min_distance: float = 0.05,
    seed: int = 0,
) -> float:
    """Fraction of random well-conditioned sample triples whose orientation a map keeps.

    Args:
        frames_s, frames_t: :func:`distance_gradients` of both shapes.
        sample_map: int64 ``[n]`` target sample per source sample (-1 = unmatched, skipped).
        dist_s: ``[n, n]`` source sample distances normalised by ``d_max`` (triples with the
            corner closer than ``min_distance`` to ``a`` or ``b`` are skipped: noisy gradients).

    Returns:
        Agreement in ``[0, 1]`` (nan when no triple qualifies).
    """
    sample_map = np.asarray(sample_map, dtype=np.int64)
    valid = np.nonzero(sample_map >= 0)[0]
    if len(valid) < 3:
        return float("nan")
    rng = np.random.default_rng(seed)
    tri = valid[rng.integers(0, len(valid), size=(num_triples, 3))]
    a, b, c = tri.T
    keep = (a != b) & (b != c) & (a != c)
    keep &= (dist_s[a, c] > min_distance) & (dist_s[b, c] > min_distance)
    a, b, c = a[keep], b[keep], c[keep]
    s1 = triple_orientation(frames_s, a, b, c)
    s2 = triple_orientation(frames_t, sample_map[a], sample_map[b], sample_map[c])
    good = (np.abs(s1) > min_sine) & (np.abs(s2) > min_sine)
    if not good.any():
        return float("nan")
    return float(np.mean(np.sign(s1[good]) == np.sign(s2[good])))


def orientation_disagreement(frames_s, frames_t, source, target) -> np.ndarray:
    """``[n, m]`` weighted fraction of anchor pairs whose orientation at ``i`` and ``j`` differs.

    For anchor pairs ``(a, b)``: ``s_S(a, b, i)`` and ``s_T(A, B, j)`` from
    :func:`triple_orientation`; ``disagree = sum_p |s_S| |s_T| [sign differs] /
    sum_p |s_S| |s_T| = (|s_S|.|s_T| - s_S.s_T) / (2 |s_S|.|s_T|)``. It separates a sample
    from its mirror twin, which has the same geodesic field to midline anchors.
    """
    source, target = np.asarray(source, dtype=np.int64), np.asarray(target, dtype=np.int64)
    pa, pb = _pairs(len(source))

    def signed(frames, anchors):  # [n, P]
        return _dot(frames.turned()[:, anchors[pa]], frames.gradients[:, anchors[pb]])

    ss, st = signed(frames_s, source), signed(frames_t, target)
    total = np.abs(ss) @ np.abs(st).T
    return (total - ss @ st.T) / (2.0 * np.maximum(total, 1e-12))


def geodesic_field_assignment(
    dist_s: np.ndarray,
    dist_t: np.ndarray,
    source: np.ndarray,
    target: np.ndarray,
    frames_s: OrientationFrames | None = None,
    frames_t: OrientationFrames | None = None,
    orientation_weight: float = 0.0,
) -> np.ndarray:
    """Linear assignment of samples on their geodesic field to the anchors.

    ``C_ij = || d_S(i, kappa^S) - d_T(j, kappa^T) ||_2 + w * disagree_ij`` where
    ``disagree_ij`` (used when frames are given and ``w = orientation_weight > 0``) is the
    weighted fraction of anchor pairs ``(a, b)`` whose triple ``(a, b, i)`` has the opposite
    orientation of ``(A, B, j)``: the field alone cannot tell a sample from its mirror twin
    when the anchors lie near the symmetry plane. Returns int64 ``[n]`` target sample per
    source sample (-1 where ``n > m`` leaves a sample out).
    """
    source, target = np.asarray(source), np.asarray(target)
    fs = dist_s[:, source]
    ft = dist_t[:, target]
    cost = np.sqrt(
        np.maximum((fs**2).sum(1)[:, None] + (ft**2).sum(1)[None, :] - 2.0 * fs @ ft.T, 0.0)
    )
    if orientation_weight > 0 and frames_s is not None and len(source) >= 2:
        cost = cost + orientation_weight * orientation_disagreement(
            frames_s, frames_t, source, target
        )
    rows, cols = linear_sum_assignment(cost)
    out = np.full(len(dist_s), -1, dtype=np.int64)
    out[rows] = cols
    return out


def map_distortion(dist_s: np.ndarray, dist_t: np.ndarray, sample_map: np.ndarray) -> float:
    """``mean_{x, x'} |d_S(x, x') - d_T(T x, T x')|`` over the matched samples."""
    ok = np.nonzero(sample_map >= 0)[0]
    mapped = sample_map[ok]
    return float(np.abs(dist_s[np.ix_(ok, ok)] - dist_t[np.ix_(mapped, mapped)]).mean())


def _local_consistency(dist_s, dist_t, sample_map) -> np.ndarray:
    """Per source sample: median |d_S(i, x) - d_T(T i, T x)| over the other samples."""
    ok = sample_map >= 0
    mapped = np.where(ok, sample_map, 0)
    cols = np.nonzero(ok)[0]
    diff = np.abs(dist_s[:, cols] - dist_t[np.ix_(mapped, mapped[cols])])
    out = np.median(diff, 1)
    out[~ok] = np.inf
    return out


def _candidate_triples(dist_s, dist_t, frames_s, frames_t, ci, cj, tolerance):
    consistent = np.abs(dist_s[np.ix_(ci, ci)] - dist_t[np.ix_(cj, cj)]) < tolerance
    consistent &= (ci[:, None] != ci[None, :]) & (cj[:, None] != cj[None, :])
    upper = np.triu(consistent, 1)
    x, y, z = np.nonzero(upper[:, :, None] & upper[None, :, :] & upper[:, None, :])
    num_triples = len(x)
    if frames_s is None:
        return x, y, z, num_triples
    a, b, c = ci[x], ci[y], ci[z]
    A, B, C = cj[x], cj[y], cj[z]
    total = agree = best = 0.0
    # orientation at each corner of the triple, weighted by how well-conditioned it is
    for (p, q, r), (P, Q, R) in (
        ((b, c, a), (B, C, A)),
        ((c, a, b), (C, A, B)),
        ((a, b, c), (A, B, C)),
    ):
        s1 = triple_orientation(frames_s, p, q, r)
        s2 = triple_orientation(frames_t, P, Q, R)
        w = np.abs(s1) * np.abs(s2)
        total = total + w
        agree = agree + w * (np.sign(s1) == np.sign(s2))
        best = np.maximum(best, w)
    oriented = (agree > 0.5 * total) & (best > 0.1)
    return x[oriented], y[oriented], z[oriented], num_triples


def _score_triples(dist_s, dist_t, ci, cj, x, y, z, num_score, chunk=32):
    """Distortion of each triple's induced map (nearest 3-anchor field) on ``num_score`` samples.

    Returns ``(scores [T], maps [T, s])``: the maps are the target samples of the first
    ``s = num_score`` source samples. The row term ``|f_S|^2`` of the squared field distance
    is left out: it does not move the argmin. Chunks of 32 triples keep the ``[chunk, s, m]``
    blocks in cache.
    """
    sub = np.arange(min(num_score, len(dist_s)))
    d_sub = dist_s[np.ix_(sub, sub)]
    field_s = np.ascontiguousarray(dist_s[np.ix_(sub, ci)].T)  # [P, s]
    field_t = np.ascontiguousarray(dist_t[:, cj].T)  # [P, m]
    m = len(dist_t)
    flat_t = dist_t.reshape(-1)
    scores = np.empty(len(x))
    maps = np.empty((len(x), len(sub)), dtype=np.int64)
    for start in range(0, len(x), chunk):
        sl = slice(start, start + chunk)
        fs = np.stack([field_s[v[sl]] for v in (x, y, z)], -1)  # [c, s, 3]
        ft = np.stack([field_t[v[sl]] for v in (x, y, z)], 1)  # [c, 3, m]
        d2 = fs @ ft
        d2 *= -2.0
        d2 += (ft**2).sum(1)[:, None, :]
        mapped = d2.argmin(2)  # [c, s]
        maps[sl] = mapped
        diff = flat_t[mapped[:, :, None] * m + mapped[:, None, :]]
        diff -= d_sub[None]
        np.abs(diff, out=diff)
        scores[sl] = diff.mean((1, 2))
    return scores, maps


def _family_labels(maps, dist_t, same):
    """Leader clustering of sample maps: ``label[k]`` is the first earlier map whose images
    lie within ``same * d_max`` of map ``k``'s (median over the samples), else a new label."""
    leaders, label = [], []
    for k, mapped in enumerate(maps):
        for c, lead in enumerate(leaders):
            if np.median(dist_t[mapped, maps[lead]]) < same:
                label.append(c)
                break
        else:
            leaders.append(k)
            label.append(len(leaders) - 1)
    return np.array(label, dtype=np.int64)


def _seed_triples(scores, maps, dist_t, num_grow, per_family, max_families=3, ratio=1.25, same=0.1):
    """Indices of the triples to grow: the best ``num_grow`` by score, except that each of the
    ``max_families`` best families of triple maps (scoring within ``ratio`` of the best) gets
    at least ``per_family`` of the places.

    On the remeshed michael the 24 best triples all belong to the turned-round family; the
    right family starts at rank 24 with a score only 8% worse. Without a reserved place it
    is never grown, and no later test can choose it.
    """
    order = np.argsort(scores, kind="stable")
    if len(order) == 0:
        return order
    pool = order[: 8 * num_grow]
    pool = pool[scores[pool] <= ratio * scores[order[0]]]
    label = _family_labels(maps[pool], dist_t, same)
    reserved = []
    for c in range(min(int(label.max()) + 1, max_families)):
        reserved += list(pool[label == c][:per_family])
    chosen = list(dict.fromkeys(reserved))[:num_grow]
    for o in order:
        if len(chosen) >= num_grow:
            break
        if o not in chosen:
            chosen.append(o)
    chosen = np.array(chosen, dtype=np.int64)
    return chosen[np.argsort(scores[chosen], kind="stable")]


def _orientation_ok(frames_s, frames_t, src, dst, i, j, min_agreement=0.8) -> bool:
    """Does the pair (i, j) keep the orientation of the triples it forms with anchor pairs?

    Weighted agreement (``|s_S| |s_T|``) over the triples ``(a, b, i)`` and ``(a, i, b)`` of
    every anchor pair ``(a, b)``, against ``(A, B, j)`` and ``(A, j, B)``.
    """
    pa, pb = _pairs(len(src))

    def signs(frames, anchors, k):
        g, turned = frames.gradients, frames.turned()
        a, b = anchors[pa], anchors[pb]
        return np.concatenate([_dot(turned[k, a], g[k, b]), _dot(turned[b, a], g[b, k])])

    s1, s2 = signs(frames_s, src, i), signs(frames_t, dst, j)
    w = np.abs(s1) * np.abs(s2)
    total = w.sum()
    return total > 0 and np.sum(w * (np.sign(s1) == np.sign(s2))) >= min_agreement * total


def _grow(
    dist_s,
    dist_t,
    frames_s,
    frames_t,
    source,
    target,
    *,
    max_anchors,
    grow_tolerance,
    separation,
    iterations=3,
    twins=0,
    orientation_weight=0.0,
):
    """Grow one seed set; returns ``(source, target, proposed, rejected, sample_map)``.

    ``sample_map`` is the induced map of the returned set (None when pruning changed it).
    """
    source, target = list(source), list(target)
    is_target = np.zeros(len(dist_t), dtype=bool)
    is_target[target] = True
    proposed = rejected = 0
    sample_map = None
    for _ in range(iterations):
        sample_map = geodesic_field_assignment(
            dist_s, dist_t, source, target, frames_s, frames_t, orientation_weight
        )
        if len(source) >= max_anchors:
            break  # nothing can be added: further iterations would repeat this map
        consistency = _local_consistency(dist_s, dist_t, sample_map)
        threshold = np.quantile(consistency[np.isfinite(consistency)], 0.5)
        mapped_free = sample_map >= 0
        mapped_free[mapped_free] = ~is_target[sample_map[mapped_free]]
        candidate = (consistency <= threshold) & mapped_free
        spread = dist_s[:, source].min(1)  # distance to the nearest anchor
        added = 0
        while len(source) < max_anchors:
            ok = candidate & (spread > separation)
            if not ok.any():
                break
            i = int(np.argmax(np.where(ok, spread, -1.0)))  # farthest from the current anchors
            candidate[i] = False
            proposed += 1
            # the induced map's choice first, then (twins > 0) the next-nearest in geodesic
            # field: on a symmetric part the mirror twin has the same field but the opposite
            # orientation
            field = np.abs(dist_t[:, target] - dist_s[i, source][None, :]).max(1)
            field[target] = np.inf
            order = [int(sample_map[i])]
            if twins > 0:
                order += [int(j) for j in np.argsort(field)[:twins]]
            accepted = False
            for j in dict.fromkeys(order):
                if is_target[j] or field[j] > grow_tolerance:
                    continue
                if frames_s is None or _orientation_ok(
                    frames_s, frames_t, np.array(source), np.array(target), i, j
                ):
                    source.append(i)
                    target.append(j)
                    is_target[j] = True
                    candidate[sample_map == j] = False
                    np.minimum(spread, dist_s[:, i], out=spread)
                    accepted = True
                    added += 1
                    break
            if not accepted:
                rejected += 1
        if added == 0:
            break  # same anchors: every further iteration would reject the same proposals
        sample_map = None
    source, target = np.array(source), np.array(target)
    # prune anchors whose distances to the others disagree most
    while len(source) > 3:
        err = np.abs(dist_s[np.ix_(source, source)] - dist_t[np.ix_(target, target)]).mean(1)
        worst = int(np.argmax(err))
        if err[worst] < grow_tolerance / 2:
            break
        source, target = np.delete(source, worst), np.delete(target, worst)
        rejected += 1
        sample_map = None
    return source, target, proposed, rejected, sample_map


def _choose_family(
    grown, dist_t, disagreement, min_family, same=0.1, orientation_margin=0.15, distortion_ratio=1.5
):
    """Group grown sets whose maps agree; among equally good families, keep the one whose
    map best keeps a descriptor.

    ``grown``: sorted ``((mirrored, distortion), src, dst, sample_map, proposed, rejected,
    orientation agreement)`` tuples. Two sets are one family when the median target distance
    between their images is below ``same * d_max``; each family is judged by its
    lowest-distortion set. A turned-round near-isometry (left/right and front/back swapped)
    keeps the orientation and the geodesics as well as the truth, and on michael even has
    the *lower* distortion, so neither can decide between such *twins*; the descriptor can
    (``disagreement(sample_map)``, lower is better). Twins are the oriented families within
    ``orientation_margin`` of the best orientation agreement and ``distortion_ratio`` of
    the lowest distortion. A family clearly worse on either is not a twin but a worse map
    (camel 01->08: agreement 0.62 against 0.90), and ranks after them by distortion, as do
    families of fewer than ``min_family`` sets; mirrored families come last. Returns a
    boolean mask over ``grown`` and a message when more than one family competed.
    """
    label = _family_labels([g[3] for g in grown], dist_t, same)
    if label.max() == 0:
        return label == 0, ""
    sizes = np.bincount(label)
    small = sizes < min(min_family, sizes.max())
    first = [int(np.nonzero(label == k)[0][0]) for k in range(len(sizes))]
    mirrored = [
        bool(np.mean([grown[i][0][0] for i in np.nonzero(label == k)[0]]) > 0.5)
        for k in range(len(sizes))
    ]
    oriented = [k for k in range(len(sizes)) if not mirrored[k]]
    twins = set()
    if oriented:
        agreement = {k: grown[first[k]][6] for k in oriented}
        known = [a for a in agreement.values() if np.isfinite(a)]
        best_agreement = max(known) if known else np.nan
        best_distortion = min(grown[first[k]][0][1] for k in oriented)
        twins = {
            k
            for k in oriented
            if not small[k]
            and grown[first[k]][0][1] <= distortion_ratio * best_distortion
            and not agreement[k] < best_agreement - orientation_margin  # nan: no orientation
        }
    if len(twins) < 2:
        twins = set()  # nothing for the descriptor to decide: the lowest distortion wins
    ranking = []
    for k in range(len(sizes)):
        distortion = grown[first[k]][0][1]
        score = float(disagreement(grown[first[k]][3])) if k in twins else np.inf
        ranking.append(((mirrored[k], k not in twins, bool(small[k]), score, distortion), k))
    ranking.sort()
    chosen = ranking[0][1]
    summary = ", ".join(
        f"{sizes[k]} sets, distortion {key[4]:.4f}"
        + (f", descriptor {key[3]:.3f}" if k in twins else "")
        for key, k in ranking
    )
    return label == chosen, f"{len(sizes)} anchor families ({summary})"


def find_anchors(
    dist_s: np.ndarray,
    dist_t: np.ndarray,
    hks_s: np.ndarray,
    hks_t: np.ndarray,
    frames_s: OrientationFrames,
    frames_t: OrientationFrames,
    *,
    num_features: int = 12,
    num_candidates: int = 6,
    tolerance: float = 0.08,
    max_anchors: int = 16,
    num_score: int = 64,
    num_grow: int = 8,
    separation: float = 0.1,
    grow_tolerance: float = 0.05,
    use_orientation: bool = True,
    orientation_weight: float = 0.0,
    family_disagreement=None,
    min_family: int = 3,
) -> AnchorResult:
    """Orientation-consistent anchor correspondences between two sample sets.

    Args:
        dist_s: float ``[n, n]`` source sample geodesic distances divided by its ``d_max``
            (samples in farthest-point order: the first ones are used as features).
        dist_t: float ``[m, m]`` the same on the target.
        hks_s: ``[n, T]``; hks_t: ``[m, T]`` signatures on a common scale (e.g. scaled log
            HKS, block-normalised over both shapes).
        frames_s, frames_t: :func:`distance_gradients` of both shapes.
        num_features: source samples tried as the first anchors.
        num_candidates: target candidates per feature (nearest in HKS).
        tolerance: distance agreement of a candidate triple (units of ``d_max``).
        max_anchors: anchors to grow to.
        num_score: samples used to score the induced map of each triple.
        num_grow: best triples grown to full anchor sets.
        separation: minimum distance of a new anchor to the existing ones.
        grow_tolerance: maximum distance disagreement of a new anchor with every anchor.
        use_orientation: ``False`` drops every orientation test (the intrinsic-only
            baseline, for ablations).
        orientation_weight: weight of the orientation term in the anchors' induced maps
            (:func:`geodesic_field_assignment`, units of ``d_max``; 0 = geodesic field only).
        family_disagreement: optional callable ``(sample_map [n] int64) -> float``, lower =
            better (e.g. :func:`unispec_torch.dense.descriptor_disagreement` of an extrinsic
            descriptor); given, the best families of triples each get ``min_family`` of the
            ``num_grow`` growth seeds, the grown sets are grouped into families of agreeing
            maps and the family whose best map scores lowest wins (then the lowest
            distortion within it).
        min_family: growth seeds reserved per family, and the smallest group of grown sets
            that may compete as a family.

    Returns:
        :class:`AnchorResult`.

    Raises:
        TensorError: inconsistent shapes. ConfigError: bad counts.

    Example:
        >>> import numpy as np
        >>> rng = np.random.default_rng(0); P = rng.normal(size=(40, 3))
        >>> P[:, 0] *= 3; P[:, 1] *= 2  # an asymmetric point cloud, matched to itself
        >>> D = np.linalg.norm(P[:, None] - P[None], axis=-1); D /= D.max()
        >>> G = np.zeros((40, 40, 3)); G[..., 0] = 1.0
        >>> fr = OrientationFrames(G, np.tile([0., 0, 1], (40, 1)))
        >>> h = np.sort(D, 1)[:, 1:6]
        >>> res = find_anchors(D, D, h, h, fr, fr, use_orientation=False)
        >>> bool((res.source == res.target).all())
        True
    """
    dist_s = np.asarray(dist_s, dtype=np.float64)
    dist_t = np.asarray(dist_t, dtype=np.float64)
    n, m = len(dist_s), len(dist_t)
    if dist_s.shape != (n, n) or dist_t.shape != (m, m):
        raise TensorError(f"dist_s / dist_t must be square, got {dist_s.shape}, {dist_t.shape}")
    if hks_s.shape[0] != n or hks_t.shape[0] != m or hks_s.shape[1] != hks_t.shape[1]:
        raise TensorError(
            f"hks_s [{n}, T] / hks_t [{m}, T] expected, got {hks_s.shape}, {hks_t.shape}"
        )
    if min(n, m) < 3:
        raise ConfigError(f"anchors need at least 3 samples per shape, got {n} and {m}")
    if num_features < 3 or num_candidates < 1 or max_anchors < 3:
        raise ConfigError(
            f"num_features >= 3, num_candidates >= 1, max_anchors >= 3 required, got "
            f"{num_features}, {num_candidates}, {max_anchors}"
        )
    features = np.arange(min(num_features, n))
    hks_dist = ((hks_s[features, None, :] - hks_t[None, :, :]) ** 2).sum(-1)
    near = np.argsort(hks_dist, 1)[:, : min(num_candidates, m)]
    ci = np.repeat(features, near.shape[1])
    cj = near.reshape(-1)
    x, y, z, num_triples = _candidate_triples(
        dist_s, dist_t, frames_s if use_orientation else None, frames_t, ci, cj, tolerance
    )
    messages = []
    if len(x) == 0:
        # nothing consistent: fall back to the single best HKS pairs (reported)
        messages.append("no consistent anchor triple; using HKS nearest neighbours")
        source = features[:3]
        target = near[:3, 0]
        sample_map = geodesic_field_assignment(dist_s, dist_t, source, target)
        return AnchorResult(
            source,
            target,
            sample_map,
            map_distortion(dist_s, dist_t, sample_map),
            orientation_agreement(frames_s, frames_t, sample_map, dist_s),
            len(ci),
            num_triples,
            0,
            0,
            0,
            messages,
        )
    scores, triple_maps = _score_triples(dist_s, dist_t, ci, cj, x, y, z, num_score)
    if family_disagreement is None:
        seeds = np.argsort(scores)[:num_grow]
    else:
        seeds = _seed_triples(scores, triple_maps, dist_t, num_grow, min_family)
    grow_frames = (frames_s, frames_t) if use_orientation else (None, None)

    def grow_all(weight):
        grown = []
        for o in seeds:
            seed_s = ci[[x[o], y[o], z[o]]]
            seed_t = cj[[x[o], y[o], z[o]]]
            src, dst, proposed, rejected, sample_map = _grow(
                dist_s,
                dist_t,
                *grow_frames,
                seed_s,
                seed_t,
                max_anchors=max_anchors,
                grow_tolerance=grow_tolerance,
                separation=separation,
                orientation_weight=weight,
            )
            if sample_map is None:
                sample_map = geodesic_field_assignment(
                    dist_s, dist_t, src, dst, *grow_frames, weight
                )
            distortion = map_distortion(dist_s, dist_t, sample_map)
            # a grown set that reverses most triples is a mirror map: rank it after every other
            agreement = (
                orientation_agreement(frames_s, frames_t, sample_map, dist_s, num_triples=1000)
                if use_orientation
                else float("nan")
            )
            mirrored = bool(agreement < 0.5)  # False for nan
            grown.append(
                ((mirrored, distortion), src, dst, sample_map, proposed, rejected, agreement)
            )
        return sorted(grown, key=lambda g: g[0])

    # the orientation term keeps the induced maps of near-midline seeds on the right side
    # (without it camel 01->05 grew only mirrored sets, michael only left/right-mixed ones)
    grown = grow_all(orientation_weight if use_orientation else 0.0)
    if family_disagreement is not None:
        family, message = _choose_family(grown, dist_t, family_disagreement, min_family)
        if message:
            messages.append(message)
        grown = [g for g, f in zip(grown, family) if f]
    (_, distortion), src, dst, sample_map, proposed, rejected, _ = grown[0]
    return AnchorResult(
        source=src.astype(np.int64),
        target=dst.astype(np.int64),
        sample_map=sample_map,
        distortion=distortion,
        orientation=orientation_agreement(frames_s, frames_t, sample_map, dist_s),
        num_candidates=len(ci),
        num_triples=num_triples,
        num_oriented=len(x),
        num_proposed=proposed,
        num_rejected=rejected,
        messages=messages,
    )
