"""Tests of unispec_torch.mesh.curvature: vertex and diffused mean curvature."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.mesh import TriMesh, compute_operators
from unispec_torch.mesh.curvature import diffused_mean_curvature, vertex_mean_curvature


@pytest.fixture(scope="module")
def sphere():
    s = trimesh.creation.icosphere(subdivisions=4, radius=2.0)
    mesh = TriMesh(s.vertices, s.faces)
    return mesh, compute_operators(mesh, k=4)


def test_sphere_has_mean_curvature_one_over_radius(sphere):
    mesh, op = sphere
    H = vertex_mean_curvature(mesh.vertices, mesh.faces, op.stiffness, op.mass)
    # the 12 valence-5 vertices of an icosphere read about 15% high; the rest within 0.5%
    assert np.mean(np.abs(H - 0.5) < 0.0025) > 0.99 and np.all(np.abs(H - 0.5) < 0.08)
    flipped = vertex_mean_curvature(mesh.vertices, mesh.faces[:, ::-1], op.stiffness, op.mass)
    np.testing.assert_allclose(flipped, -H)  # the sign follows the winding
    h = diffused_mean_curvature(mesh.vertices, mesh.faces, op.stiffness, op.mass, 0.05, 10.0)
    np.testing.assert_allclose(h, 5.0, rtol=0.02)  # 1/R times the length unit


def test_diffusion_keeps_the_mean_and_smooths_a_bump():
    """A plane with one raised vertex: the spike spreads, and its mass-weighted total stays."""
    n = 21
    xs, ys = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    V = np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], 1)
    V[n * n // 2, 2] = 0.05
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    F = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )
    mesh = TriMesh(V, F)
    op = compute_operators(mesh, k=4, method="cotan")
    raw = vertex_mean_curvature(mesh.vertices, mesh.faces, op.stiffness, op.mass)
    smooth = diffused_mean_curvature(mesh.vertices, mesh.faces, op.stiffness, op.mass, 0.1, 1.0)
    mass = np.asarray(op.mass)
    np.testing.assert_allclose((mass * smooth).sum(), (mass * raw).sum(), rtol=1e-8, atol=1e-10)
    assert np.abs(smooth).max() < 0.2 * np.abs(raw).max()


def test_bad_input_is_rejected(sphere):
    mesh, op = sphere
    with pytest.raises(TensorError, match="mass"):
        vertex_mean_curvature(mesh.vertices, mesh.faces, op.stiffness, op.mass[:5])
    with pytest.raises(TensorError, match="vertices"):
        vertex_mean_curvature(mesh.vertices[:, :2], mesh.faces, op.stiffness, op.mass)
    bad = mesh.vertices.copy()
    bad[3, 1] = np.nan
    with pytest.raises(TensorError, match="NaN"):
        vertex_mean_curvature(bad, mesh.faces, op.stiffness, op.mass)
    with pytest.raises(TensorError, match="faces index"):
        vertex_mean_curvature(mesh.vertices, mesh.faces + 1, op.stiffness, op.mass)
    for scale, length in ((0.0, 1.0), (0.1, float("nan")), (-1.0, 1.0)):
        with pytest.raises(ConfigError):
            diffused_mean_curvature(mesh.vertices, mesh.faces, op.stiffness, op.mass, scale, length)
