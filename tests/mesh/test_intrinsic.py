"""Intrinsic Delaunay triangulation and its operators (unispec_torch.mesh.intrinsic)."""

from __future__ import annotations

import numpy as np
import pytest
import robust_laplacian
import trimesh

from unispec_torch.mesh import load_mesh
from unispec_torch.mesh.intrinsic import (
    _triangle_cotangents,
    intrinsic_delaunay,
    intrinsic_operators,
)


def _rhombus(height: float):
    """Two triangles sharing the long diagonal (0, 2) of a rhombus: not Delaunay when flat."""
    vertices = np.array([[-1.0, 0, 0], [0, -height, 0], [1.0, 0, 0], [0, height, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    return vertices, faces


def _bumpy_sphere():
    """A closed mesh with many obtuse triangles (vertices pushed along the surface)."""
    mesh = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(0)
    v = np.asarray(mesh.vertices) + 0.04 * rng.standard_normal(mesh.vertices.shape)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v, np.asarray(mesh.faces)


def test_a_delaunay_mesh_is_left_alone():
    vertices, faces = _rhombus(2.0)  # the short diagonal already: opposite angles acute
    tri = intrinsic_delaunay(vertices, faces)
    assert tri.num_flips == 0
    # a mesh with boundary is flipped on its tufted cover: both sides of every face
    assert tri.sheets == 2
    np.testing.assert_array_equal(tri.faces, np.vstack([faces, faces[:, [0, 2, 1]]]))
    assert tri.mollification == 0.0
    # on the cover every edge has two sides, the boundary glued to the other side
    assert np.all(tri.twins >= 0) and np.all(tri.twins[tri.twins] == np.arange(12))


def test_the_long_diagonal_of_a_flat_rhombus_is_flipped_to_the_short_one():
    vertices, faces = _rhombus(0.3)
    tri = intrinsic_delaunay(vertices, faces)
    assert tri.num_flips == 2  # once on each side of the cover
    assert all(set(f) >= {1, 3} for f in tri.faces.tolist())
    # the new edge (1, 3) has the length of the other diagonal, in every face
    for f, row in zip(tri.faces, tri.lengths):
        for c in range(3):
            if {int(f[c]), int(f[(c + 1) % 3])} == {1, 3}:
                assert row[c] == pytest.approx(0.6)
    assert np.all(tri.twins[tri.twins] == np.arange(12))
    stiffness, mass, _, _ = intrinsic_operators(tri, 4)
    reference, reference_mass = robust_laplacian.mesh_laplacian(vertices, faces)
    np.testing.assert_allclose(stiffness.toarray(), reference.toarray(), atol=1e-12)
    np.testing.assert_allclose(mass, reference_mass.diagonal(), rtol=1e-12)


def test_an_open_mesh_is_made_delaunay_up_to_its_boundary():
    # a cap cut from the bumpy sphere: angles opposite the boundary edges are obtuse in places
    vertices, faces = _bumpy_sphere()
    cap = faces[vertices[faces].mean(axis=1)[:, 2] > -0.2]
    used = np.unique(cap)
    remap = np.full(len(vertices), -1)
    remap[used] = np.arange(len(used))
    vertices, faces = vertices[used], remap[cap]
    tri = intrinsic_delaunay(vertices, faces)
    cot, _ = _triangle_cotangents(tri.lengths)
    cot = cot.ravel()
    assert (cot + cot[tri.twins]).min() > -1e-8
    stiffness, mass, _, _ = intrinsic_operators(tri, len(vertices))
    reference, reference_mass = robust_laplacian.mesh_laplacian(vertices, faces)
    assert abs(stiffness - reference).sum() < 1e-9 * abs(reference).sum()
    np.testing.assert_allclose(mass, reference_mass.diagonal(), rtol=1e-9)


def test_after_the_flips_every_cotangent_weight_is_non_negative_and_area_is_kept():
    vertices, faces = _bumpy_sphere()
    tri = intrinsic_delaunay(vertices, faces)
    assert tri.num_flips > 10
    cot, area = _triangle_cotangents(tri.lengths)
    cot = cot.ravel()
    inner = tri.twins >= 0
    weight = cot[inner] + cot[tri.twins[inner]]
    assert weight.min() > -1e-8
    original = trimesh.Trimesh(vertices, faces, process=False).area
    assert area.sum() == pytest.approx(original, rel=1e-12)
    # the same combinatorics: every edge still has two faces, no face repeats a vertex
    assert np.all(inner)
    assert np.all(tri.faces[:, 0] != tri.faces[:, 1]) and np.all(tri.faces[:, 1]
                                                                  != tri.faces[:, 2])


def test_the_laplacian_is_robust_laplacians_on_a_closed_mesh():
    vertices, faces = _bumpy_sphere()
    stiffness, mass, _, _ = intrinsic_operators(intrinsic_delaunay(vertices, faces),
                                                len(vertices))
    reference, reference_mass = robust_laplacian.mesh_laplacian(vertices, faces)
    assert abs(stiffness - reference).sum() < 1e-6 * abs(reference).sum()
    np.testing.assert_allclose(mass, reference_mass.diagonal(), rtol=1e-6)
    assert abs(stiffness @ np.ones(len(vertices))).max() < 1e-10


def test_the_gradient_is_exact_on_linear_functions_and_gives_the_laplacian():
    vertices, faces = _bumpy_sphere()
    tri = intrinsic_delaunay(vertices, faces)
    stiffness, _, gradient, area = intrinsic_operators(tri, len(vertices))
    # G^T A G is the cotangent Laplacian of the same triangulation
    weighted = gradient.T @ (np.repeat(area, 2)[:, None] * gradient.toarray())
    np.testing.assert_allclose(weighted, stiffness.toarray(), atol=1e-9)
    # on a flat mesh the gradient of x has length 1 in every face frame
    xs, ys = np.meshgrid(np.linspace(0, 1, 6), np.linspace(0, 1, 6))
    flat = np.c_[xs.ravel() + 0.05 * np.sin(7 * ys.ravel()), ys.ravel(), np.zeros(36)]
    grid = [[r * 6 + c, r * 6 + c + 1, (r + 1) * 6 + c + 1] for r in range(5) for c in range(5)]
    grid += [[r * 6 + c, (r + 1) * 6 + c + 1, (r + 1) * 6 + c] for r in range(5) for c in range(5)]
    _, _, flat_gradient, _ = intrinsic_operators(intrinsic_delaunay(flat, np.array(grid)), 36)
    per_face = (flat_gradient @ flat[:, 0]).reshape(-1, 2)
    np.testing.assert_allclose(np.linalg.norm(per_face, axis=1), 1.0, atol=1e-12)


def test_non_manifold_and_boundary_edges_are_not_flipped():
    # three flat fins on one long edge (0, 1): nothing there may flip
    vertices = np.array([[0, 0, 0], [4.0, 0, 0], [2, 0.2, 0], [2, -0.1, 0.1], [2, -0.1, -0.1]])
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    tri = intrinsic_delaunay(vertices, faces)
    assert tri.num_flips == 0 and np.all(tri.twins == -1)


def test_a_full_resolution_body_is_made_delaunay(shared_data):
    mesh = load_mesh(shared_data / "faust_r" / "tr_reg_000.off")
    tri = intrinsic_delaunay(mesh.vertices, mesh.faces)
    stiffness, mass, _, _ = intrinsic_operators(tri, mesh.num_vertices)
    reference, reference_mass = robust_laplacian.mesh_laplacian(mesh.vertices, mesh.faces)
    assert abs(stiffness - reference).sum() < 1e-3 * abs(reference).sum()
    assert mass.sum() == pytest.approx(reference_mass.diagonal().sum(), rel=1e-6)


def _random_meshes(count: int):
    """Coarse convex hulls (closed) and planar Delaunay patches (open): many ears, degree-3
    vertices and obtuse corners, where two flipped faces often share a second edge."""
    from scipy.spatial import Delaunay

    rng = np.random.default_rng(1)
    for k in range(count):
        if k % 2 == 0:
            points = rng.standard_normal((int(rng.integers(5, 30)), 3)) * rng.uniform(0.1, 2, 3)
            hull = trimesh.convex.convex_hull(points)
            yield np.asarray(hull.vertices), np.asarray(hull.faces)
        else:
            plane = rng.uniform(0, 1, (int(rng.integers(4, 40)), 2)) * [3, 1]
            yield np.c_[plane, np.zeros(len(plane))], Delaunay(plane).simplices


def test_flips_keep_the_twins_paired_and_give_robust_laplacians_operators():
    # a closed tetrahedron whose one flip makes its two faces share a second edge
    vertices = np.array([[-1.69, -0.35, 0.13], [1.13, 0.01, -0.19], [0.33, -1.53, -0.2],
                         [1.69, 0.57, -0.04]])
    faces = np.array([[2, 3, 0], [0, 3, 1], [1, 2, 0], [3, 2, 1]])
    meshes = [(vertices, faces), *_random_meshes(120)]
    for vertices, faces in meshes:
        tri = intrinsic_delaunay(vertices, faces)
        paired = np.flatnonzero(tri.twins >= 0)
        assert np.all(tri.twins[tri.twins[paired]] == paired)
        np.testing.assert_allclose(tri.lengths.ravel()[paired],
                                   tri.lengths.ravel()[tri.twins[paired]], rtol=1e-12)
        stiffness, mass, _, _ = intrinsic_operators(tri, len(vertices))
        reference, reference_mass = robust_laplacian.mesh_laplacian(vertices, faces)
        assert abs(stiffness - reference).sum() < 1e-9 * abs(reference).sum()
        np.testing.assert_allclose(mass, reference_mass.diagonal(), rtol=1e-9, atol=1e-15)


def test_edges_of_inconsistently_wound_faces_are_not_flipped():
    vertices, faces = _rhombus(0.3)  # its long diagonal wants a flip...
    faces = np.array([[0, 1, 2], [0, 3, 2]])  # ...but the second face is wound the other way
    tri = intrinsic_delaunay(vertices, faces)
    assert tri.num_flips == 0 and tri.sheets == 1 and np.all(tri.twins == -1)


def test_bad_arrays_are_refused_with_the_mesh_errors():
    from unispec_torch.errors import EmptyMeshError, FaceIndexError, NonFiniteError

    vertices, faces = _rhombus(0.3)
    with pytest.raises(NonFiniteError, match="NaN or inf"):
        intrinsic_delaunay(np.where(np.arange(4)[:, None] == 2, np.nan, vertices), faces)
    with pytest.raises(FaceIndexError, match="outside"):
        intrinsic_delaunay(vertices, faces + 2)
    with pytest.raises(FaceIndexError, match="shape"):
        intrinsic_delaunay(vertices, faces[:, :2])
    with pytest.raises(EmptyMeshError):
        intrinsic_delaunay(vertices, np.zeros((0, 3), dtype=np.int64))
