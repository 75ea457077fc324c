"""Anchor correspondences: heat-kernel matching (Ovsjanikov et al. 2010) made orientation-aware.

The paper (section 6.2) builds its geodesic field from "anchor correspondences" found by
one-point isometric matching with the heat kernel (OMMG10). Purely intrinsic quantities
(HKS, geodesic distances) cannot tell an intrinsically symmetric shape's left from its
right, and on the TOSCA pairs a plain implementation put 15-50% of the samples on the mirror
side (background notes sections 13 and 13.1). A mirror map reverses the surface
orientation, so this module uses the orientation of sample triples,
``s(a, b, c) = n_c . (g_a(c) x g_b(c))``, which an isometry keeps and a mirror map flips
(:mod:`~unispec_torch.matching.orientation`).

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

import numpy as np
from scipy.optimize import linear_sum_assignment

from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.matching.families import _choose_family, _seed_triples
from unispec_torch.matching.orientation import (
    OrientationFrames,
    _dot,
    _pairs,
    orientation_agreement,
    orientation_disagreement,
    triple_orientation,
)

__all__ = [
    "AnchorResult",
    "geodesic_field_assignment",
    "map_distortion",
    "find_anchors",
]


@dataclass
class AnchorResult:
    """Output of :func:`find_anchors`.

    Attributes:
        source: int64 ``[k]`` anchor sample indices on the source (rows of ``dist_s``).
        target: int64 ``[k]`` the matching target sample indices.
        sample_map: int64 ``[n]``: the map induced by the anchors (target sample per source
            sample: a linear assignment on their geodesic field, or the nearest field with
            ``one_to_one=False``).
        distortion: mean geodesic distortion of ``sample_map`` (in units of ``d_max``).
        orientation: fraction of well-conditioned sample triples whose orientation
            ``sample_map`` keeps (about 0.8-0.9 for a correct map, 0.1-0.2 for a mirror).
        num_candidates: candidate pairs considered; num_triples: triples consistent in
            distances; num_oriented: of those, consistent in orientation; num_scored: of
            those, scored (all unless ``max_triples`` capped them).
        num_proposed: anchors proposed while growing the winning set; num_rejected: of
            those, rejected (distortion or orientation) or pruned.
        messages: what the search decided (e.g. which family won and by how much).
        num_families: families of grown anchor sets (maps that disagree, e.g. a body and its
            turned-round twin); twin_margin: ``1 - d_best / d_second`` of the descriptor
            test between twin families (0 = a coin toss, 1 = clear), NaN when no test ran.
        alternative: the runner-up twin family's anchors (an :class:`AnchorResult`), for a
            second opinion on the final maps when the margin is small; None without twins.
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
    num_families: int = 1
    twin_margin: float = float("nan")
    alternative: AnchorResult | None = None
    num_scored: int = 0

    @property
    def num_anchors(self) -> int:
        return int(len(self.source))


def geodesic_field_assignment(
    dist_s: np.ndarray,
    dist_t: np.ndarray,
    source: np.ndarray,
    target: np.ndarray,
    frames_s: OrientationFrames | None = None,
    frames_t: OrientationFrames | None = None,
    orientation_weight: float = 0.0,
    one_to_one: bool = True,
) -> np.ndarray:
    """Linear assignment of samples on their geodesic field to the anchors.

    ``C_ij = || d_S(i, kappa^S) - d_T(j, kappa^T) ||_2 + w * disagree_ij`` where
    ``disagree_ij`` (used when frames are given and ``w = orientation_weight > 0``) is the
    weighted fraction of anchor pairs ``(a, b)`` whose triple ``(a, b, i)`` has the opposite
    orientation of ``(A, B, j)``: the field alone cannot tell a sample from its mirror twin
    when the anchors lie near the symmetry plane. Returns int64 ``[n]`` target sample per
    source sample (-1 where ``n > m`` leaves a sample out). ``one_to_one=False``: each source
    sample takes its cheapest target sample instead (a many-to-one map: when the parts'
    areas differ, as between a long-legged body and a short-legged one, a bijection of
    evenly spread samples must send body samples onto the longer legs).
    """
    source, target = np.asarray(source), np.asarray(target)
    cost = _field_cost(dist_s[:, source], dist_t[:, target])
    if orientation_weight > 0 and frames_s is not None and len(source) >= 2:
        cost = cost + orientation_weight * orientation_disagreement(
            frames_s, frames_t, source, target
        )
    return _assign_rows(cost, one_to_one)


