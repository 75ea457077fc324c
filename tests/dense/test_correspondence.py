"""Tests of :mod:`unispec_torch.dense.correspondence` and its module (matches -> dense map)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.dense.helpers import pair_bases_of, permuted_target
from unispec_torch.dense import (
    DenseCorrespondence,
    dense_correspondence,
    soft_to_landmarks,
    vertex_neighbors,
    zoomout,
)
from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.mesh import compute_operators, load_mesh


def test_exact_recovery_of_a_vertex_permutation(synthetic):
    mesh, ops, perm = synthetic
    evals_t, evecs_t, mass_t, faces_t, inverse = permuted_target(mesh, ops, perm)
    n = mesh.num_vertices
    landmarks = torch.randperm(n, generator=torch.Generator().manual_seed(1))[:120]
    for search in ("exact", "cells"):
        result = dense_correspondence(
            *pair_bases_of(ops, evals_t, evecs_t, mass_t),
            landmarks,
            inverse[landmarks],
            faces_t=faces_t,
            final_size=30,
            num_subset=n,
            step=5,
            search=search,
            inverse=True,
        )
        assert result.point_map.dtype == torch.long and result.point_map.shape == (n,)
        # target vertex point_map[i] is source vertex perm[point_map[i]]: must be i itself
        assert torch.equal(perm[result.point_map], torch.arange(n)), search
        assert torch.equal(result.inverse_map, perm), search
        assert result.functional_map.shape == (30, 30)


def test_recovery_with_noisy_and_wrong_matches(synthetic):
    """10% of the landmarks wrong: the robust fit and ZoomOut still recover nearly all."""
    mesh, ops, perm = synthetic
    evals_t, evecs_t, mass_t, faces_t, inverse = permuted_target(mesh, ops, perm)
    n = mesh.num_vertices
    gen = torch.Generator().manual_seed(2)
    landmarks = torch.randperm(n, generator=gen)[:150]
    matches = inverse[landmarks].clone()
    wrong = torch.arange(0, 150, 10)
    matches[wrong] = torch.randint(0, n, (len(wrong),), generator=gen)
    result = dense_correspondence(
        *pair_bases_of(ops, evals_t, evecs_t, mass_t),
        landmarks,
        matches,
        faces_t=faces_t,
        final_size=30,
        num_subset=800,
        step=5,
    )
    # 800 subset vertices fix C up to about a ring: most vertices exact, the rest next to it
    assert (perm[result.point_map] == torch.arange(n)).double().mean() > 0.6
    vertices = torch.as_tensor(mesh.vertices)
    error = (vertices[perm[result.point_map]] - vertices).norm(dim=1) / mesh.area**0.5
    assert error.mean() < 0.015 and error.max() < 0.15
    # the robust weights single out the wrong landmarks
    weights = result.landmark_weights
    right = torch.ones(150, dtype=torch.bool)
    right[wrong] = False
    assert weights[wrong].mean() < 0.5 * weights[right].mean()


def test_descriptors_join_the_final_search(synthetic):
    """Few landmarks and a small subset leave the spectral map a ring off on many vertices;
    descriptors that tell the vertices apart (radial features of the positions) pull the final
    search onto the right vertex, and bad descriptor inputs are refused by name."""
    mesh, ops, perm = synthetic
    evals_t, evecs_t, mass_t, faces_t, inverse = permuted_target(mesh, ops, perm)
    n = mesh.num_vertices
    landmarks = torch.randperm(n, generator=torch.Generator().manual_seed(3))[:60]
    vertices = torch.as_tensor(mesh.vertices)
    centres = vertices[torch.randperm(n, generator=torch.Generator().manual_seed(4))[:24]]
    radial = torch.exp(-torch.cdist(vertices, centres) ** 2 / (0.05 * mesh.area))
    options = dict(final_size=20, num_subset=300, step=5)
    bases = pair_bases_of(ops, evals_t, evecs_t, mass_t)
    spectral = dense_correspondence(*bases, landmarks, inverse[landmarks], **options)
    fused = dense_correspondence(*bases, landmarks, inverse[landmarks],
                                 descriptors=(radial, radial[perm]), **options)
    exact = torch.arange(n)
    hit_spectral = (perm[spectral.point_map] == exact).double().mean()
    hit_fused = (perm[fused.point_map] == exact).double().mean()
    assert hit_fused > 0.93 and hit_fused > hit_spectral + 0.05  # 0.85 -> 0.95 here
    with pytest.raises(TensorError, match=r"descriptors\[1\] must have one row per vertex"):
        dense_correspondence(*bases, landmarks, inverse[landmarks],
                             descriptors=(radial, radial[:-1]), **options)
    with pytest.raises(TensorError, match=r"descriptors\[0\]"):
        bad = radial.clone()
        bad[0, 0] = float("nan")
        dense_correspondence(*bases, landmarks, inverse[landmarks],
                             descriptors=(bad, radial[perm]), **options)
    with pytest.raises(ConfigError, match="descriptor_weight"):
        dense_correspondence(*bases, landmarks, inverse[landmarks],
                             descriptors=(radial, radial[perm]), descriptor_weight=0, **options)
    with pytest.raises(ConfigError, match="pair"):
        dense_correspondence(*bases, landmarks, inverse[landmarks], descriptors=radial,
                             **options)
    with pytest.raises(TensorError, match="same number of channels"):
        dense_correspondence(*bases, landmarks, inverse[landmarks],
                             descriptors=(radial, radial[perm, :5]), **options)
    for weight in (float("inf"), True, torch.tensor(2.0)):
        with pytest.raises(ConfigError, match="descriptor_weight"):
            dense_correspondence(*bases, landmarks, inverse[landmarks], descriptor_weight=weight,
                                 descriptors=(radial, radial[perm]), **options)
    # numpy scalars (what a config may hold) are fine; the cell search takes the descriptors too
    cells = dense_correspondence(*bases, landmarks, inverse[landmarks], search="cells",
                                 descriptors=(radial, radial[perm]),
                                 descriptor_weight=np.float32(2.0), **options)
    assert (perm[cells.point_map] == exact).double().mean() > hit_spectral


def test_module_equals_functional_and_scale_invariance(synthetic):
    mesh, ops, perm = synthetic
    evals_t, evecs_t, mass_t, faces_t, inverse = permuted_target(mesh, ops, perm)
    landmarks = torch.arange(0, mesh.num_vertices, 9)
    module = DenseCorrespondence(final_size=30, num_subset=400, bijective=False)
    a = module(
        *pair_bases_of(ops, evals_t, evecs_t, mass_t),
        landmarks,
        inverse[landmarks],
    )
    # the target scaled by 3 (area x9): evals / 9, evecs / 3, mass x 9, same map
    b = dense_correspondence(
        ops["evals"],
        ops["evecs"],
        ops["mass"],
        evals_t / 9,
        evecs_t / 3,
        mass_t * 9,
        landmarks,
        inverse[landmarks],
        final_size=30,
        num_subset=400,
        bijective=False,
    )
    assert torch.equal(a.point_map, b.point_map)
    with pytest.raises(ConfigError, match="unknown option"):
        DenseCorrespondence(final_sise=3)


def test_soft_to_landmarks():
    soft = torch.tensor([[0.1, 0.7, 0.2], [0.0, 0.0, 0.0], [0.5, 0.25, 0.25]])
    src, tgt, w = soft_to_landmarks(soft, torch.tensor([10, 11, 12]), torch.tensor([5, 6, 7]))
    assert src.tolist() == [10, 12] and tgt.tolist() == [6, 5]
    assert torch.allclose(w, torch.tensor([0.7, 0.5]))
    src, tgt, w = soft_to_landmarks(
        soft, torch.tensor([10, 11, 12]), torch.tensor([5, 6, 7]), top=2
    )
    assert len(src) == 4
    with pytest.raises(TensorError, match=">= 0"):
        soft_to_landmarks(-soft, torch.arange(3), torch.arange(3))


def test_bad_inputs_raise(synthetic):
    mesh, ops, perm = synthetic
    ev, vec, mass = ops["evals"], ops["evecs"], ops["mass"]
    lm = torch.arange(0, mesh.num_vertices, 10)

    def run(**kw):
        args = dict(
            evals_s=ev,
            evecs_s=vec,
            mass_s=mass,
            evals_t=ev,
            evecs_t=vec,
            mass_t=mass,
            source_indices=lm,
            target_indices=lm,
        )
        args.update(num_subset=200, final_size=20)
        args.update(kw)
        return dense_correspondence(**args)

    bad = vec.clone()
    bad[3, 2] = float("nan")
    with pytest.raises(TensorError, match="NaN"):
        run(evecs_t=bad)
    with pytest.raises(TensorError, match="shape"):
        run(mass_s=mass[:-1])
    with pytest.raises(TensorError, match="> 0"):
        run(mass_t=-mass)
    with pytest.raises(TensorError, match="outside"):
        run(target_indices=lm + mesh.num_vertices)
    with pytest.raises(TensorError, match="entries"):
        run(target_indices=lm[:-1])
    with pytest.raises(TensorError, match="integer"):
        run(source_indices=lm.double())
    with pytest.raises(TensorError, match="at least 3"):
        run(target_indices=torch.full_like(lm, -1))
    with pytest.raises(TensorError, match="float64"):
        run(evecs_t=vec.float())
    with pytest.raises(ConfigError, match="search"):
        run(search="kdtree")
    with pytest.raises(ConfigError, match="faces_t"):
        run(precise=True)
    with pytest.raises(ConfigError, match="final_size"):
        run(final_size=0)
    with pytest.raises(ConfigError, match="smaller"):
        zoomout(vec, vec, torch.eye(20, dtype=vec.dtype), final_size=10)
    with pytest.raises(ConfigError, match="coarse_assignment"):
        zoomout(vec, vec, torch.eye(5, dtype=vec.dtype), final_size=10, coarse_assignment="x")
    # unmatched (-1) sparse matches are ignored, not an error
    targets = lm.clone()
    targets[::2] = -1
    assert run(target_indices=targets).point_map.shape == (mesh.num_vertices,)


@pytest.mark.slow
def test_real_camel_permuted_copy(shared_data):
    """A real remeshed 5K camel frame against its own shuffled copy: the map is recovered."""
    mesh = load_mesh(shared_data / "camel_gallop" / "camel-gallop-03.off")
    ops = compute_operators(mesh, k=50).to_torch(torch.float32)
    n = mesh.num_vertices
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(5))
    evals_t, evecs_t, mass_t, faces_t, inverse = permuted_target(mesh, ops, perm)
    landmarks = torch.randperm(n, generator=torch.Generator().manual_seed(6))[:200]
    result = dense_correspondence(
        *pair_bases_of(ops, evals_t, evecs_t, mass_t),
        landmarks,
        inverse[landmarks],
        faces_t=faces_t,
        final_size=50,
        search="cells",
        precise=True,
    )
    found = perm[result.point_map]
    assert (found == torch.arange(n)).float().mean() > 0.99
    ring = vertex_neighbors(mesh.faces, n)
    near = (found == torch.arange(n)) | (ring[found] == torch.arange(n)[:, None]).any(1)
    assert near.float().mean() > 0.98, near.float().mean()
    assert result.face.shape == (n,) and result.barycentric.shape == (n, 3)
    # the precise point's face touches the chosen vertex
    faces = torch.as_tensor(faces_t)
    assert bool((faces[result.face] == result.point_map[:, None]).any(1).all())
