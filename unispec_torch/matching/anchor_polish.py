"""Anchor polish: a local search over the grown anchors' targets, after the family choice.

The anchor search (:func:`~unispec_torch.matching.anchors.find_anchors`) grows its sets from
extremities, where the geodesic gradients towards every distant anchor are nearly parallel:
a paw's side is told only by triples whose corner lies near the leg's root, and anchors are
rarely there. So a grown set can put one leg (or a pair of legs) on the wrong side at
little cost in distortion (lateral distances differ by about the body's width), and the
layers and the refinement keep that map (TOSCA_r cat5 -> cat9: 7 of 12 anchors on the
wrong side, all four legs swapped in the final map, docs/results.md).

:func:`polish_anchors` scores a set by the map it induces (the geodesic-field assignment of
every sample, :func:`~unispec_torch.matching.anchors.geodesic_field_assignment`), which has
samples everywhere, near the leg roots too:

``score = orientation agreement of the induced map - distortion_weight * its distortion``

(:func:`~unispec_torch.matching.orientation.orientation_agreement`,
:func:`~unispec_torch.matching.anchors.map_distortion`, units of ``d_max``), and moves, one
at a time, the target of one anchor to another target sample of nearly the same geodesic
field to the other anchors (its twin across a symmetry plane is one of them), or exchanges
the targets of two anchors (a pair of legs swapped together), taking the best move while it
gains more than ``min_gain``.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from unispec_torch._checks import _is_real, check_nonnegative_int, check_positive_int
from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.matching.anchors import (
    AnchorResult,
    _assign_rows,
    _field_cost,
    map_distortion,
)
from unispec_torch.matching.orientation import (
    OrientationFrames,
    _conditioned_triples,
    _pair_signs,
    _pairs,
    _sign_disagreement,
    orientation_agreement,
    triple_orientation,
)

__all__ = ["polish_anchors"]

# largest target triple table kept in memory (entries; float64): 250 samples per shape
TABLE_ENTRIES = 250**3


class _InducedMaps:
    """The maps a fixed set of source anchors induces for candidate target anchors, and
    their scores.

    Keeps what does not depend on the targets: the source field, the source side of the
    orientation term (:func:`~unispec_torch.matching.orientation.orientation_disagreement`)
    and the source triples of the orientation agreement (conditioned as
    :func:`~unispec_torch.matching.orientation.orientation_agreement` conditions them, but
    drawn once from all samples: the reported agreement is the latter's).
    """

    def __init__(
        self, dist_s, dist_t, frames_s, frames_t, source, orientation_weight, one_to_one,
        num_triples=3000, min_sine=0.3, min_distance=0.05,
    ):
        self.dist_s, self.dist_t = dist_s, dist_t
        self.frames_t = frames_t
        m = len(dist_t)
        # signed sines of every target triple, [c, a, b] = n_c . (g_a(c) x g_b(c)), while the
        # table stays small (200 samples: 64 MB); above that, gathered per call
        self.signed_table_t = (
            np.einsum("cad,cbd->cab", frames_t.turned(), frames_t.gradients, optimize=True)
            if m**3 <= TABLE_ENTRIES
            else None
        )
        self.weight, self.one_to_one, self.min_sine = orientation_weight, one_to_one, min_sine
        self.source = source
        self.field_s = dist_s[:, source]  # [n, k]
        self.pa, self.pb = _pairs(len(source))
        self.signed_s = _pair_signs(frames_s, source)  # [n, P]
        n = len(dist_s)
        drawn = np.random.default_rng(0).integers(0, n, size=(3, num_triples))
        a, b, c, s1 = _conditioned_triples(frames_s, dist_s, *drawn, min_sine, min_distance)
        self.triples, self.sign_s = (a, b, c), np.sign(s1)

    def induced(self, target: np.ndarray) -> np.ndarray:
        """int64 ``[n]``: :func:`geodesic_field_assignment` of the anchors ``target``."""
        cost = _field_cost(self.field_s, self.dist_t[:, target])
        if self.weight > 0 and len(target) >= 2:
            if self.signed_table_t is not None:
                signed_t = self.signed_table_t[:, target[self.pa], target[self.pb]]
            else:
                signed_t = _pair_signs(self.frames_t, target)
            cost += _sign_disagreement(self.signed_s, signed_t, self.weight)
        return _assign_rows(cost, self.one_to_one)

    def score(self, sample_map: np.ndarray, target: np.ndarray, distortion_weight: float):
        """``(score, distortion, orientation)`` of an induced map with each source anchor
        sent to its own target: a wrong anchor must show even where the other anchors pin
        the rest of the map."""
        sample_map = sample_map.copy()
        sample_map[self.source] = target
        distortion = map_distortion(self.dist_s, self.dist_t, sample_map)
        a, b, c = (sample_map[x] for x in self.triples)
        valid = (a >= 0) & (b >= 0) & (c >= 0)
        a, b, c = a[valid], b[valid], c[valid]
        if self.signed_table_t is not None:
            s2 = self.signed_table_t[c, a, b]
        else:
            s2 = triple_orientation(self.frames_t, a, b, c)
        good = np.abs(s2) > self.min_sine
        orientation = (
            float(np.mean(np.sign(s2[good]) == self.sign_s[valid][good])) if good.any() else 0.0
        )
        return orientation - distortion_weight * distortion, distortion, orientation


def _moves(dist_s, dist_t, source, target, candidates):
    """Candidate target sets: one anchor moved to one of the ``candidates`` free target
    samples of nearest geodesic field to the other anchors, or two anchors' targets
    exchanged (a pair of legs swapped together)."""
    k = len(source)
    for i in range(k):
        others = np.delete(np.arange(k), i)
        field = np.abs(dist_t[:, target[others]] - dist_s[source[i], source[others]][None]).max(1)
        field[target] = np.inf
        for j in np.argsort(field)[:candidates]:
            if not np.isfinite(field[j]):  # fewer free target samples than candidates
                break
            moved = target.copy()
            moved[i] = j
            yield moved
    for i in range(k):
        for j in range(i + 1, k):
            moved = target.copy()
            moved[i], moved[j] = target[j], target[i]
            yield moved


def polish_anchors(
    dist_s: np.ndarray,
    dist_t: np.ndarray,
    frames_s: OrientationFrames,
    frames_t: OrientationFrames,
    anchors: AnchorResult,
    *,
    orientation_weight: float = 0.0,
    distortion_weight: float = 5.0,
    candidates: int = 6,
    min_gain: float = 0.01,
    max_rounds: int = 8,
    one_to_one: bool = True,
    threads: int = 1,
) -> AnchorResult:
    """Move anchor targets while the induced map's orientation and distortion improve.

    Args:
        dist_s: float64 ``[n, n]`` source sample distances / ``d_max``; dist_t: ``[m, m]``.
        frames_s, frames_t: the samples' :class:`~unispec_torch.matching.orientation.
            OrientationFrames`.
        anchors: an :class:`~unispec_torch.matching.anchors.AnchorResult` (sample indices);
            its source anchors stay, their targets move.
        orientation_weight: the orientation term of the induced maps (as in
            :func:`~unispec_torch.matching.anchors.find_anchors`).
        distortion_weight: price of one ``d_max`` of mean distortion in orientation agreement.
        candidates: replacement targets tried per anchor; min_gain: smallest score gain
            that moves an anchor; max_rounds: moves at most.
        one_to_one: bijective induced maps (a linear assignment) or nearest field.
        threads: Python threads that score a round's moves at once (the linear assignments
            and the products release the GIL: 0.5 -> 0.3 s per round of 216 moves on two,
            docs/results.md, "Speed"); the same result for any count.

    Returns:
        The same ``anchors`` when no move gains, else a copy with the moved targets, their
        induced ``sample_map``, ``distortion``, ``orientation`` and a message.

    Raises:
        TensorError: distances, frames or anchor indices of the wrong shapes or range.
        ConfigError: a negative or non-finite weight or gain, bad counts.

    Example:
        >>> import numpy as np
        >>> from unispec_torch.matching.anchors import find_anchors
        >>> rng = np.random.default_rng(0); P = rng.normal(size=(40, 3)) * [3, 2, 1]
        >>> D = np.linalg.norm(P[:, None] - P[None], axis=-1); D /= D.max()
        >>> G = np.zeros((40, 40, 3)); G[..., 0] = 1.0
        >>> fr = OrientationFrames(G, np.tile([0., 0, 1], (40, 1)))
        >>> h = np.sort(D, 1)[:, 1:6]
        >>> res = find_anchors(D, D, h, h, fr, fr, use_orientation=False)
        >>> polish_anchors(D, D, fr, fr, res).num_anchors == res.num_anchors
        True
    """
    dist_s, dist_t = np.asarray(dist_s, dtype=np.float64), np.asarray(dist_t, dtype=np.float64)
    n, m = len(dist_s), len(dist_t)
    if dist_s.shape != (n, n) or dist_t.shape != (m, m):
        raise TensorError(f"dist_s / dist_t must be square, got {dist_s.shape}, {dist_t.shape}")
    for name, frames, size in (("frames_s", frames_s, n), ("frames_t", frames_t, m)):
        if frames.gradients.shape != (size, size, 3) or frames.normals.shape != (size, 3):
            raise TensorError(
                f"{name} must hold [{size}, {size}, 3] gradients and [{size}, 3] normals, got "
                f"{frames.gradients.shape} and {frames.normals.shape}"
            )
    for name, value in (
        ("orientation_weight", orientation_weight),
        ("distortion_weight", distortion_weight),
        ("min_gain", min_gain),
    ):
        if not (_is_real(value) and np.isfinite(value) and value >= 0):
            raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
    check_positive_int(candidates, "candidates")
    check_nonnegative_int(max_rounds, "max_rounds")
    check_positive_int(threads, "threads")
    source = np.asarray(anchors.source, dtype=np.int64)
    target = np.asarray(anchors.target, dtype=np.int64).copy()
    if len(source) != len(target) or np.any((source < 0) | (source >= n)) or np.any(
        (target < 0) | (target >= m)
    ):
        raise TensorError(
            f"anchors must pair source samples in [0, {n}) with target samples in [0, {m}), "
            f"got {len(source)} and {len(target)} indices"
        )
    if anchors.num_anchors < 3:
        return anchors
    maps = _InducedMaps(
        dist_s, dist_t, frames_s, frames_t, source, orientation_weight, one_to_one
    )
    sample_map = maps.induced(target)
    best = maps.score(sample_map, target, distortion_weight)

    def evaluated(candidate):
        cmap = maps.induced(candidate)
        return maps.score(cmap, candidate, distortion_weight), candidate, cmap

    pool = ThreadPoolExecutor(threads) if threads > 1 else None
    moved = 0
    try:
        for _ in range(max_rounds):
            moves = list(_moves(dist_s, dist_t, source, target, candidates))
            outcomes = pool.map(evaluated, moves) if pool else map(evaluated, moves)
            found, bar = None, best[0] + min_gain
            for outcome in outcomes:  # in move order: the first of equal scores wins
                if outcome[0][0] > bar:
                    found, bar = outcome, outcome[0][0]
            if found is None:
                break
            best, target, sample_map = found
            moved += 1
    finally:
        if pool:
            pool.shutdown()
    if moved == 0:
        return anchors
    changed = int(np.sum(target != anchors.target))
    orientation = orientation_agreement(frames_s, frames_t, sample_map, dist_s)
    distortion = map_distortion(dist_s, dist_t, sample_map)
    message = (
        f"anchor polish: {moved} move(s), {changed} of {len(target)} targets changed, "
        f"orientation {anchors.orientation:.3f} -> {orientation:.3f}, distortion "
        f"{anchors.distortion:.4f} -> {distortion:.4f}"
    )
    return dataclasses.replace(
        anchors,
        target=target,
        sample_map=sample_map,
        # as for every AnchorResult: the distortion of its induced map (the score counted
        # each anchor at its own target)
        distortion=distortion,
        orientation=orientation,
        messages=[*anchors.messages, message],
    )
