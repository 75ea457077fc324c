"""Tests of unispec_torch.pairs: shuffled / remeshed targets with exact ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from unispec_torch.errors import ConfigError, MeshError
from unispec_torch.mesh import connected_components
from unispec_torch.mesh.synthetic import synthetic_pair
from unispec_torch.pairs import (
    ground_truth_on_meshes,
    remesh,
    remeshed_pair_target,
    shuffle_vertices,
)


@pytest.fixture(scope="module")
def mesh():
    return synthetic_pair(0)[1]


def test_shuffle_keeps_the_surface(mesh):
    shuffled, new_index = shuffle_vertices(mesh, seed=2)
    assert not np.array_equal(shuffled.vertices, mesh.vertices)
    np.testing.assert_array_equal(shuffled.vertices[new_index], mesh.vertices)
    np.testing.assert_array_equal(shuffled.faces, new_index[mesh.faces])
    assert np.isclose(shuffled.area, mesh.area)


def test_remesh_count_topology_and_ground_truth(mesh):
    wanted = mesh.num_vertices // 3
    coarse, seeds, cell = remesh(mesh, wanted, seed=0)
    assert abs(coarse.num_vertices - wanted) <= 0.1 * wanted
    assert connected_components(coarse)[0] == connected_components(mesh)[0]
    np.testing.assert_allclose(coarse.vertices, mesh.vertices[seeds])
    assert cell.shape == (mesh.num_vertices,)
    # ground truth by nearest original vertex: each seed maps to itself ...
    np.testing.assert_array_equal(cell[seeds], np.arange(coarse.num_vertices))
    # ... and every vertex lands within a few cell spacings
    spacing = np.sqrt(mesh.area / coarse.num_vertices)
    assert np.linalg.norm(coarse.vertices[cell] - mesh.vertices, axis=1).max() < 3 * spacing
    assert abs(coarse.area - mesh.area) < 0.1 * mesh.area
    with pytest.raises(ConfigError):
        remesh(mesh, mesh.num_vertices)


def test_remeshed_pair_target_is_shuffled(mesh):
    target, gt = remeshed_pair_target(mesh, mesh.num_vertices // 2, seed=0)
    assert gt.shape == (mesh.num_vertices,)
    spacing = np.sqrt(mesh.area / target.num_vertices)
    assert np.linalg.norm(target.vertices[gt] - mesh.vertices, axis=1).max() < 3 * spacing
    assert not np.all(np.diff(gt[:50]) >= 0)  # no inherited order


def test_ground_truth_on_meshes(tmp_path, mesh):
    gt, sym = ground_truth_on_meshes(mesh, mesh, "identity")
    np.testing.assert_array_equal(gt, np.arange(mesh.num_vertices))
    assert sym is None
    path = tmp_path / "gt.txt"
    np.savetxt(path, np.arange(mesh.num_vertices)[::-1], fmt="%d")
    gt, _ = ground_truth_on_meshes(mesh, mesh, str(path))
    assert gt[0] == mesh.num_vertices - 1
    small = synthetic_pair(0, resolution=1)[0]
    with pytest.raises(MeshError):
        ground_truth_on_meshes(small, mesh, "identity")


@pytest.mark.slow
def test_remesh_a_real_mesh(shared_data):
    from unispec_torch.mesh import load_mesh

    cat = load_mesh(shared_data / "tosca" / "cat1.off")
    target, gt = remeshed_pair_target(cat, 5000, seed=1)
    assert 4500 <= target.num_vertices <= 5500
    assert connected_components(target)[0] == 1
    assert target.report.nonmanifold_edges_remaining <= 10
    spacing = np.sqrt(cat.area / target.num_vertices)
    assert np.linalg.norm(target.vertices[gt] - cat.vertices, axis=1).max() < 3 * spacing
