"""Tests of the procedural articulated shape (``unispec_torch.mesh.synthetic``)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from unispec_torch.errors import ConfigError, UnispecError
from unispec_torch.mesh.geodesics import GeodesicSolver
from unispec_torch.mesh.io import TriMesh
from unispec_torch.mesh.synthetic import (
    POSE_LIMITS,
    articulated_shape,
    random_pose,
    symmetry_map,
    synthetic_pair,
)


@pytest.fixture(scope="module")
def pair():
    return synthetic_pair(seed=0)


def _edges(faces: np.ndarray) -> np.ndarray:
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def _signed_volume(vertices, faces) -> float:
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def test_size_and_dtypes(pair):
    source, target = pair
    assert isinstance(source, TriMesh) and isinstance(target, TriMesh)
    assert source.name == "synthetic-0-rest" and target.name == "synthetic-0-bent"
    assert 2000 <= source.num_vertices <= 4000
    assert source.vertices.dtype == np.float64 and source.vertices.shape == (3586, 3)
    assert source.faces.dtype == np.int64 and source.faces.shape == (7168, 3)
    np.testing.assert_array_equal(source.faces, target.faces)


def test_deterministic():
    a, b = synthetic_pair(seed=3), synthetic_pair(seed=3)
    for m, n in zip(a, b):
        np.testing.assert_array_equal(m.vertices, n.vertices)
        np.testing.assert_array_equal(m.faces, n.faces)
    assert random_pose(7) == random_pose(7)
    assert random_pose(7) != random_pose(8)


def test_closed_manifold_outward_connected(pair):
    for mesh in pair:
        directed = _edges(mesh.faces)
        # closed + manifold + consistently wound: every directed edge exactly once, and its
        # reverse exactly once
        keys = directed[:, 0] * mesh.num_vertices + directed[:, 1]
        assert len(np.unique(keys)) == len(keys)
        reverse = directed[:, 1] * mesh.num_vertices + directed[:, 0]
        assert np.isin(reverse, keys).all()
        n_edges = len(keys) // 2
        assert mesh.num_vertices - n_edges + mesh.num_faces == 2  # genus 0
        # outward: positive enclosed volume, and far from zero
        assert _signed_volume(mesh.vertices, mesh.faces) > 0.5
        graph = sp.csr_matrix(
            (np.ones(len(directed)), (directed[:, 0], directed[:, 1])),
            shape=(mesh.num_vertices,) * 2,
        )
        assert connected_components(graph, directed=False)[0] == 1
        # every vertex is used
        assert np.bincount(mesh.faces.ravel(), minlength=mesh.num_vertices).min() > 0


def test_poses_differ_and_rest_is_default():
    source, target = synthetic_pair(seed=0)
    rest = articulated_shape()
    moved = np.linalg.norm(source.vertices - target.vertices, axis=1)
    assert moved.max() > 0.3  # limbs really move (body length is about 2)
    assert np.abs(articulated_shape(None).vertices - rest.vertices).max() == 0.0
    bent = articulated_shape({"front_left_knee": 0.6})
    changed = np.linalg.norm(bent.vertices - rest.vertices, axis=1) > 1e-9
    # only the front-left lower leg and its surroundings move
    assert 0.01 < changed.mean() < 0.15
    assert bent.vertices[changed, 0].min() > 0.0  # all in the front half
    assert bent.vertices[changed, 1].min() > 0.0  # all on the left side


def test_near_isometric_between_poses():
    """Pairwise geodesics among 100 vertices change by about 1% of the diameter (mean)."""
    rng = np.random.default_rng(0)
    for seed in (0, 1):
        source, target = synthetic_pair(seed=seed)
        idx = rng.choice(source.num_vertices, 100, replace=False)
        d_s = GeodesicSolver(source, method="dijkstra").distances(idx)
        d_t = GeodesicSolver(target, method="dijkstra").distances(idx)
        diameter = d_s.max()
        change = np.abs(d_s[:, idx] - d_t[:, idx]) / diameter
        # measured: mean 0.009-0.011, max 0.035-0.062 over seeds 0-3
        assert change.mean() < 0.02
        assert change.max() < 0.08
        # and the poses are far from rigid: Euclidean distances change a lot more
        e_s = np.linalg.norm(source.vertices[idx, None] - source.vertices[None, idx], axis=2)
        e_t = np.linalg.norm(target.vertices[idx, None] - target.vertices[None, idx], axis=2)
        assert (np.abs(e_s - e_t) / diameter).mean() > 1.5 * change.mean()
        assert (np.abs(e_s - e_t) / diameter).max() > 2 * change.max()


def test_symmetry_map_is_exact_mirror():
    mirror = symmetry_map()
    rest = articulated_shape(variation=0.0)
    n = rest.num_vertices
    assert mirror.dtype == np.int64 and mirror.shape == (n,)
    np.testing.assert_array_equal(mirror[mirror], np.arange(n))  # an involution
    np.testing.assert_allclose(rest.vertices[mirror], rest.vertices * [1, -1, 1], atol=1e-9)
    # it is a combinatorial symmetry too (faces to faces), and it holds for every seed/pose
    faces = {tuple(sorted(f)) for f in rest.faces.tolist()}
    assert {tuple(sorted(f)) for f in mirror[rest.faces].tolist()} == faces
    other = articulated_shape(seed=5)
    np.testing.assert_allclose(other.vertices[mirror], other.vertices * [1, -1, 1], atol=1e-9)
    fixed = mirror == np.arange(n)
    assert 0 < fixed.sum() < 0.1 * n
    np.testing.assert_allclose(rest.vertices[fixed, 1], 0.0, atol=1e-12)


def test_asymmetry_option_breaks_mirror_mildly():
    sym = articulated_shape()
    asym = articulated_shape(asymmetry=0.3)
    mirror = symmetry_map()
    gap = np.linalg.norm(asym.vertices[mirror] - asym.vertices * [1, -1, 1], axis=1)
    assert 0.05 < gap.max() < 0.3  # torso half-width is about 0.35
    assert (gap > 1e-3).mean() < 0.3  # local bulge, not a global change
    outward = asym.vertices[:, 1] - sym.vertices[:, 1]
    assert outward.max() > 0.05
    assert sym.vertices[np.argmax(outward), 1] > 0.2  # the bulge is on the left flank (y > 0)
    assert outward.min() > -1e-12


def test_seed_changes_proportions_not_connectivity():
    a, b = articulated_shape(seed=0), articulated_shape(seed=1)
    np.testing.assert_array_equal(a.faces, b.faces)
    assert np.abs(a.vertices - b.vertices).max() > 0.05


def test_proportions_scale_the_parts_and_keep_the_vertex_order():
    base = articulated_shape(resolution=1)
    long_legs = articulated_shape(resolution=1, proportions={"leg_length": 2.0})
    np.testing.assert_array_equal(base.faces, long_legs.faces)
    height = np.ptp(base.vertices[:, 2])
    # legs hang below the torso (z < 0): twice as long, the torso's top does not move
    assert np.isclose(-long_legs.vertices[:, 2].min(), -2 * base.vertices[:, 2].min(), rtol=0.05)
    assert np.isclose(long_legs.vertices[:, 2].max(), base.vertices[:, 2].max(), atol=0.02 * height)
    # the mirror map holds for any proportions
    mirror = symmetry_map(resolution=1)
    np.testing.assert_allclose(
        long_legs.vertices[mirror] * [1, -1, 1], long_legs.vertices, atol=1e-9
    )
    with pytest.raises(ConfigError, match="unknown proportion"):
        articulated_shape(resolution=0, proportions={"wing_span": 2.0})
    with pytest.raises(ConfigError, match=r"\[0.25, 4\]"):
        articulated_shape(resolution=0, proportions={"leg_length": 0.0})


def test_random_pose_amplitude():
    pose = random_pose(np.random.default_rng(1), amplitude=0.5)
    assert set(pose) == set(POSE_LIMITS)
    assert all(abs(pose[k]) <= 0.5 * POSE_LIMITS[k] for k in pose)
    assert all(v == 0.0 for v in random_pose(1, amplitude=0.0).values())


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"pose": {"wing": 0.3}}, "unknown pose joint"),
        ({"pose": {"neck_yaw": float("nan")}}, "finite"),
        ({"pose": [0.1]}, "dict"),
        ({"resolution": 7}, "resolution"),
        ({"asymmetry": -1.0}, "asymmetry"),
        ({"variation": 0.9}, "variation"),
    ],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ConfigError, match=message) as info:
        articulated_shape(**kwargs)
    assert isinstance(info.value, UnispecError)


def test_bad_amplitude():
    with pytest.raises(ConfigError, match="amplitude"):
        random_pose(0, amplitude=-1.0)
