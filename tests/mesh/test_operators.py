"""Laplacians, eigenpairs and MeshOperators (unispec_torch.mesh.operators)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
import torch
import trimesh

from unispec_torch.errors import ConfigError, SolverError
from unispec_torch.mesh import (
    MeshRepairWarning,
    compute_operators,
    cotangent_laplacian,
    laplacian,
    laplacian_eigenpairs,
    load_mesh,
)
from unispec_torch.mesh import operators as operators_module

RADIUS = 2.0


@pytest.fixture(scope="module")
def sphere():
    mesh = load_mesh(trimesh.creation.icosphere(subdivisions=4, radius=RADIUS))
    assert mesh.num_vertices >= 2500
    return mesh


def _m_orthonormality_error(ops):
    gram = ops.evecs.T @ (ops.mass[:, None] * ops.evecs)
    return float(np.abs(gram - np.eye(gram.shape[0])).max())


@pytest.mark.parametrize("method", ["robust", "cotan"])
def test_sphere_spectrum_matches_spherical_harmonics(sphere, method):
    ops = compute_operators(sphere, k=16, method=method)
    degree = np.repeat([1, 2, 3], [3, 5, 7])
    exact = degree * (degree + 1) / RADIUS**2
    assert ops.evals[0] == 0.0
    np.testing.assert_allclose(ops.evals[1:16], exact, rtol=0.02)
    assert np.all(np.diff(ops.evals) >= 0)
    assert _m_orthonormality_error(ops) < 1e-8
    assert ops.mass.sum() == pytest.approx(4 * np.pi * RADIUS**2, rel=0.01)
    np.testing.assert_allclose(ops.evecs[:, 0], ops.evecs[0, 0])  # constant null vector


def test_operator_properties(sphere):
    for method in ("robust", "cotan"):
        L, mass = laplacian(sphere, method=method)
        assert sp.issparse(L) and L.shape == (sphere.num_vertices,) * 2
        assert abs(L - L.T).max() < 1e-12
        np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0, atol=1e-10)
        assert (mass > 0).all()
    with pytest.raises(ConfigError, match="method must be 'robust' or 'cotan', got 'fem'"):
        laplacian(sphere, method="fem")


def test_cotan_finite_on_degenerate_triangles():
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1e-12, 0], [0.5, 1, 0], [0.5, -1, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3], [2, 1, 3], [1, 0, 4]])
    L, mass = cotangent_laplacian(v, f)
    assert np.isfinite(L.data).all() and (mass > 0).all()
    off_diagonal = L - sp.diags(L.diagonal())
    assert np.abs(off_diagonal.data).max() <= operators_module.COT_CLAMP  # 1/2 (cot + cot)


def test_two_components_each_get_a_zero_eigenvalue():
    a = trimesh.creation.icosphere(subdivisions=3)
    b = trimesh.creation.icosphere(subdivisions=2, radius=0.7)
    v = np.vstack([a.vertices, b.vertices + [4.0, 0, 0]])
    f = np.vstack([a.faces, b.faces + len(a.vertices)])
    mesh = load_mesh((v, f))
    ops = compute_operators(mesh, k=8)
    assert ops.num_components == 2
    np.testing.assert_array_equal(ops.evals[:2], 0.0)
    assert ops.evals[2] > 1.0
    assert _m_orthonormality_error(ops) < 1e-10
    # the null vectors are the component indicators
    for col, label in ((0, 0), (1, 1)):
        inside = ops.component_labels == label
        assert np.abs(ops.evecs[~inside, col]).max() == 0.0
    largest = compute_operators(mesh, k=4, components="largest")
    assert largest.num_components == 1 and largest.num_vertices == len(a.vertices)
    np.testing.assert_array_equal(largest.vertex_indices, np.arange(len(a.vertices)))
    assert largest.evals[0] == 0.0 and largest.evals[1] == pytest.approx(2.0, rel=0.02)
    with pytest.raises(ConfigError, match="components must be"):
        compute_operators(mesh, components="smallest")


def test_eigenpairs_bad_k_and_to_torch(sphere):
    L, mass = laplacian(sphere)
    with pytest.raises(ConfigError, match=r"k must be an integer in \[1, 2562\]"):
        laplacian_eigenpairs(L, mass, 0)
    with pytest.raises(ConfigError, match="mass must be positive"):
        laplacian_eigenpairs(L, -mass, 3)
    ops = compute_operators(sphere, k=5)
    tensors = ops.to_torch(dtype=torch.float64)
    assert tensors["evecs"].shape == (sphere.num_vertices, 5)
    assert tensors["evals"].dtype == torch.float64 and tensors["mass"].shape == (2562,)
    assert ops.to_torch()["evals"].dtype == torch.float32


def test_eigenpairs_retry_strategy(monkeypatch):
    mesh = load_mesh(trimesh.creation.icosphere(subdivisions=2))
    L, mass = laplacian(mesh)
    reference, _ = laplacian_eigenpairs(L, mass, 6)
    calls = []

    def failing(*args, **kwargs):
        calls.append(args[3])
        raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(operators_module, "_sparse_eigsh", failing)
    monkeypatch.setattr(operators_module, "_mixed_precision_eigsh", failing)
    evals, evecs = laplacian_eigenpairs(L, mass, 6)  # dense fallback (N = 162)
    assert len(calls) == 4 and calls[2] == pytest.approx(1e3 * calls[1])
    np.testing.assert_allclose(evals, reference, atol=1e-8)
    gram = evecs.T @ (mass[:, None] * evecs)
    np.testing.assert_allclose(gram, np.eye(6), atol=1e-10)
    monkeypatch.setattr(operators_module, "DENSE_FALLBACK_MAX_VERTICES", 10)
    with pytest.raises(SolverError, match="eigensolver failed for 6 eigenpairs.*singular"):
        laplacian_eigenpairs(L, mass, 6)


def test_mixed_precision_falls_back_to_double_when_its_check_fails(monkeypatch, caplog):
    mesh = load_mesh(trimesh.creation.icosphere(subdivisions=3))
    L, mass = laplacian(mesh)
    double, _ = laplacian_eigenpairs(L, mass, 10, precision="double")
    monkeypatch.setattr(operators_module, "MIXED_PRECISION_AGREEMENT", 0.0)
    with caplog.at_level("INFO", logger="unispec_torch.mesh.operators"):
        evals, _ = laplacian_eigenpairs(L, mass, 10)
    assert "mixed-precision eigenpairs rejected" in caplog.text
    np.testing.assert_array_equal(evals, double)
    with pytest.raises(ConfigError, match="precision must be 'mixed' or 'double'"):
        laplacian_eigenpairs(L, mass, 10, precision="half")


@pytest.fixture(scope="module")
def camel_ops(shared_data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        mesh = load_mesh(shared_data / "camel_gallop" / "camel-gallop-01.off")
    return mesh, compute_operators(mesh, k=30)


def test_camel_operators_finite_with_one_zero_eigenvalue(camel_ops):
    mesh, ops = camel_ops
    assert ops.num_components == 1
    assert np.isfinite(ops.stiffness.data).all() and (ops.mass > 0).all()
    assert np.isfinite(ops.evecs).all()
    assert ops.evals[0] == 0.0 and ops.evals[1] > 1e-6 * ops.evals[-1]
    assert _m_orthonormality_error(ops) < 1e-8


def test_mixed_precision_equals_double_on_a_real_mesh(camel_ops):
    mesh, ops = camel_ops  # mixed precision (the default)
    L, mass = ops.stiffness, ops.mass
    evals, evecs = laplacian_eigenpairs(L, mass, 30, precision="double")
    np.testing.assert_allclose(ops.evals, evals, rtol=0, atol=1e-8 * evals[-1])
    # the same subspaces: the first 20 mixed vectors lie in the span of the first 25 double ones
    overlap = ops.evecs[:, :20].T @ (mass[:, None] * evecs[:, :25])
    np.testing.assert_allclose(np.linalg.svd(overlap, compute_uv=False), 1.0, atol=1e-8)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cat0", "michael1"])
def test_tosca_operators_finite_and_m_orthonormal(shared_data, name):
    mesh = load_mesh(shared_data / "tosca" / f"{name}.off")
    ops = compute_operators(mesh, k=20)
    assert np.isfinite(ops.stiffness.data).all() and (ops.mass > 0).all()
    assert ops.evals[0] == 0.0 and (ops.evals[1:] > 0).all()
    assert _m_orthonormality_error(ops) < 1e-8
    assert ops.mass.sum() == pytest.approx(mesh.area, rel=0.01)


def test_spectrum_independent_of_vertex_order():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    v = sphere.vertices * [1.0, 0.8, 1.6]  # no degenerate eigenvalues
    mesh = load_mesh((v, sphere.faces))
    perm = np.random.default_rng(2).permutation(mesh.num_vertices)
    shuffled = load_mesh((v[perm], np.argsort(perm)[sphere.faces]))
    a = compute_operators(mesh, k=12)
    b = compute_operators(shuffled, k=12)
    np.testing.assert_allclose(a.evals, b.evals, rtol=1e-9, atol=1e-12)
    # eigenvectors agree up to sign once mapped back through the permutation
    overlap = np.abs(np.sum(a.evecs[perm] * b.evecs * b.mass[:, None], axis=0))
    np.testing.assert_allclose(overlap[1:], 1.0, atol=1e-6)
