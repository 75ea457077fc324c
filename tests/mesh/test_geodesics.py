"""Geodesic distances (unispec_torch.mesh.geodesics)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

from unispec_torch.errors import ConfigError, SamplingError
from unispec_torch.mesh import GeodesicSolver, MeshRepairWarning, geodesic_diameter, load_mesh

RADIUS = 3.0


@pytest.fixture(scope="module")
def sphere():
    return load_mesh(trimesh.creation.icosphere(subdivisions=4, radius=RADIUS))


def _great_circle(mesh, sources):
    unit = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1, keepdims=True)
    return RADIUS * np.arccos(np.clip(unit[sources] @ unit.T, -1, 1))


def _mean_relative_error(d, exact):
    far = exact > 0
    return float(np.mean(np.abs(d[far] - exact[far]) / exact[far]))


@pytest.mark.parametrize(
    "method,backend,tolerance",
    [("heat", "potpourri3d", 0.02), ("heat", "scipy", 0.02), ("exact", "auto", 0.02),
     ("dijkstra", "auto", 0.12)],
)
def test_sphere_matches_great_circles(sphere, method, backend, tolerance):
    solver = GeodesicSolver(sphere, method=method, backend=backend)
    sources = np.array([0, 100, 1500, 2561])
    d = solver.distances(sources)
    assert d.shape == (4, sphere.num_vertices) and d.dtype == np.float64
    np.testing.assert_array_equal(d[np.arange(4), sources], 0.0)
    assert (d >= 0).all()
    assert _mean_relative_error(d, _great_circle(sphere, sources)) < tolerance


def test_flat_grid_matches_euclidean():
    n = 41
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    v = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, e = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:]
    f = np.r_[np.c_[a, b, c], np.c_[a, c, e.ravel()]]
    grid = load_mesh((v, f))
    centre = int(idx[n // 2, n // 2])
    exact = np.linalg.norm(v - v[centre], axis=1)
    for backend in ("potpourri3d", "scipy"):
        d = GeodesicSolver(grid, backend=backend).distances([centre])[0]
        assert _mean_relative_error(d[None], exact[None]) < 0.02
        assert np.abs(d - exact).max() < 0.03
    # on a plane the straight line is the shortest path: edge paths can only be longer
    edge_paths = GeodesicSolver(grid, method="dijkstra").distances([centre])[0]
    assert (edge_paths >= exact - 1e-12).all() and edge_paths.max() > 1.05 * exact.max()


def test_components_are_infinitely_far():
    a = trimesh.creation.icosphere(subdivisions=3)
    b = trimesh.creation.icosphere(subdivisions=2)
    v = np.vstack([a.vertices, b.vertices + [5.0, 0, 0]])
    f = np.vstack([a.faces, b.faces + len(a.vertices)])
    mesh = load_mesh((v, f))
    na = len(a.vertices)
    for method, backend in (("heat", "potpourri3d"), ("heat", "scipy"), ("dijkstra", "auto"),
                            ("exact", "auto")):
        solver = GeodesicSolver(mesh, method=method, backend=backend)
        d = solver.distances([0, na + 3])
        assert np.isinf(d[0, na:]).all() and np.isfinite(d[0, :na]).all()
        assert np.isinf(d[1, :na]).all() and np.isfinite(d[1, na:]).all()
        assert d[0, :na].max() == pytest.approx(np.pi, rel=0.1)
    pair = solver.pairwise([0, 1, na])
    assert np.isinf(pair[0, 2]) and np.isfinite(pair[0, 1])


def test_pairwise_symmetric_zero_diagonal(sphere):
    solver = GeodesicSolver(sphere)
    idx = np.array([3, 50, 800, 2000])
    p = solver.pairwise(idx)
    np.testing.assert_array_equal(p, p.T)
    np.testing.assert_array_equal(np.diag(p), 0.0)
    np.testing.assert_allclose(p, _great_circle(sphere, idx)[:, idx], rtol=0.05, atol=0.05)


def test_diameter(sphere):
    solver = GeodesicSolver(sphere)
    assert geodesic_diameter(solver) == pytest.approx(np.pi * RADIUS, rel=0.02)
    assert geodesic_diameter(solver, samples=[0, 5]) == pytest.approx(np.pi * RADIUS, rel=0.02)


def test_bad_arguments(sphere):
    with pytest.raises(ConfigError, match="unknown geodesic method 'mmp'"):
        GeodesicSolver(sphere, method="mmp")
    with pytest.raises(ConfigError, match="t_coef"):
        GeodesicSolver(sphere, t_coef=-1.0)
    solver = GeodesicSolver(sphere, method="dijkstra")
    with pytest.raises(SamplingError, match=r"1 source indices outside \[0, 2562\)"):
        solver.distances([0, 2562])
    with pytest.raises(SamplingError, match="integer"):
        solver.distances([0.5])


def test_camel_heat_geodesics(shared_data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        camel = load_mesh(shared_data / "camel_gallop" / "camel-gallop-01.off")
    heat = GeodesicSolver(camel)
    d = heat.distances([0, 1000])
    assert np.isfinite(d).all() and (d >= 0).all()
    ref = GeodesicSolver(camel, method="dijkstra").distances([0, 1000])
    # Dijkstra overestimates by a few percent; the heat method must be close below it
    ratio = d[:, ref[0] > 0.05].mean() / ref[:, ref[0] > 0.05].mean()
    assert 0.85 < ratio < 1.0


def test_falls_back_to_scipy_when_potpourri3d_fails(sphere, monkeypatch, caplog):
    import potpourri3d

    class Broken:
        def __init__(self, *args, **kwargs):
            raise ValueError("input mesh is not manifold")

    monkeypatch.setattr(potpourri3d, "MeshHeatMethodDistanceSolver", Broken)
    with caplog.at_level("WARNING", logger="unispec_torch.mesh.geodesics"):
        solver = GeodesicSolver(sphere)
    assert solver.backend == "scipy"
    assert "not manifold" in caplog.text
    d = solver.distances([0])
    assert _mean_relative_error(d, _great_circle(sphere, [0])) < 0.02
    with pytest.raises(ValueError, match="not manifold"):
        GeodesicSolver(sphere, backend="potpourri3d")


def test_batched_heat_agrees_with_potpourri3d_on_a_full_resolution_body(shared_data):
    """The scipy backend runs on the intrinsic Delaunay triangulation, as potpourri3d's robust
    solver: on michael1 (many obtuse triangles) the cotangent Laplacian gave distances 39% off
    potpourri3d's and the extrinsic gradient 1.2%. What is left (0.9%) is potpourri3d's
    Poisson shift of 1e-6 I, which screens more the more vertices a mesh has (with that shift
    the two are 0.3% apart; on a 41K-vertex sphere ours is the nearer to great circles)."""
    mesh = load_mesh(shared_data / "tosca" / "michael1.off")
    sources = np.random.default_rng(0).choice(mesh.num_vertices, 4, replace=False)
    reference = GeodesicSolver(mesh).distances(sources)
    batched = GeodesicSolver(mesh, backend="scipy").distances(sources)
    assert np.abs(batched - reference).mean() < 0.012 * reference.mean()


def test_batched_heat_agrees_with_potpourri3d_next_to_a_boundary():
    """On a mesh with boundary both run on the tufted cover (the boundary edges flipped like
    the others); without it an obtuse angle opposite a boundary edge made the heat negative."""
    mesh = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(0)
    vertices = np.asarray(mesh.vertices) + 0.04 * rng.standard_normal(mesh.vertices.shape)
    vertices /= np.linalg.norm(vertices, axis=1, keepdims=True)
    faces = np.asarray(mesh.faces)
    cap = faces[vertices[faces].mean(axis=1)[:, 2] > -0.2]
    used = np.unique(cap)
    remap = np.full(len(vertices), -1)
    remap[used] = np.arange(len(used))
    cap_mesh = load_mesh((vertices[used], remap[cap]))
    sources = [0, 5, 100]
    reference = GeodesicSolver(cap_mesh).distances(sources)
    batched = GeodesicSolver(cap_mesh, backend="scipy").distances(sources)
    assert np.abs(batched - reference).mean() < 0.002 * reference.mean()
