"""Regions where a dense map reverses the surface orientation, and landmarks released there.

A map between two surfaces of the same orientation keeps the sense of (almost) every
triangle: the image ``(T(a), T(b), T(c))`` of a source face turns the same way round the
target's normal. A leg put on the other side of the body is a mirror image of the right
one, so its triangles turn the wrong way: on TOSCA_r the regions of flipped points keep
35-62% of their faces, the rest of the same maps 83-95% (docs/results.md, "Reversed
regions"). When the sample-level matches there are what put the leg on the wrong side, the
dense step follows them; without them it is free to follow the rest of the body. So the
samples of reversed neighbourhoods are released (their matches no longer guide the dense
step) and the dense map is computed again; the new map is kept only when it moved a share
of the released samples far from where the old one put them. A released match that stays
where it was was right, and only the fine map around it was reversed (a leg turned about its
own axis): there the first map is kept, because it is the better one (TOSCA_r cat0 -> cat1:
2.07 kept, 3.19 recomputed, x100).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from unispec_torch.errors import ConfigError


@dataclass
class Relandmarking:
    """What :func:`relandmark_reversed` found and did.

    Attributes:
        scores: float64 ``[n]``: share of orientation-keeping faces around each source sample.
        released: bool ``[n]``: samples whose matches were released (matched, score below
            the threshold; none when too many read reversed, so that nothing was tried).
        moved: float64 ``[n]``: how far the recomputed map put each sample from the first map's
            image, in target sample spacings (NaN where nothing was recomputed).
        share_moved: share of the released samples moved farther than the threshold.
        accepted: whether the recomputed map was kept (it moved them, and it is more
            isometric to the kept samples).
        point_map: int64 ``[N_s]``: the map kept (the first one unless accepted).
        matches: int64 ``[n]``: the result's matches with the released ones set to -1 (the
            landmarks the kept map was computed from when accepted).
        screened_out: the cheap recomputation (``screen``) moved too few of the released
            samples, so the full one was not made (``moved`` and ``share_moved`` are then the
            screen's; the first map is kept).
    """

    scores: np.ndarray
    released: np.ndarray
    moved: np.ndarray
    share_moved: float
    accepted: bool
    point_map: np.ndarray
    matches: np.ndarray
    screened_out: bool = False

    @property
    def num_released(self) -> int:
        """Samples released (whether or not the recomputed map was kept)."""
        return int(self.released.sum())


def face_orientation(source_mesh, target_mesh, point_map) -> np.ndarray:
    """Whether a vertex map keeps each source face's orientation: int8 ``[F_s]``.

    ``sign(((p_b - p_a) x (p_c - p_a)) . (n_a + n_b + n_c))`` with ``p`` the target positions
    of the face's images and ``n`` the target's area-weighted vertex normals: ``+1`` kept,
    ``-1`` reversed, ``0`` where two corners share an image. The sign is relative to the
    majority of the faces (meshes wound with opposite outward senses read the same), so a map
    mirrored over most of the body reads its right part as the reversed one: telling a whole
    map from its mirror twin is the anchors' job (:mod:`~unispec_torch.matching.families`),
    this finds the parts that disagree with the rest.

    Args:
        source_mesh, target_mesh: :class:`~unispec_torch.mesh.TriMesh`.
        point_map: int ``[N_s]`` target vertex per source vertex (no ``-1``).

    Returns:
        int8 ``[F_s]``.

    Example:
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> mesh, _ = synthetic_pair(0, resolution=1)
        >>> import numpy as np
        >>> bool((face_orientation(mesh, mesh, np.arange(mesh.num_vertices)) == 1).all())
        True
    """
    point_map = np.asarray(point_map, dtype=np.int64)
    n_t = len(target_mesh.vertices)
    if point_map.shape != (len(source_mesh.vertices),) or (point_map < 0).any() or (
        point_map >= n_t
    ).any():
        raise ConfigError(
            f"point_map must hold a target vertex (0..{n_t - 1}) for each of the "
            f"{len(source_mesh.vertices)} source vertices, got shape {point_map.shape}"
        )
    vertices, faces = target_mesh.vertices, target_mesh.faces
    face_normals = np.cross(
        vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    )
    normals = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], face_normals)
    a, b, c = (point_map[source_mesh.faces[:, k]] for k in range(3))
    turn = np.cross(vertices[b] - vertices[a], vertices[c] - vertices[a])
    signs = np.sign(np.einsum("ij,ij->i", turn, normals[a] + normals[b] + normals[c]))
    signs[(a == b) | (b == c) | (a == c)] = 0
    if signs.sum() < 0:
        signs = -signs
    return signs.astype(np.int8)


def sample_orientation(result, point_map, *, radius: float = 1.5) -> np.ndarray:
    """Share of orientation-keeping faces around each source sample: float64 ``[n]``.

    Every face counts for the sample whose geodesic Voronoi cell holds its first corner; a
    sample's score pools the cells of the samples within ``radius`` median nearest-sample
    distances (its own included), over the faces with three distinct images.

    Args:
        result: a :class:`~unispec_torch.matching.MatchResult` (with ``source`` kept).
        point_map: int ``[N_s]``.
        radius: the neighbourhood, in source sample spacings.

    Returns:
        float64 ``[n]`` in ``[0, 1]`` (1 where no face has distinct images).
    """
    source = getattr(result, "source", None)
    if source is None or getattr(source, "sample_distances", None) is None:
        raise ConfigError("the match result keeps no source sample distances (result.source)")
    signs = face_orientation(result.source_mesh, result.target_mesh, point_map)
    n = np.asarray(source.sample_distances).shape[0]
    cell = nearest_sample_rows(source, result.source_mesh.faces[:, 0])
    kept = np.bincount(cell, weights=signs > 0, minlength=n)
    counted = np.bincount(cell, weights=signs != 0, minlength=n)
    near = (np.asarray(source.pairwise) <= radius * source.spacing * source.d_max).astype(float)
    kept, counted = near @ kept, near @ counted
    return np.where(counted > 0, kept / np.maximum(counted, 1), 1.0)


def relandmark_reversed(
    result,
    point_map,
    dense_map,
    *,
    below: float = 0.6,
    radius: float = 1.5,
    moved: float = 3.0,
    share: float = 0.05,
    most: float = 0.5,
    screen=None,
) -> Relandmarking:
    """Release the matches of reversed neighbourhoods and keep the new map if it moved them.

    The samples whose :func:`sample_orientation` is below ``below`` lose their matches
    (``-1``), ``dense_map(result_without_them)`` computes the dense map again, and it is kept
    when more than ``share`` of the released samples land farther than ``moved`` target
    sample spacings from their first images (geodesically, on the target's sample distance
    rows) *and* it keeps the distances from every sample to the samples not released (matched
    or not: the distortion is the dense map's at the samples) better
    (:func:`landmark_distortion`): a map that moved the released samples to places no more
    isometric is no repair (TOSCA_r cat1 -> cat6: 4.51 -> 6.77 x100, distortion 0.042 ->
    0.049). Nothing is recomputed when no sample, or more than ``most`` of them, is reversed
    (then the map is not locally wrong but wrong as a whole, which this cannot repair).

    ``screen`` (optional callable like ``dense_map``, on a cheaper basis): the recomputation is
    first made with it, and the full one only when the screen moved more than half of
    ``share`` of the released samples; most maps move none, and the full recomputation costs
    about ten times the screen's (docs/results.md, "Reversed regions": on 14 TOSCA_r pairs the
    screen on 100 eigenpairs and 1000 ZoomOut vertices moved the same share as the full one).

    Args:
        result: a :class:`~unispec_torch.matching.MatchResult` (``source`` and ``target``
            kept). point_map: int ``[N_s]``: the dense map of ``result``.
        dense_map: callable ``MatchResult -> int [N_s]`` (the same dense step).
        below, radius, moved, share, most, screen: see above.

    Returns:
        :class:`Relandmarking` (``point_map`` is the map to use).
    """
    point_map = np.asarray(point_map, dtype=np.int64)
    target = getattr(result, "target", None)
    if target is None or getattr(target, "sample_distances", None) is None:
        raise ConfigError("the match result keeps no target sample distances (result.target)")
    scores = sample_orientation(result, point_map, radius=radius)
    matches = np.asarray(result.matches, dtype=np.int64)
    released = (scores < below) & (matches >= 0)
    left = matches.copy()
    left[released] = -1
    nan = np.full(len(scores), np.nan)
    if not released.any() or released.sum() > most * len(scores) or not (left >= 0).any():
        nothing = np.zeros_like(released)  # nothing released, nothing recomputed
        return Relandmarking(scores, nothing, nan, 0.0, False, point_map, matches.copy())
    released_result = dataclasses.replace(result, matches=left)
    samples = np.asarray(result.source_samples, dtype=np.int64)
    nearest = nearest_sample_rows(target, point_map[samples])

    def moves(again):
        distance = np.asarray(target.sample_distances)[nearest, again[samples]] / (
            target.spacing * target.d_max
        )
        return distance, float((distance[released] > moved).mean())

    if screen is not None:
        distance, far = moves(np.asarray(screen(released_result), dtype=np.int64))
        if far <= share / 2:
            return Relandmarking(
                scores, released, distance, far, False, point_map, left, screened_out=True
            )
    again = np.asarray(dense_map(released_result), dtype=np.int64)
    distance, far = moves(again)
    kept = ~released
    accepted = far > share and landmark_distortion(result, again, kept) < landmark_distortion(
        result, point_map, kept
    )
    return Relandmarking(
        scores, released, distance, far, accepted, again if accepted else point_map, left
    )


def landmark_distortion(result, point_map, kept) -> float:
    """Mean ``|d_S(s_i, s_j) / D_S - d_T(T(s_i), T(s_j)) / D_T|`` over every sample ``i`` and the
    ``kept`` samples ``j`` (``D``: the shapes' sample diameters ``d_max``).

    The target distances come from the target's sample distance rows, taken at the target
    sample nearest each image (no new geodesic solve; about half a spacing of error, the same
    for the maps compared).

    Args:
        result: a :class:`~unispec_torch.matching.MatchResult` (``source`` and ``target``
            kept). point_map: int ``[N_s]``. kept: bool ``[n]``.

    Returns:
        python float (>= 0).
    """
    source, target = result.source, result.target
    images = np.asarray(point_map, dtype=np.int64)[np.asarray(result.source_samples)]
    nearest = nearest_sample_rows(target, images)
    on_target = np.asarray(target.sample_distances)[np.ix_(nearest, images[kept])] / target.d_max
    on_source = np.asarray(source.pairwise)[:, kept] / source.d_max
    return float(np.abs(on_source - on_target).mean())


def nearest_sample_rows(shape, vertices) -> np.ndarray:
    """The sample geodesically nearest each vertex, as a row of ``shape.sample_distances``.

    Distances from a vertex ``v`` are then read as ``sample_distances[row[v]]``: no new
    geodesic solve, about half a sample spacing of error. Each distinct vertex is looked up
    once.

    Args:
        shape: a :class:`~unispec_torch.matching.stages.PreparedShape` (``sample_distances``
            ``[n, N]``). vertices: int ``[V]``.

    Returns:
        int64 ``[V]`` row indices in ``[0, n)``.
    """
    distinct, inverse = np.unique(np.asarray(vertices, dtype=np.int64), return_inverse=True)
    return np.argmin(np.asarray(shape.sample_distances)[:, distinct], axis=0)[inverse]
