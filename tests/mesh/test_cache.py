"""On-disk operator cache (unispec_torch.mesh.cache)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import torch
import trimesh

from unispec_torch.errors import ConfigError
from unispec_torch.mesh import (
    GeodesicSolver,
    OperatorCache,
    compute_operators,
    farthest_point_sampling,
    load_mesh,
    mesh_hash,
)
from unispec_torch.mesh.cache import CacheWarning


@pytest.fixture(scope="module")
def mesh():
    return load_mesh(trimesh.creation.icosphere(subdivisions=2))


def test_mesh_hash_is_content_based(mesh):
    same = load_mesh((mesh.vertices.copy(), mesh.faces.copy()), name="another name")
    assert mesh_hash(mesh) == mesh_hash(same)
    moved = mesh.copy()
    moved.vertices[3, 0] += 1e-12
    assert mesh_hash(moved) != mesh_hash(mesh)
    reordered = mesh.copy()
    reordered.faces = reordered.faces[::-1].copy()
    assert mesh_hash(reordered) != mesh_hash(mesh)
    assert len(mesh_hash(mesh)) == 64


def test_operators_reused_from_disk(mesh, tmp_path):
    cache = OperatorCache(tmp_path / "cache")
    first = compute_operators(mesh, k=6, cache=cache)
    assert (cache.hits, cache.misses) == (0, 1)
    assert len(list((tmp_path / "cache").glob("operators-*.npz"))) == 1
    fresh = OperatorCache(tmp_path / "cache")  # a new process would see the same files
    again = compute_operators(mesh, k=6, cache=fresh)
    assert (fresh.hits, fresh.misses) == (1, 0)
    np.testing.assert_array_equal(again.evecs, first.evecs)
    np.testing.assert_array_equal(again.evals, first.evals)
    assert (again.stiffness != first.stiffness).nnz == 0
    assert again.num_components == 1 and again.method == "robust"
    compute_operators(mesh, k=7, cache=fresh)  # other parameters: a miss
    assert fresh.misses == 1
    assert fresh.clear() == 2


def test_corrupt_file_is_recomputed(mesh, tmp_path):
    cache = OperatorCache(tmp_path)
    calls = []

    def compute():
        calls.append(1)
        return np.arange(5.0)

    cache.get_or_compute(mesh, "demo", {"a": 1}, compute)
    path = cache.path(mesh, "demo", {"a": 1})
    path.write_bytes(b"not a zip file")
    with pytest.warns(CacheWarning, match="unreadable"):
        value = cache.get_or_compute(mesh, "demo", {"a": 1}, compute)
    np.testing.assert_array_equal(value, np.arange(5.0))
    assert len(calls) == 2
    assert cache.get_or_compute(mesh, "demo", {"a": 1}, compute) is not None
    assert len(calls) == 2  # the rewritten file is good


def test_nested_values_round_trip(mesh, tmp_path):
    cache = OperatorCache(tmp_path)
    value = {
        "idx": np.array([1, 2, 3]),
        "pair": (np.eye(2), 3, 2.5, "text", None, True),
        "sparse": sp.random(5, 5, density=0.3, format="csr", random_state=0),
        "tensor": torch.arange(4),
        "items": [np.zeros(2), {"inner": np.ones(1)}],
    }
    cache.get_or_compute(mesh, "nested", {}, lambda: value)
    back = cache.get_or_compute(mesh, "nested", {}, lambda: pytest.fail("recomputed"))
    np.testing.assert_array_equal(back["idx"], value["idx"])
    assert back["pair"][1:] == (3, 2.5, "text", None, True)
    assert isinstance(back["pair"], tuple) and isinstance(back["items"], list)
    assert (back["sparse"] != value["sparse"]).nnz == 0
    assert torch.equal(back["tensor"], value["tensor"])
    np.testing.assert_array_equal(back["items"][1]["inner"], np.ones(1))


def test_fps_result_cached(mesh, tmp_path):
    cache = OperatorCache(tmp_path)
    solver = GeodesicSolver(mesh)
    params = {"n": 10, "start": "extremity"}
    idx, dist = cache.get_or_compute(
        mesh, "fps", params, lambda: farthest_point_sampling(mesh, 10, solver=solver)
    )
    idx2, dist2 = cache.get_or_compute(mesh, "fps", params, lambda: pytest.fail("recomputed"))
    np.testing.assert_array_equal(idx, idx2)
    np.testing.assert_array_equal(dist, dist2)


def test_bad_kind_and_values(mesh, tmp_path):
    cache = OperatorCache(tmp_path)
    with pytest.raises(ConfigError, match="cache kind"):
        cache.get_or_compute(mesh, "../escape", {}, lambda: 1)
    with pytest.raises(ConfigError, match="cannot cache a value of type object"):
        cache.get_or_compute(mesh, "bad", {}, lambda: object())


def test_real_mesh_cache(shared_data, tmp_path):
    cat = load_mesh(shared_data / "tosca" / "cat0.off")
    cache = OperatorCache(tmp_path)
    ops = compute_operators(cat, k=10, cache=cache)
    again = compute_operators(cat, k=10, cache=cache)
    assert cache.hits == 1
    np.testing.assert_array_equal(ops.evecs, again.evecs)
