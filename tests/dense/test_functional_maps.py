"""Tests of :mod:`unispec_torch.dense.landmarks` and :mod:`unispec_torch.dense.zoomout`."""

from __future__ import annotations

import pytest
import torch

from unispec_torch.dense import (
    landmark_functional_map,
    landmark_heat_kernels,
    nearest_neighbor,
    normalize_eigenbasis,
    pointwise_functional_map,
    zoomout,
)
from unispec_torch.errors import ConfigError, TensorError


def _rough_start(synthetic):
    """Unit-area bases of the synthetic pair and a functional map fitted on 8-dimensional
    landmarks only: ``(mesh, perm, inverse, evecs, evecs_t, C0)``."""
    mesh, ops, perm = synthetic
    evals, evecs, mass = normalize_eigenbasis(ops["evals"], ops["evecs"], ops["mass"])
    evecs_t = evecs[perm]
    inverse = torch.argsort(perm)
    landmarks = torch.arange(0, mesh.num_vertices, 25)
    C0, _ = landmark_functional_map(
        evals, evecs, evals, evecs_t, landmarks, inverse[landmarks], size=8
    )
    return mesh, perm, inverse, evecs, evecs_t, C0


@pytest.mark.parametrize("coarse", [None, "lap", "sinkhorn"])
def test_zoomout_fixes_a_rough_initial_map(synthetic, coarse):
    """A map fitted on 8-dimensional landmarks only, then upsampled: close to the identity."""
    mesh, perm, inverse, evecs, evecs_t, C0 = _rough_start(synthetic)
    sub_s = torch.arange(0, mesh.num_vertices, 3)
    sub_t = inverse[sub_s]
    C = zoomout(
        evecs,
        evecs_t,
        C0,
        final_size=30,
        step=2,
        source_subset=sub_s,
        target_subset=sub_t,
        coarse_assignment=coarse,
        bijective=True,
    )
    # same shape: C is the identity up to eigenvector signs (and rotations in eigenspaces)
    orth = C.T @ C
    assert torch.allclose(orth, torch.eye(30, dtype=C.dtype), atol=0.15)
    point_map = nearest_neighbor(evecs[:, :30] @ C, evecs_t[:, :30])
    assert (perm[point_map] == torch.arange(mesh.num_vertices)).double().mean() > 0.97


def test_zoomout_fine_step_schedule(synthetic, monkeypatch):
    """Coarser steps from ``fine_from`` on: the same final size and map quality, the plain
    schedule when the fine step equals the step, and both-or-neither arguments."""
    mesh, perm, inverse, evecs, evecs_t, C0 = _rough_start(synthetic)
    plain = zoomout(evecs, evecs_t, C0, final_size=30, step=2)
    same = zoomout(evecs, evecs_t, C0, final_size=30, step=2, fine_step=2, fine_from=16)
    torch.testing.assert_close(same, plain, rtol=0, atol=0)
    import importlib

    # the package re-exports the function under the module's name
    zoomout_module = importlib.import_module("unispec_torch.dense.zoomout")

    sizes = []
    fit = zoomout_module._pointwise_functional_map

    def counted(phi_s, phi_t, *args):
        sizes.append(phi_s.shape[1])
        return fit(phi_s, phi_t, *args)

    monkeypatch.setattr(zoomout_module, "_pointwise_functional_map", counted)
    coarse = zoomout(evecs, evecs_t, C0, final_size=30, step=2, fine_step=5, fine_from=16)
    assert sizes == [10, 12, 14, 16, 21, 26, 30, 30]  # step 2 up to 16, then 5
    assert coarse.shape == (30, 30)
    point_map = nearest_neighbor(evecs[:, :30] @ coarse, evecs_t[:, :30])
    assert (perm[point_map] == torch.arange(mesh.num_vertices)).double().mean() > 0.97
    for bad in (dict(fine_step=4), dict(fine_from=10), dict(fine_step=0, fine_from=10)):
        with pytest.raises(ConfigError, match="fine_"):
            zoomout(evecs, evecs_t, C0, final_size=30, step=2, **bad)


def test_landmark_heat_kernels_formula_rows_and_errors(synthetic):
    _, ops, _ = synthetic
    evals, evecs, _ = normalize_eigenbasis(ops["evals"], ops["evecs"], ops["mass"])
    landmarks = torch.tensor([3, 50, 400])
    t = 2.0 / float(evals[-1])
    h = landmark_heat_kernels(evals, evecs, landmarks, t, size=30)
    expected = evecs[:, :30] @ torch.diag(torch.exp(-evals[:30] * t)) @ evecs[landmarks, :30].T
    assert h.shape == (evecs.shape[0], 3)
    assert torch.allclose(h, expected, atol=1e-12)
    # the kernel peaks at its centre (up to the truncation), and rows / weights select
    centre = h[landmarks, torch.arange(3)]
    assert bool((centre > 0.8 * h.amax(0)).all()) and bool((centre > 10 * h.mean(0).abs()).all())
    rows = torch.tensor([5, 3])
    w = torch.tensor([1.0, 2.0, 0.5], dtype=evals.dtype)
    hw = landmark_heat_kernels(evals, evecs, landmarks, t, size=30, rows=rows, weights=w)
    assert torch.allclose(hw, expected[rows] * w, atol=1e-12)
    with pytest.raises(ConfigError, match="time"):
        landmark_heat_kernels(evals, evecs, landmarks, 0.0)
    with pytest.raises(TensorError, match="landmarks"):
        landmark_heat_kernels(evals, evecs, torch.tensor([evecs.shape[0]]), t)


