"""Sparse SPD factorisations with many right-hand sides (unispec_torch.mesh.sparse_cholesky)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

from unispec_torch.mesh import load_mesh
from unispec_torch.mesh.operators import laplacian
from unispec_torch.mesh.sparse_cholesky import SparseCholesky, cholmod_available


@pytest.fixture(scope="module")
def heat_matrix():
    mesh = load_mesh(trimesh.creation.icosphere(subdivisions=3))
    stiffness, mass = laplacian(mesh)
    return (sp.diags(mass) + 1e-2 * stiffness).tocsr()


@pytest.mark.parametrize("backend", ["superlu", "cholmod"])
def test_solves_one_and_many_right_hand_sides(heat_matrix, backend):
    if backend == "cholmod" and not cholmod_available():
        pytest.skip("cholespy is not installed")
    solver = SparseCholesky(heat_matrix, backend=backend)
    assert solver.backend == backend
    rhs = np.random.default_rng(0).standard_normal((heat_matrix.shape[0], 5))
    x = solver.solve(rhs)
    assert x.shape == rhs.shape
    np.testing.assert_allclose(heat_matrix @ x, rhs, atol=1e-9)
    np.testing.assert_allclose(solver.solve(rhs[:, 2]), x[:, 2], atol=1e-12)


def test_auto_falls_back_to_superlu_on_an_indefinite_matrix():
    if not cholmod_available():
        pytest.skip("cholespy is not installed")
    indefinite = sp.diags([2.0, -1.0, 3.0]).tocsr()
    solver = SparseCholesky(indefinite)
    assert solver.backend == "superlu"
    np.testing.assert_allclose(solver.solve(np.ones(3)), [0.5, -1.0, 1 / 3])


def test_unknown_backend_is_a_config_error(heat_matrix):
    from unispec_torch.errors import ConfigError

    with pytest.raises(ConfigError, match="backend"):
        SparseCholesky(heat_matrix, backend="cholesky")
