"""Farthest-point and importance sampling (unispec_torch.mesh.sampling)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

from unispec_torch.errors import ConfigError, SamplingError
from unispec_torch.mesh import (
    GeodesicSolver,
    MeshRepairWarning,
    extremity_vertex,
    farthest_point_sampling,
    importance_sampling,
    load_mesh,
)
from unispec_torch.mesh.io import connected_components


@pytest.fixture(scope="module")
def sphere():
    return load_mesh(trimesh.creation.icosphere(subdivisions=3))


@pytest.fixture(scope="module")
def sphere_solver(sphere):
    return GeodesicSolver(sphere)


def _covering_radii(distances):
    """r_k = max_v min_{i < k} d(s_i, v) for k = 1..n."""
    return np.minimum.accumulate(distances, axis=0).max(axis=1)


def test_fps_distances_covering_and_spacing(sphere, sphere_solver):
    idx, dist = farthest_point_sampling(sphere, 40, solver=sphere_solver, start=0)
    assert idx.dtype == np.int64 and idx.shape == (40,) and len(np.unique(idx)) == 40
    assert idx[0] == 0 and dist.shape == (40, sphere.num_vertices)
    np.testing.assert_allclose(dist, sphere_solver.distances(idx))  # the rows are the fields
    radii = _covering_radii(dist)
    assert np.all(np.diff(radii) <= 1e-12)  # monotone
    assert radii[-1] < 0.5 * radii[4]  # and actually decreasing
    # each insertion is the farthest vertex: its distance to the previous samples is r_{k-1}
    nearest = np.minimum.accumulate(dist, axis=0)
    for k in range(1, 40):
        assert nearest[k - 1, idx[k]] == pytest.approx(radii[k - 1])
    # 2-approximation of k-centre: samples are at least r_n apart
    pair = dist[:, idx]
    assert pair[~np.eye(40, dtype=bool)].min() >= radii[-1] - 1e-9


def test_fps_deterministic_and_starts(sphere, sphere_solver):
    a, _ = farthest_point_sampling(sphere, 10, solver=sphere_solver, start="random", seed=3)
    b, _ = farthest_point_sampling(sphere, 10, solver=sphere_solver, start="random", seed=3)
    c, _ = farthest_point_sampling(sphere, 10, solver=sphere_solver, start="random", seed=4)
    np.testing.assert_array_equal(a, b)
    assert a[0] != c[0]
    e, _ = farthest_point_sampling(sphere, 3, solver=sphere_solver)
    assert e[0] == extremity_vertex(sphere)


def test_fps_all_vertices_and_components():
    a = trimesh.creation.icosphere(subdivisions=1)
    b = trimesh.creation.icosphere(subdivisions=0)
    v = np.vstack([a.vertices, b.vertices + [5.0, 0, 0]])
    f = np.vstack([a.faces, b.faces + len(a.vertices)])
    mesh = load_mesh((v, f))
    idx, dist = farthest_point_sampling(mesh, 2, start=0)
    assert idx[1] >= len(a.vertices)  # the second sample goes to the other component
    assert np.isinf(dist[0, len(a.vertices):]).all()
    idx, _ = farthest_point_sampling(mesh, mesh.num_vertices, start=0)
    assert sorted(idx.tolist()) == list(range(mesh.num_vertices))


def test_too_many_samples_and_bad_arguments(sphere, sphere_solver):
    with pytest.raises(SamplingError, match="requested 643 samples but the mesh has only 642"):
        farthest_point_sampling(sphere, 643, solver=sphere_solver)
    with pytest.raises(SamplingError, match="requested 1000 samples"):
        importance_sampling(sphere, 1000)
    with pytest.raises(SamplingError, match="at least 1"):
        farthest_point_sampling(sphere, 0, solver=sphere_solver)
    with pytest.raises(SamplingError, match="integer"):
        farthest_point_sampling(sphere, 2.5, solver=sphere_solver)
    with pytest.raises(SamplingError, match=r"start vertex 999 outside \[0, 642\)"):
        farthest_point_sampling(sphere, 5, solver=sphere_solver, start=999)
    with pytest.raises(ConfigError, match="start must be"):
        farthest_point_sampling(sphere, 5, solver=sphere_solver, start="middle")
    other = load_mesh(trimesh.creation.icosphere(subdivisions=1))
    with pytest.raises(ConfigError, match="solver belongs to a mesh with 642 vertices"):
        farthest_point_sampling(other, 5, solver=sphere_solver)
    with pytest.raises(ConfigError, match="solver belongs"):
        extremity_vertex(other, solver=sphere_solver)


def test_extremity_is_a_tip_independent_of_vertex_order():
    sphere = trimesh.creation.icosphere(subdivisions=4)
    ellipsoid = load_mesh((sphere.vertices * [1.0, 0.6, 3.0], sphere.faces))
    tip = extremity_vertex(ellipsoid)
    assert abs(ellipsoid.vertices[tip, 2]) == pytest.approx(3.0)  # one of the two poles
    # the same shape with shuffled vertices gives the same point (up to the mirror pole)
    perm = np.random.default_rng(5).permutation(ellipsoid.num_vertices)
    shuffled = load_mesh((ellipsoid.vertices[perm], np.argsort(perm)[ellipsoid.faces]))
    assert abs(shuffled.vertices[extremity_vertex(shuffled), 2]) == pytest.approx(3.0)
    # a bent copy (same vertex order) still starts at a pole
    v = ellipsoid.vertices
    angle = 0.3 * v[:, 2]
    bent = np.c_[v[:, 0] * np.cos(angle) + v[:, 2] * np.sin(angle), v[:, 1],
                 -v[:, 0] * np.sin(angle) + v[:, 2] * np.cos(angle)]
    bent_tip = extremity_vertex(load_mesh((bent, ellipsoid.faces)))
    assert abs(ellipsoid.vertices[bent_tip, 2]) > 2.9


def test_importance_sampling_covers_area(sphere):
    idx, dist, areas = importance_sampling(sphere, 30, seed=1, return_areas=True)
    assert idx.shape == (30,) and len(np.unique(idx)) == 30 and dist.shape == (30, 642)
    assert areas.sum() == pytest.approx(sphere.area)
    # evenly spread: the largest gap is within a small factor of the ideal covering radius
    covering = dist.min(axis=0).max()
    assert covering < 3.0 * np.sqrt(sphere.area / (30 * np.pi))
    again, _ = importance_sampling(sphere, 30, seed=1)
    np.testing.assert_array_equal(idx, again)


def test_real_mesh_sampling(shared_data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        camel = load_mesh(shared_data / "camel_gallop" / "camel-gallop-01.off")
    solver = GeodesicSolver(camel)
    idx, dist = farthest_point_sampling(camel, 50, solver=solver)
    radii = _covering_radii(dist)
    assert np.all(np.diff(radii) <= 1e-12) and np.isfinite(dist).all()
    imp, imp_dist = importance_sampling(camel, 50, solver=solver)
    assert len(np.unique(imp)) == 50 and np.isfinite(imp_dist).all()


def test_extremity_consistent_across_tosca_poses(shared_data):
    cat0 = load_mesh(shared_data / "tosca" / "cat0.off")
    cat1 = load_mesh(shared_data / "tosca" / "cat1.off")
    a, b = extremity_vertex(cat0), extremity_vertex(cat1)
    sym = np.loadtxt(shared_data / "tosca" / "cat.sym", dtype=np.int64) - 1
    d = GeodesicSolver(cat0, method="dijkstra").distances([a])[0]
    scale = d.max()
    # same point or its mirror image, up to a few percent of the diameter
    assert min(d[b], d[sym[b]]) < 0.05 * scale


def test_fps_graph_selection_is_a_farthest_point_order(sphere, sphere_solver):
    """selection="graph": the order is FPS on edge-graph distances, the rows the solver's."""
    from scipy.sparse.csgraph import dijkstra

    from unispec_torch.mesh.geodesics import edge_graph

    idx, dist = farthest_point_sampling(
        sphere, 30, solver=sphere_solver, start=0, selection="graph"
    )
    assert idx[0] == 0 and len(np.unique(idx)) == 30
    np.testing.assert_allclose(dist, sphere_solver.distances(idx))
    graph = dijkstra(edge_graph(sphere), directed=True, indices=idx)  # unpruned, [30, N]
    nearest = np.minimum.accumulate(graph, axis=0)
    for k in range(1, 30):  # every insertion is the farthest vertex on the graph metric
        assert nearest[k - 1, idx[k]] == pytest.approx(nearest[k - 1].max())
    # and as well spread on the surface metric as the solver's own FPS (within 15%)
    _, heat = farthest_point_sampling(sphere, 30, solver=sphere_solver, start=0)
    assert _covering_radii(dist)[-1] <= 1.15 * _covering_radii(heat)[-1]
    with pytest.raises(ConfigError, match="selection"):
        farthest_point_sampling(sphere, 3, solver=sphere_solver, selection="heat")


def test_fps_graph_selection_on_components():
    a = trimesh.creation.icosphere(subdivisions=2)
    b = trimesh.creation.icosphere(subdivisions=2)
    b.apply_translation([5.0, 0, 0])
    mesh = load_mesh(trimesh.util.concatenate([a, b]))
    idx, dist = farthest_point_sampling(mesh, 4, start=0, selection="graph")
    _, labels = connected_components(mesh)
    assert set(labels[idx[:2]]) == {0, 1}  # the second component is sampled second
    assert np.isinf(dist[0][labels != labels[idx[0]]]).all()
