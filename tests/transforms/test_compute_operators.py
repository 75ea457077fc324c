"""ComputeOperators: float32 eigenpairs and mass equal to mesh.compute_operators, cached."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch_geometric.data import Data

from unispec_torch.errors import ConfigError, MeshError
from unispec_torch.mesh import compute_operators
from unispec_torch.transforms import ComputeOperators, mesh_to_data

K = 30


def test_shapes_dtypes_and_values_match_the_mesh_operators(mesh, data):
    out = ComputeOperators(k=K)(data)
    n = mesh.num_vertices
    assert out.evals.shape == (K,) and out.evecs.shape == (n, K) and out.mass.shape == (n,)
    assert {out.evals.dtype, out.evecs.dtype, out.mass.dtype} == {torch.float32}
    reference = compute_operators(mesh, k=K)
    np.testing.assert_allclose(out.evals.numpy(), reference.evals, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(out.mass.numpy(), reference.mass, rtol=1e-5)
    # eigenvectors are defined up to sign: compare |<phi_i, psi_i>_M| = 1 on simple eigenvalues
    gram = out.evecs.double().numpy().T @ (reference.mass[:, None] * reference.evecs)
    simple = np.diff(reference.evals, prepend=-1, append=np.inf)
    simple = np.minimum(simple[:-1], simple[1:]) > 1e-3 * reference.evals[-1]
    np.testing.assert_allclose(np.abs(np.diag(gram))[simple], 1.0, atol=1e-3)
    # mass-orthonormal in float32 storage, first eigenvalue ~ 0 (one component)
    ortho = out.evecs.T @ (out.mass[:, None] * out.evecs)
    torch.testing.assert_close(ortho, torch.eye(K), atol=2e-3, rtol=0)
    assert abs(float(out.evals[0])) < 1e-4 * float(out.evals[-1])
    assert bool((out.evals[1:] >= out.evals[:-1]).all())


def test_results_come_from_the_cache(synthetic_mesh, tmp_path, monkeypatch):
    from unispec_torch.mesh import OperatorCache

    cache = OperatorCache(tmp_path)
    first = ComputeOperators(k=K, cache=cache)(mesh_to_data(synthetic_mesh))
    import unispec_torch.mesh.operators as operators

    def fail(*args, **kwargs):
        raise AssertionError("recomputed despite the cache")

    monkeypatch.setattr(operators, "laplacian_eigenpairs", fail)
    # a folder works as well as a cache object, in a fresh transform
    second = ComputeOperators(k=K, cache=str(tmp_path))(mesh_to_data(synthetic_mesh))
    assert torch.equal(first.evecs, second.evecs) and torch.equal(first.evals, second.evals)


def test_bad_input_is_rejected():
    with pytest.raises(ConfigError):
        ComputeOperators(k=0)
    with pytest.raises(ConfigError):
        ComputeOperators(method="fem")
    with pytest.raises(MeshError, match="face"):
        ComputeOperators()(Data(pos=torch.rand(4, 3)))
