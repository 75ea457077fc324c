"""Intrinsic Delaunay triangulation by edge flips, and its operators from edge lengths alone.

A triangle mesh defines a flat metric on its surface; an *intrinsic* triangulation of that
metric has the same vertices but edges that are geodesic segments, possibly crossing the
original faces. Flipping every edge whose opposite angles sum to more than pi (in any order)
ends at the intrinsic Delaunay triangulation, where every cotangent weight is non-negative
(Bobenko & Springborn 2007; Sharp, Gillespie & Crane 2021). Its cotangent Laplacian is the
one :mod:`robust_laplacian` returns for a manifold mesh; :func:`intrinsic_operators` also
gives the intrinsic *gradient* (per face, in a 2-D layout of the triangle from its three
lengths), which the batched heat method (:mod:`~unispec_torch.mesh.geodesics`) needs in
order to compute the same distances as potpourri3d's "robust" heat solver.

Each flip only needs the five edge lengths of the two triangles: lay them out in the plane
on either side of the shared edge ``ab`` and measure the new diagonal ``cd``. The flips run
in a Python loop over a stack seeded with the non-Delaunay edges (vectorised test); on
michael1 (53K vertices and 100 boundary edges, so on its cover) that is 63,579 flips in 1.1 s.

A manifold mesh with boundary is flipped on its *tufted cover* (Sharp & Crane 2020): two copies of
every face, one per side, the copies glued to each other along the boundary. Boundary edges
become interior ones there and can be flipped too, so no weight stays negative next to a
boundary (one obtuse angle opposite a boundary edge makes the heat negative there); the
operators are those of the cover, halved. A closed manifold mesh needs no cover: its two
sheets would be two equal, separate copies. On a mesh with edges of more than two faces
(kept by :func:`~unispec_torch.mesh.load_mesh` by default) those edges and the boundary are
never flipped, and the weights next to them may stay negative (robust_laplacian glues the
faces around such an edge in fan order; this module does not).

Example:
    >>> import numpy as np
    >>> from unispec_torch.mesh.intrinsic import intrinsic_delaunay
    >>> vertices = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    >>> faces = np.array([[0, 1, 2], [0, 2, 3]])
    >>> intrinsic_delaunay(vertices, faces).num_flips   # a square: already Delaunay
    0
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from unispec_torch.mesh.io import _validate_arrays

__all__ = ["IntrinsicTriangulation", "intrinsic_delaunay", "intrinsic_operators"]

#: Relative margin of the triangle inequalities after mollification (Sharp & Crane 2020).
MOLLIFY_FACTOR = 1e-5
#: An edge is Delaunay when its cotangent weight is above minus this (relative to 1).
_DELAUNAY_TOLERANCE = 1e-9


@dataclass
class IntrinsicTriangulation:
    """An intrinsic triangulation over the vertices of a mesh.

    Attributes:
        faces: int64 ``[F, 3]``, corners ``(i, j, k)``; halfedge ``3 f + c`` goes from corner
            ``c`` to corner ``c + 1``.
        lengths: float64 ``[F, 3]``, the length of each halfedge (the same for both halves of
            an edge).
        twins: int64 ``[3 F]``, the opposite halfedge, ``-1`` on boundary and non-manifold
            edges.
        num_flips: flips made.
        mollification: the length added to every edge so that each triangle inequality holds
            with margin ``MOLLIFY_FACTOR`` times the mean edge length (0 on good meshes).
        sheets: 1, or 2 on the tufted cover (``F`` is then twice the input's face count).
    """

    faces: np.ndarray
    lengths: np.ndarray
    twins: np.ndarray
    num_flips: int
    mollification: float
    sheets: int = 1


def _halfedge_twins(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(twins, boundary, nonmanifold)``: int64 ``[3 F]``, the other halfedge of each edge
    shared by exactly two faces, else -1; bool ``[3 F]``, the halfedges of edges with one
    face; whether some edge has more than two faces."""
    tail = faces.ravel()
    head = faces[:, [1, 2, 0]].ravel()
    key = np.minimum(tail, head) * (int(faces.max()) + 1) + np.maximum(tail, head)
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    starts = np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    pairs = starts[counts == 2]
    twins = np.full(len(key), -1, dtype=np.int64)
    twins[order[pairs]] = order[pairs + 1]
    twins[order[pairs + 1]] = order[pairs]
    boundary = np.zeros(len(key), dtype=bool)
    boundary[order[starts[counts == 1]]] = True
    return twins, boundary, bool((counts > 2).any())


def _tufted_cover(faces, lengths, twins, boundary):
    """Both sides of every face: face ``F + f`` is face ``f`` reversed, ``(i, k, j)``, whose
    halfedge ``2 - c`` runs along halfedge ``c`` of face ``f`` backwards. Each side keeps
    its own interior edges; along a boundary edge the two sides are glued to each other."""
    num = len(faces)
    halfedge = np.arange(3 * num)
    face, corner = np.divmod(halfedge, 3)
    mirrored = 3 * (num + face) + 2 - corner  # the other side's copy of each halfedge
    inner = twins >= 0
    cover_twins = np.full(6 * num, -1, dtype=np.int64)
    cover_twins[halfedge] = twins
    cover_twins[mirrored[inner]] = mirrored[twins[inner]]
    cover_twins[halfedge[boundary]] = mirrored[boundary]
    cover_twins[mirrored[boundary]] = halfedge[boundary]
    return (np.vstack([faces, faces[:, [0, 2, 1]]]), np.vstack([lengths, lengths[:, ::-1]]),
            cover_twins)


def _triangle_cotangents(lengths: np.ndarray):
    """``(cot [F, 3], area [F])``: the cotangent of the angle opposite each halfedge."""
    sq = lengths**2
    s = 0.5 * lengths.sum(axis=1)
    area = np.sqrt(np.maximum(s * (s - lengths[:, 0]) * (s - lengths[:, 1])
                              * (s - lengths[:, 2]), 0.0))
    area = np.maximum(area, 1e-300)
    cot = (sq[:, [1, 2, 0]] + sq[:, [2, 0, 1]] - sq) / (4.0 * area[:, None])
    return cot, area


def _cotangent(x: float, y: float, opposite: float) -> float:
    """Cotangent of the angle between sides ``x`` and ``y`` of a triangle (Heron's area)."""
    s = 0.5 * (x + y + opposite)
    area = math.sqrt(max(s * (s - x) * (s - y) * (s - opposite), 0.0))
    return (x * x + y * y - opposite * opposite) / (4.0 * area) if area > 0 else -math.inf


def intrinsic_delaunay(vertices: np.ndarray, faces: np.ndarray, *,
                       mollify: float = MOLLIFY_FACTOR) -> IntrinsicTriangulation:
    """Flip the edges of ``(vertices, faces)`` until the intrinsic triangulation is Delaunay.

    Args:
        vertices: float64 ``[N, 3]``.
        faces: int ``[F, 3]`` (consistently oriented where manifold).
        mollify: margin of the triangle inequalities, relative to the mean edge length.

    Returns:
        :class:`IntrinsicTriangulation` on the same ``N`` vertices, with ``F`` faces, or
        ``2 F`` on the tufted cover of a mesh with boundary.

    Raises:
        MeshError (``NonFiniteError``, ``FaceIndexError``, ``EmptyMeshError``): arrays of the
        wrong shape, NaN or inf coordinates, indices outside the vertices.
    """
    vertices, faces = _validate_arrays(np.asarray(vertices), np.asarray(faces))
    corners = vertices[faces]
    lengths = np.linalg.norm(corners[:, [1, 2, 0]] - corners, axis=2)
    twins, boundary, nonmanifold = _halfedge_twins(faces)
    # both halves of an edge running the same way: the faces are not consistently oriented
    # there, and the flip's layout would put c and d on the same side; such edges are kept
    tails = faces.ravel()
    paired = np.flatnonzero(twins >= 0)
    misoriented = paired[tails[paired] == tails[twins[paired]]]
    twins[misoriented] = -1
    # the edge mean, each edge once (as robust_laplacian's mollification)
    once = (twins < 0) | (np.arange(len(twins)) < twins)
    mean_edge = float(lengths.ravel()[once].mean())
    sheets = 1
    # the cover of a non-manifold mesh would need its faces glued in fan order around each
    # such edge; this module does not glue them: no cover then (nor for misoriented edges)
    if boundary.any() and not nonmanifold and len(misoriented) == 0:
        faces, lengths, twins = _tufted_cover(faces, lengths, twins, boundary)
        sheets = 2
    slack = lengths[:, [1, 2, 0]] + lengths[:, [2, 0, 1]] - lengths
    mollification = max(0.0, float((mollify * mean_edge - slack).max()))
    lengths = lengths + mollification
    cot, _ = _triangle_cotangents(lengths)
    cot = cot.ravel()
    halfedge = np.arange(len(twins))
    weight = cot + cot[np.maximum(twins, 0)]
    stack = np.flatnonzero((twins > halfedge) & (weight < -_DELAUNAY_TOLERANCE)).tolist()
    # Python lists: scalar access to them is several times faster than to arrays
    corner_of = faces.ravel().tolist()
    twin_of = twins.tolist()
    length_of = lengths.ravel().tolist()
    flips = 0
    while stack:
        h = stack.pop()
        t = twin_of[h]
        if t < 0:
            continue
        f, i = divmod(h, 3)
        g, j = divmod(t, 3)
        h1, h2 = 3 * f + (i + 1) % 3, 3 * f + (i + 2) % 3
        t1, t2 = 3 * g + (j + 1) % 3, 3 * g + (j + 2) % 3
        a, b, c, d = corner_of[h], corner_of[h1], corner_of[h2], corner_of[t2]
        lab, lbc, lca, lad, ldb = (length_of[h], length_of[h1], length_of[h2], length_of[t1],
                                   length_of[t2])
        # the new edge may be a loop (c == d: across the glued boundary of a tufted cover), which
        # an intrinsic triangulation allows; an edge inside one face (a degree-1 vertex) is kept
        # (written so that a NaN weight reads Delaunay: nothing is flipped on bad numbers)
        if f == g or not (_cotangent(lca, lbc, lab) + _cotangent(lad, ldb, lab)
                          < -_DELAUNAY_TOLERANCE):
            continue
        # lay out a = (0, 0), b = (lab, 0), c above and d below the edge: the new diagonal
        cx = (lab * lab + lca * lca - lbc * lbc) / (2.0 * lab)
        cy = math.sqrt(max(lca * lca - cx * cx, 0.0))
        dx = (lab * lab + lad * lad - ldb * ldb) / (2.0 * lab)
        dy = -math.sqrt(max(lad * lad - dx * dx, 0.0))
        lcd = math.hypot(cx - dx, cy - dy)
        if not 0.0 < lcd < math.inf:  # a degenerate quad: leave the edge
            continue
        # (a, b, c) and (b, a, d) become (a, d, c) and (d, b, c)
        f0, f1, f2, g0, g1, g2 = 3 * f, 3 * f + 1, 3 * f + 2, 3 * g, 3 * g + 1, 3 * g + 2
        # the four outer halfedges move to these slots; an outer twin that is one of them
        # (the two faces share a second edge: an ear of the cover, a degree-2 vertex) moves too
        moved = {t1: f0, h2: f2, t2: g0, h1: g1}
        outer = tuple(moved.get(twin_of[x], twin_of[x]) for x in (t1, h2, t2, h1))
        corner_of[f0], corner_of[f1], corner_of[f2] = a, d, c
        corner_of[g0], corner_of[g1], corner_of[g2] = d, b, c
        length_of[f0], length_of[f1], length_of[f2] = lad, lcd, lca
        length_of[g0], length_of[g1], length_of[g2] = ldb, lbc, lcd
        twin_of[f1], twin_of[g2] = g2, f1
        for new, old in zip((f0, f2, g0, g1), outer):
            twin_of[new] = old
            if old >= 0:
                twin_of[old] = new
        stack.extend((f0, f2, g0, g1))
        flips += 1
    return IntrinsicTriangulation(
        faces=np.array(corner_of, dtype=np.int64).reshape(-1, 3),
        lengths=np.array(length_of).reshape(-1, 3),
        twins=np.array(twin_of, dtype=np.int64),
        num_flips=flips,
        mollification=mollification,
        sheets=sheets,
    )


def intrinsic_operators(triangulation: IntrinsicTriangulation, num_vertices: int):
    """Cotangent Laplacian, lumped mass and per-face gradient of an intrinsic triangulation.

    Each face is laid out in its own plane: corner 0 at the origin, corner 1 on the x axis,
    corner 2 above it. The gradient of the hat function of corner ``c`` there is the opposite
    edge turned by 90 degrees over twice the area, so ``G u`` is the piecewise-linear gradient
    in those face frames and ``G^T diag(area) G`` is the cotangent Laplacian.

    Args:
        triangulation: :class:`IntrinsicTriangulation`.
        num_vertices: ``N``.

    Returns:
        ``(stiffness, mass, gradient, area)``: ``stiffness`` csr float64 ``[N, N]`` (positive
        semi-definite, zero row sums), ``mass`` float64 ``[N]`` (a third of the incident
        areas), ``gradient`` csr float64 ``[2 F, N]`` (row ``2 f + x``: component ``x`` on face
        ``f``), ``area`` float64 ``[F]``; on a tufted cover the stiffness, the mass and the
        areas are halved (each side stands for half the surface), so ``G^T diag(area) G`` is
        still the stiffness.
    """
    faces, lengths = triangulation.faces, triangulation.lengths
    n, f = int(num_vertices), len(faces)
    cot, face_area = _triangle_cotangents(lengths)
    cot, area = cot / triangulation.sheets, face_area / triangulation.sheets
    tail, head = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    half = 0.5 * cot.ravel()
    weights = sp.coo_matrix((np.r_[half, half], (np.r_[tail, head], np.r_[head, tail])),
                            shape=(n, n)).tocsr()
    stiffness = (sp.diags(np.asarray(weights.sum(axis=1)).ravel()) - weights).tocsr()
    mass = np.bincount(faces.ravel(), weights=np.repeat(area / 3.0, 3), minlength=n)
    l01, l12, l20 = lengths[:, 0], lengths[:, 1], lengths[:, 2]
    layout = np.zeros((f, 3, 2))
    layout[:, 1, 0] = l01
    layout[:, 2, 0] = (l01**2 + l20**2 - l12**2) / (2.0 * l01)
    layout[:, 2, 1] = 2.0 * face_area / l01
    opposite = layout[:, [2, 0, 1]] - layout[:, [1, 2, 0]]  # [F, corner, xy]
    hat = np.stack([-opposite[..., 1], opposite[..., 0]], axis=-1) / (
        2.0 * face_area[:, None, None])
    rows = np.broadcast_to(2 * np.arange(f)[:, None, None] + np.arange(2), (f, 3, 2))
    cols = np.broadcast_to(faces[:, :, None], (f, 3, 2))
    gradient = sp.csr_matrix((hat.ravel(), (rows.ravel(), cols.ravel())), shape=(2 * f, n))
    return stiffness, mass, gradient, area