def _field_cost(field_s: np.ndarray, field_t: np.ndarray) -> np.ndarray:
    """float64 ``[n, m]``: ``|| f_S(i) - f_T(j) ||_2`` of the geodesic fields ``[n, k]`` and
    ``[m, k]`` to the anchors."""
    return np.sqrt(
        np.maximum(
            (field_s**2).sum(1)[:, None] + (field_t**2).sum(1)[None, :] - 2.0 * field_s @ field_t.T,
            0.0,
        )
    )


def _assign_rows(cost: np.ndarray, one_to_one: bool) -> np.ndarray:
    """int64 ``[n]`` target per row of ``cost [n, m]``: a linear assignment (-1 for the rows
    it leaves out when ``n > m``) or, ``one_to_one=False``, each row's cheapest column."""
    if not one_to_one:
        return cost.argmin(1).astype(np.int64)
    rows, cols = linear_sum_assignment(cost)
    out = np.full(len(cost), -1, dtype=np.int64)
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


def _relative_disagreement(dist_s, dist_t, ci, cj, x, y, z) -> np.ndarray:
    """Largest ``|d_S - d_T| / max(d_S, d_T)`` over the three sides of each triple: ``[T]``."""
    worst = np.zeros(len(x))
    for p, q in ((x, y), (y, z), (x, z)):
        a, b = dist_s[ci[p], ci[q]], dist_t[cj[p], cj[q]]
        np.maximum(worst, np.abs(a - b) / np.maximum(np.maximum(a, b), 1e-12), out=worst)
    return worst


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
    one_to_one=True,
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
            dist_s, dist_t, source, target, frames_s, frames_t, orientation_weight, one_to_one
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
    one_to_one: bool = True,
    max_triples: int | None = None,
    extremity_candidates: int = 0,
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
        one_to_one: grown sets induce bijective maps (a linear assignment on the field) or,
            ``False``, many-to-one ones (each sample its nearest field; parts whose areas
            differ between the shapes).
        max_triples: score at most this many consistent triples, those whose largest
            *relative* distance disagreement ``|d_S - d_T| / max(d_S, d_T)`` is smallest
            (a wide ``tolerance`` admits hundreds of thousands); None = all.
        extremity_candidates: the first this many target samples (farthest-point order:
            the extremities) are candidates of every feature as well, whatever their HKS.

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
    if max_triples is not None and not (
        isinstance(max_triples, (int, np.integer)) and max_triples >= 1
    ):
        raise ConfigError(f"max_triples must be None or an int >= 1, got {max_triples!r}")
    if extremity_candidates < 0:
        raise ConfigError(f"extremity_candidates must be >= 0, got {extremity_candidates!r}")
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
    if extremity_candidates > 0:
        # the target's first farthest-point samples are its extremities, as the features
        # are the source's: candidates whatever their HKS (which part proportions change)
        ends = np.arange(min(extremity_candidates, m))
        every = np.stack(np.meshgrid(features, ends), -1).reshape(-1, 2)
        pairs = np.unique(np.concatenate([np.stack([ci, cj], 1), every]), axis=0)
        ci, cj = pairs[:, 0], pairs[:, 1]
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
    num_oriented = len(x)
    if max_triples is not None and len(x) > max_triples:
        keep = np.argsort(_relative_disagreement(dist_s, dist_t, ci, cj, x, y, z))[:max_triples]
        x, y, z = x[keep], y[keep], z[keep]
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
                one_to_one=one_to_one,
            )
            if sample_map is None:
                sample_map = geodesic_field_assignment(
                    dist_s, dist_t, src, dst, *grow_frames, weight, one_to_one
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
    num_families, twin_margin, runner_up = 1, float("nan"), None
    if family_disagreement is not None:
        choice = _choose_family(grown, dist_t, family_disagreement, min_family)
        if choice.message:
            messages.append(choice.message)
        num_families, twin_margin = choice.num_families, choice.twin_margin
        if choice.runner_up is not None:
            runner_up = [g for g, f in zip(grown, choice.runner_up) if f][0]
        grown = [g for g, f in zip(grown, choice.mask) if f]

    def result(best, extra_messages, alternative=None):
        (_, distortion), src, dst, sample_map, proposed, rejected, _ = best
        return AnchorResult(
            source=src.astype(np.int64),
            target=dst.astype(np.int64),
            sample_map=sample_map,
            distortion=distortion,
            orientation=orientation_agreement(frames_s, frames_t, sample_map, dist_s),
            num_candidates=len(ci),
            num_triples=num_triples,
            num_oriented=num_oriented,
            num_scored=len(x),
            num_proposed=proposed,
            num_rejected=rejected,
            messages=extra_messages,
            num_families=num_families,
            twin_margin=twin_margin,
            alternative=alternative,
        )

    alternative = None
    if runner_up is not None:
        alternative = result(runner_up, messages + ["the runner-up twin family"])
    return result(grown[0], messages, alternative)