def test_landmark_guidance_rescues_a_wrong_initial_map(synthetic):
    """Plain ZoomOut is a local descent: from a map with flipped eigenvector signs it stays
    wrong; with the landmarks' heat kernels in its nearest-neighbour steps it recovers."""
    mesh, ops, perm = synthetic
    evals, evecs, _ = normalize_eigenbasis(ops["evals"], ops["evecs"], ops["mass"])
    evecs_t = evecs[perm]
    inverse = torch.argsort(perm)
    landmarks = torch.arange(0, mesh.num_vertices, 20)
    signs = torch.ones(8, dtype=evecs.dtype)
    signs[[1, 2, 4]] = -1.0  # a wrong initial map: three basis functions flipped
    C0 = torch.diag(signs)
    truth = torch.arange(mesh.num_vertices)

    def accuracy(**guide):
        C = zoomout(evecs, evecs_t, C0, final_size=30, step=2, bijective=True, **guide)
        point_map = nearest_neighbor(evecs[:, :30] @ C, evecs_t[:, :30])
        return float((perm[point_map] == truth).double().mean())

    plain = accuracy()
    guided = accuracy(
        evals_s=evals,
        evals_t=evals,
        landmarks=(landmarks, inverse[landmarks]),
        landmark_weight=1.0,
    )
    assert plain < 0.5
    assert guided > 0.95
    with pytest.raises(ConfigError, match="evals"):
        zoomout(evecs, evecs_t, C0, final_size=30, landmarks=(landmarks, landmarks))
    guided = dict(final_size=30, evals_s=evals, evals_t=evals, landmarks=(landmarks, landmarks))
    with pytest.raises(ConfigError, match="landmark_release"):
        zoomout(evecs, evecs_t, C0, **guided, landmark_release=0.0)
    with pytest.raises(TensorError, match="landmarks"):
        zoomout(evecs, evecs_t, C0, **{**guided, "landmarks": (landmarks, landmarks[:3])})


def test_descriptor_guidance_rescues_a_wrong_initial_map(synthetic):
    """Descriptors that tell the vertices apart (here the coordinates, the shape being matched
    to a permutation of itself) pull every level towards them, as the landmarks do."""
    import torch.nn.functional as F

    mesh, ops, perm = synthetic
    _, evecs, _ = normalize_eigenbasis(ops["evals"], ops["evecs"], ops["mass"])
    evecs_t = evecs[perm]
    signs = torch.ones(8, dtype=evecs.dtype)
    signs[[1, 2, 4]] = -1.0
    C0 = torch.diag(signs)
    xyz = torch.as_tensor(mesh.vertices, dtype=evecs.dtype)
    xyz = F.normalize(xyz - xyz.mean(0), dim=1)
    truth = torch.arange(mesh.num_vertices)

    def accuracy(**guide):
        C = zoomout(evecs, evecs_t, C0, final_size=30, step=2, bijective=True, **guide)
        point_map = nearest_neighbor(evecs[:, :30] @ C, evecs_t[:, :30])
        return float((perm[point_map] == truth).double().mean())

    assert accuracy() < 0.5
    assert accuracy(descriptors=(xyz, xyz[perm]), descriptor_weight=4.0) > 0.95
    assert accuracy(descriptors=(xyz, xyz[perm]), descriptor_weight=4.0,
                    coarse_assignment="lap") > 0.95
    with pytest.raises(TensorError, match="one row per vertex"):
        zoomout(evecs, evecs_t, C0, final_size=30, descriptors=(xyz[:-1], xyz))
    with pytest.raises(ConfigError, match="descriptor_weight"):
        zoomout(evecs, evecs_t, C0, final_size=30, descriptors=(xyz, xyz),
                descriptor_weight=float("nan"))


def test_pointwise_functional_map_of_identity_is_identity(synthetic):
    _, ops, _ = synthetic
    _, evecs, mass = normalize_eigenbasis(ops["evals"], ops["evecs"], ops["mass"])
    idx = torch.arange(evecs.shape[0])
    C = pointwise_functional_map(evecs[:, :20], evecs[:, :20], idx, idx, weights=mass)
    assert torch.allclose(C, torch.eye(20, dtype=C.dtype), atol=1e-8)
    with pytest.raises(TensorError, match="same non-zero length"):
        pointwise_functional_map(evecs, evecs, idx, idx[:-1])
    with pytest.raises(TensorError, match="outside"):
        pointwise_functional_map(evecs, evecs, idx, idx + 1)
    with pytest.raises(TensorError, match="weights"):
        pointwise_functional_map(evecs, evecs, idx, idx, weights=-mass)
