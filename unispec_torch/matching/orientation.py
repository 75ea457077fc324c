"""Orientation of sample triples: what tells a shape from its mirror image.

Purely intrinsic quantities (HKS, geodesic distances) cannot tell an intrinsically
symmetric shape's left from its right; a mirror map reverses the surface orientation, so:

``orientation of a triple (a, b, c)``
    ``s(a, b, c) = n_c . (g_a(c) x g_b(c))`` with ``g_a(c)`` the unit gradient of the
    geodesic distance to sample ``a`` at sample ``c`` and ``n_c`` the unit vertex normal:
    the signed sine of the angle from ``g_a`` to ``g_b`` around the normal. An isometry keeps
    its sign, a mirror map flips it. It needs consistent face winding on each shape
    (:func:`~unispec_torch.mesh.load_mesh` repairs it and reports the repair).

:func:`distance_gradients` computes the frames (``g`` and ``n`` at every sample),
:func:`triple_orientation` the signs, :func:`orientation_agreement` the share of triples a
map keeps and :func:`orientation_disagreement` the ``[n, m]`` anchor-based term that the
anchors' induced maps and the final assignment add to their costs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from unispec_torch.errors import TensorError

__all__ = [
    "OrientationFrames",
    "distance_gradients",
    "triple_orientation",
    "orientation_agreement",
    "orientation_disagreement",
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
    a, b, c, s1 = _conditioned_triples(frames_s, dist_s, *tri.T, min_sine, min_distance)
    s2 = triple_orientation(frames_t, sample_map[a], sample_map[b], sample_map[c])
    good = np.abs(s2) > min_sine
    if not good.any():
        return float("nan")
    return float(np.mean(np.sign(s1[good]) == np.sign(s2[good])))


def _conditioned_triples(frames_s, dist_s, a, b, c, min_sine: float, min_distance: float):
    """The well-conditioned triples among ``a, b, c`` (int64 ``[T]`` sample indices): three
    distinct corners, ``c`` at least ``min_distance`` from ``a`` and ``b`` (``dist_s``: ``[n, n]``
    / ``d_max``; gradients near their source are noise), ``|s(a, b, c)| > min_sine``.
    Returns ``(a, b, c, s)`` with ``s`` their signed sines on the source."""
    keep = (a != b) & (b != c) & (a != c)
    keep &= (dist_s[a, c] > min_distance) & (dist_s[b, c] > min_distance)
    a, b, c = a[keep], b[keep], c[keep]
    s = triple_orientation(frames_s, a, b, c)
    keep = np.abs(s) > min_sine
    return a[keep], b[keep], c[keep], s[keep]


def orientation_disagreement(frames_s, frames_t, source, target) -> np.ndarray:
    """``[n, m]`` weighted fraction of anchor pairs whose orientation at ``i`` and ``j`` differs.

    For anchor pairs ``(a, b)``: ``s_S(a, b, i)`` and ``s_T(A, B, j)`` from
    :func:`triple_orientation`; ``disagree = sum_p |s_S| |s_T| [sign differs] /
    sum_p |s_S| |s_T| = (|s_S|.|s_T| - s_S.s_T) / (2 |s_S|.|s_T|)``. It separates a sample
    from its mirror twin, which has the same geodesic field to midline anchors.
    """
    source, target = np.asarray(source, dtype=np.int64), np.asarray(target, dtype=np.int64)
    return _sign_disagreement(_pair_signs(frames_s, source), _pair_signs(frames_t, target))


def _pair_signs(frames: OrientationFrames, anchors: np.ndarray) -> np.ndarray:
    """float64 ``[n, P]``: ``s(a, b, i)`` of every sample ``i`` and anchor pair ``a < b``
    (:func:`_pairs` order)."""
    pa, pb = _pairs(len(anchors))
    return _dot(frames.turned()[:, anchors[pa]], frames.gradients[:, anchors[pb]])


def _sign_disagreement(
    signed_s: np.ndarray, signed_t: np.ndarray, weight: float = 1.0
) -> np.ndarray:
    """``[n, m]`` weighted fraction of anchor pairs whose sign differs, times ``weight``, from
    the :func:`_pair_signs` ``[n, P]`` and ``[m, P]`` of both shapes."""
    total = np.abs(signed_s) @ np.abs(signed_t).T
    return weight * (total - signed_s @ signed_t.T) / (2.0 * np.maximum(total, 1e-12))
