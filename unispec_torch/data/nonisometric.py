"""Non-isometric test pairs with an exact ground truth, written in the collections' layout.

Two sources of pairs whose parts differ in proportion (what near-isometric matching assumes
away):

- the procedural animal with other body proportions
  (:func:`~unispec_torch.mesh.synthetic.articulated_shape` ``proportions=``): the cage's
  topology does not change, so vertex ``i`` is the same point for every proportion;
- a real shape moved by a smooth, injective deformation with a known inverse-free ground truth
  (every vertex keeps its index): :func:`stretch_below` (limbs longer along an axis below a
  level), :func:`stretch_outward` (arms longer beyond a distance from the body's mid-plane),
  :func:`thicken` (a heavier body between two levels).

Each shape is then remeshed on its own (:func:`unispec_torch.pairs.remesh`), so no pair shares
a connectivity, and the ground truth follows the remesh's cells. :func:`ground_truth_distortion`
measures how far a ground-truth map is from an isometry (the table's "degree of
non-isometry"), and :func:`write_template_collection` writes the FAUST_r layout
(``NAME.off``, ``corres/NAME.vts``, ``corres/NAME.sym.vts``, ``pairs.txt``) that
:class:`~unispec_torch.data.ShapeCollection` and ``python -m unispec_torch benchmark`` read.

The smooth ramp of the stretches is ``r(t) = w softplus(t / w)``: ``r' = sigmoid(t / w)``
lies in ``(0, 1)``, so a displacement ``(s - 1) r`` along the coordinate it depends on has
derivative ``1 + (s - 1) sigmoid > 0`` for ``s > 0`` (the map is injective) and is ``C^inf``
(each function's docstring gives its own bound).

Example:
    >>> import numpy as np
    >>> from unispec_torch.mesh.synthetic import articulated_shape
    >>> mesh = articulated_shape(resolution=1)
    >>> longer = stretch_below(mesh.vertices, axis=(0, 0, 1), level=0.0, factor=1.5, width=0.05)
    >>> bool(np.ptp(longer[:, 2]) > np.ptp(mesh.vertices[:, 2]))
    True
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from unispec_torch.errors import ConfigError

__all__ = [
    "stretch_below",
    "stretch_outward",
    "thicken",
    "remesh_with_points",
    "ground_truth_distortion",
    "write_template_collection",
]


def _ramp(t: np.ndarray, width: float) -> np.ndarray:
    """``w softplus(t / w)``, computed without overflow."""
    return width * np.logaddexp(0.0, t / width)


def _unit(axis) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(axis))
    if not np.isfinite(norm) or norm == 0:
        raise ConfigError(f"axis must be a finite non-zero 3-vector, got {axis.tolist()}")
    return axis / norm


def _check(factor: float, width: float) -> None:
    if not (np.isfinite(factor) and factor > 0):
        raise ConfigError(f"factor must be finite and > 0, got {factor!r}")
    if not (np.isfinite(width) and width > 0):
        raise ConfigError(f"width must be finite and > 0, got {width!r}")


def stretch_below(vertices, *, axis, level: float, factor: float, width: float) -> np.ndarray:
    """Stretch what lies below ``level`` along ``axis`` by ``factor`` (legs longer or shorter).

    ``t = x . a``; ``x' = x - (s - 1) r(level - t) a``: far below the level the distance to it
    is multiplied by ``s``, above it nothing moves, and the transition is ``width`` wide.

    Args:
        vertices: float ``[N, 3]``. axis: the "up" direction (normalised here).
        level, width: along ``axis``, in the vertices' units. factor: ``s > 0``.

    Returns:
        float64 ``[N, 3]``.
    """
    _check(factor, width)
    vertices = np.asarray(vertices, dtype=np.float64)
    a = _unit(axis)
    t = vertices @ a
    return vertices - (factor - 1.0) * _ramp(level - t, width)[:, None] * a


def stretch_outward(
    vertices, *, axis, centre: float, offset: float, factor: float, width: float
) -> np.ndarray:
    """Stretch what lies farther than ``offset`` from the plane ``x . a = centre`` (arms).

    ``d = x . a - centre``; ``x' = x + (s - 1) (r(d - offset) - r(-d - offset)) a``: an odd,
    smooth displacement that lengthens both sides alike; its derivative
    ``1 + (s - 1)(sigmoid((d - offset) / w) + sigmoid((-d - offset) / w))`` stays between 1
    and ``s`` (for ``offset >= 0``), so the map is injective.

    Args:
        vertices: float ``[N, 3]``. axis: normal of the mid-plane (the lateral direction).
        centre, offset, width: along ``axis``. factor: ``s > 0``.

    Returns:
        float64 ``[N, 3]``.
    """
    _check(factor, width)
    if not (np.isfinite(offset) and offset >= 0):  # the two ramps overlap for offset < 0
        raise ConfigError(f"offset must be finite and >= 0, got {offset!r}")
    vertices = np.asarray(vertices, dtype=np.float64)
    a = _unit(axis)
    d = vertices @ a - centre
    push = _ramp(d - offset, width) - _ramp(-d - offset, width)
    return vertices + (factor - 1.0) * push[:, None] * a


def thicken(vertices, *, axis, low: float, high: float, factor: float, width: float) -> np.ndarray:
    """Scale the distance to the shape's ``axis`` line by up to ``factor`` between two levels.

    ``x' = c + (t a) + (1 + (s - 1) b(x . a)) (x - c - t a)`` with ``c`` the centroid,
    ``t = (x - c) . a`` and ``b`` a smooth band of the absolute level ``x . a`` (the product
    of two logistic steps at ``low`` and ``high``, in the vertices' units). The level is kept
    and the radial factor is positive, so the map is injective.

    Returns:
        float64 ``[N, 3]``.
    """
    _check(factor, width)
    if not high > low:
        raise ConfigError(f"high must exceed low, got low={low!r}, high={high!r}")
    vertices = np.asarray(vertices, dtype=np.float64)
    a = _unit(axis)
    centre = vertices.mean(axis=0)
    t = (vertices - centre) @ a
    level = vertices @ a
    band = 1.0 / (1.0 + np.exp(-(level - low) / width)) / (1.0 + np.exp((level - high) / width))
    radial = vertices - centre - t[:, None] * a
    return centre + t[:, None] * a + (1.0 + (factor - 1.0) * band)[:, None] * radial


def remesh_with_points(mesh, points, num_vertices: int, *, seed: int = 0, mirror=None):
    """Remesh ``mesh`` on its own and carry template points (and their mirrors) along.

    Args:
        mesh: :class:`~unispec_torch.mesh.TriMesh`.
        points: int ``[G]`` vertex of ``mesh`` at each template point (0-based; -1 =
            unknown, kept).
        num_vertices: vertices of the new mesh (about). mirror: optional int ``[G]``, the
            vertex at each point's mirror.

    Returns:
        ``(new TriMesh, points int64 [G], mirror int64 [G] or None)`` on the new mesh: the
        new vertex whose cell holds each point (the remesh's ground truth).
    """
    from unispec_torch.pairs import remesh

    coarse, _, cell = remesh(mesh, num_vertices, seed=seed)

    def carried(indices):  # -1 (a point the loader dropped) stays -1
        indices = np.asarray(indices, dtype=np.int64)
        return np.where(indices >= 0, cell[np.maximum(indices, 0)], -1)

    return coarse, carried(points), None if mirror is None else carried(mirror)


def ground_truth_distortion(
    mesh_a, mesh_b, points_a, points_b, *, sources: int = 24, seed: int = 0
) -> float:
    """How far a ground-truth map is from an isometry, scale removed: a number in ``[0, inf)``.

    ``mean |d_A(p_i, p_j) / sqrt(area_A) - d_B(q_i, q_j) / sqrt(area_B)| / mean d_A(...) /
    sqrt(area_A)`` over ``sources`` seeded template points ``i`` and every point ``j``
    (heat-method geodesics). ``0`` for an isometry; a pose change of one body gives a few
    percent (FAUST_r: about 0.03-0.05).

    Args:
        mesh_a, mesh_b: :class:`~unispec_torch.mesh.TriMesh`. points_a, points_b: int ``[G]``
            corresponding vertices (template points).
    """
    from unispec_torch.mesh import GeodesicSolver

    points_a = np.asarray(points_a, dtype=np.int64)
    points_b = np.asarray(points_b, dtype=np.int64)
    if points_a.shape != points_b.shape or points_a.ndim != 1:
        raise ConfigError(
            f"points_a and points_b must be [G] of one length, got {points_a.shape}, "
            f"{points_b.shape}"
        )
    rng = np.random.default_rng(seed)
    chosen = rng.choice(len(points_a), min(sources, len(points_a)), replace=False)
    d_a = GeodesicSolver(mesh_a).distances(points_a[chosen])[:, points_a]
    d_b = GeodesicSolver(mesh_b).distances(points_b[chosen])[:, points_b]
    d_a = d_a / np.sqrt(mesh_a.area)
    d_b = d_b / np.sqrt(mesh_b.area)
    return float(np.abs(d_a - d_b).mean() / d_a.mean())


def write_template_collection(
    root: str | os.PathLike, shapes: dict, pairs: Iterable[tuple[str, str]]
) -> Path:
    """Write meshes, ``corres/NAME.vts`` (+ ``.sym.vts``) and ``pairs.txt`` under ``root``.

    Args:
        root: folder (created). shapes: name -> ``(TriMesh, points int [G], mirror int [G] or
            None)``, 0-based vertices of each template point (written 1-based, as the
            FAUST_r files are). pairs: ``(source, target)`` names.

    Returns:
        the root as a :class:`~pathlib.Path`.
    """
    pairs = list(pairs)
    unknown = sorted({n for pair in pairs for n in pair} - set(shapes))
    if unknown:
        raise ConfigError(f"pairs name shapes that were not given: {unknown}")
    root = Path(root)
    (root / "corres").mkdir(parents=True, exist_ok=True)
    for name, (mesh, points, mirror) in shapes.items():
        mesh.to_trimesh().export(root / f"{name}.off")
        np.savetxt(root / "corres" / f"{name}.vts", np.asarray(points) + 1, fmt="%d")
        if mirror is not None:
            np.savetxt(root / "corres" / f"{name}.sym.vts", np.asarray(mirror) + 1, fmt="%d")
    (root / "pairs.txt").write_text("".join(f"{s}\t{t}\n" for s, t in pairs))
    return root
