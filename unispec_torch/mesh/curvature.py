"""Mean curvature of one mesh: per vertex, and diffused to a chosen scale.

Mean curvature is extrinsic: unlike the HKS and geodesic distances it sees the front/back
detail (face, chest, knees, toes) that an orientation-preserving "turned-round"
near-isometry of a body swaps, and away from the joints it hardly changes with the pose.
The matcher uses the diffused version to choose between anchor families
(:func:`unispec_torch.dense.descriptor_disagreement`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from unispec_torch.errors import ConfigError, TensorError

__all__ = ["vertex_normals", "vertex_mean_curvature", "diffused_mean_curvature"]


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """float64 ``[N, 3]`` area-weighted unit vertex normals (outward when the winding is)."""
    cross = np.cross(
        vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    )
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, faces[:, k], cross)
    return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)


def vertex_mean_curvature(
    vertices: np.ndarray,
    faces: np.ndarray,
    stiffness,
    mass: np.ndarray,
    *,
    vertex_indices: np.ndarray | None = None,
) -> np.ndarray:
    """Signed mean curvature ``H(v) = n_v . (L x)_v / (2 M_v)`` at the operator's vertices.

    ``L`` is the positive semi-definite (cotangent or robust) stiffness, ``M`` the lumped
    mass and ``n_v`` the area-weighted vertex normal, so that ``H = 1/R`` on a sphere of
    radius ``R`` wound outwards (consistent winding required, see
    :func:`~unispec_torch.mesh.orient_faces_consistently`).

    Args:
        vertices: float64 ``[N, 3]``; faces: int64 ``[F, 3]``.
        stiffness: sparse ``[K, K]``; mass: float ``[K]``.
        vertex_indices: int64 ``[K]``: the vertices the operators cover (default all, ``K = N``),
            as in :class:`~unispec_torch.mesh.MeshOperators`.

    Returns:
        float64 ``[K]`` (one value per operator row).

    Raises:
        TensorError: inconsistent shapes, NaN coordinates, face indices out of range.

    Example:
        >>> import trimesh
        >>> from unispec_torch.mesh import TriMesh, compute_operators
        >>> s = trimesh.creation.icosphere(3, radius=2.0)
        >>> mesh = TriMesh(s.vertices, s.faces)
        >>> op = compute_operators(mesh, k=5, method="cotan")
        >>> H = vertex_mean_curvature(mesh.vertices, mesh.faces, op.stiffness, op.mass)
        >>> bool(abs(np.median(H) - 0.5) < 0.01)
        True
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise TensorError(
            f"vertices [N, 3] and faces [F, 3] expected, got {vertices.shape}, {faces.shape}"
        )
    if not np.isfinite(vertices).all():
        raise TensorError("vertices have NaN or inf coordinates")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise TensorError(f"faces index outside [0, {len(vertices)})")
    idx = (
        np.arange(len(vertices))
        if vertex_indices is None
        else np.asarray(vertex_indices, dtype=np.int64)
    )
    mass = np.asarray(mass, dtype=np.float64)
    if mass.shape != (len(idx),) or stiffness.shape != (len(idx), len(idx)):
        raise TensorError(
            f"stiffness [{len(idx)}, {len(idx)}] and mass [{len(idx)}] expected, got "
            f"{stiffness.shape} and {mass.shape}"
        )
    normals = vertex_normals(vertices, faces)[idx]
    laplace = stiffness @ vertices[idx]
    return np.einsum("ij,ij->i", laplace, normals) / (2.0 * np.maximum(mass, 1e-300))


def diffused_mean_curvature(
    vertices: np.ndarray,
    faces: np.ndarray,
    stiffness,
    mass: np.ndarray,
    scale: float,
    length: float,
    *,
    vertex_indices: np.ndarray | None = None,
) -> np.ndarray:
    """Mean curvature diffused over about ``scale * length``, times ``length`` (scale-free).

    One implicit heat step ``(M + t L) f = M H`` with ``t = (scale * length)^2``, solved
    directly (sparse LU: 0.3 s at 53K vertices, where conjugate gradients needed about 1,000
    iterations and 1.8 s). Multiplying by ``length`` (e.g. the shape's geodesic ``d_max``)
    makes the values comparable across shapes of different size.

    Args:
        vertices, faces, stiffness, mass, vertex_indices: as :func:`vertex_mean_curvature`.
        scale: diffusion length in units of ``length`` (> 0).
        length: the shape's length unit (> 0), e.g. its largest sample geodesic distance.

    Returns:
        float64 ``[K]``.

    Raises:
        ConfigError: ``scale`` or ``length`` not positive. TensorError: bad shapes.

    Example:
        >>> import trimesh
        >>> from unispec_torch.mesh import TriMesh, compute_operators
        >>> s = trimesh.creation.icosphere(3, radius=2.0)
        >>> mesh = TriMesh(s.vertices, s.faces)
        >>> op = compute_operators(mesh, k=5, method="cotan")
        >>> h = diffused_mean_curvature(mesh.vertices, mesh.faces, op.stiffness, op.mass,
        ...     0.1, 4.0)
        >>> bool(np.allclose(h, 2.0, atol=0.04))  # H = 1/2 times length 4
        True
    """
    for name, value in (("scale", scale), ("length", length)):
        if not (np.isfinite(value) and value > 0):
            raise ConfigError(f"{name} must be a positive number, got {value!r}")
    curvature = vertex_mean_curvature(
        vertices, faces, stiffness, mass, vertex_indices=vertex_indices
    )
    mass = np.asarray(mass, dtype=np.float64)
    system = sp.diags(mass) + (scale * length) ** 2 * sp.csc_matrix(stiffness)
    return spsolve(system.tocsc(), mass * curvature) * length
