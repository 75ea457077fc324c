"""Tests of :mod:`unispec_torch.dense` (sparse matches -> dense vertex-to-vertex map)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from unispec_torch.dense import (
    DenseCorrespondence,
    cell_nearest_neighbor,
    dense_correspondence,
    dense_geodesic_errors,
    descriptor_disagreement,
    graph_nearest_neighbor,
    landmark_functional_map,
    landmark_heat_kernels,
    nearest_neighbor,
    normalize_eigenbasis,
    pointwise_functional_map,
    precise_map,
    soft_to_landmarks,
    spectral_transfer,
    vertex_neighbors,
    zoomout,
)
from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.mesh import GeodesicSolver, compute_operators, load_mesh
from unispec_torch.mesh.synthetic import synthetic_pair


@pytest.fixture(scope="module")
def synthetic():
    """One synthetic mesh, its operators (float64) and a seeded permutation of its vertices."""
    mesh, _ = synthetic_pair(0, resolution=1)
    ops = compute_operators(mesh, k=40).to_torch(torch.float64)
    perm = torch.randperm(mesh.num_vertices, generator=torch.Generator().manual_seed(3))
    return mesh, ops, perm


def _permuted_target(mesh, ops, perm):
    """Target = the source with vertices reordered: target vertex j is source vertex perm[j]."""
    inverse = torch.argsort(perm)
    faces_t = inverse.numpy()[mesh.faces]
    return ops["evals"], ops["evecs"][perm], ops["mass"][perm], faces_t, inverse


def _pair_bases(ops, evals_t, evecs_t, mass_t):
    """The six spectral arguments of the dense functions: the source's, then the target's."""
    return ops["evals"], ops["evecs"], ops["mass"], evals_t, evecs_t, mass_t


def test_nearest_neighbor_chunked_equals_unchunked_on_mesh(synthetic):
    _, ops, perm = synthetic
    query = ops["evecs"][:, 1:12] + 1e-3 * torch.randn(
        ops["evecs"].shape[0], 11, generator=torch.Generator().manual_seed(0), dtype=torch.float64
    )
    reference = ops["evecs"][perm][:, 1:12]
    whole = nearest_neighbor(query, reference, chunk_size=query.shape[0])
    brute = torch.cdist(query, reference).argmin(1)
    assert torch.equal(whole, brute)
    for chunk in (7, 100, 1000):
        assert torch.equal(nearest_neighbor(query, reference, chunk_size=chunk), whole)
    assert torch.equal(nearest_neighbor(query[:50], reference, chunk_size=1), whole[:50])
    # the block bound alone decides the chunking too
    assert torch.equal(nearest_neighbor(query, reference, max_block=5 * reference.shape[0]), whole)
    index, dist = nearest_neighbor(query, reference, chunk_size=13, return_distance=True)
    assert torch.equal(index, whole)
    expected = ((query - reference[whole]) ** 2).sum(1)
    assert torch.allclose(dist, expected, atol=1e-12)


def test_nearest_neighbor_float32_and_bad_inputs():
    ref = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    assert nearest_neighbor(torch.tensor([[0.9, 0.1], [0.1, 1.5]]), ref).tolist() == [1, 2]
    with pytest.raises(TensorError, match="columns"):
        nearest_neighbor(torch.zeros(2, 3), ref)
    with pytest.raises(TensorError, match="NaN"):
        nearest_neighbor(torch.tensor([[float("nan"), 0.0]]), ref)
    with pytest.raises(TensorError, match="float32 or float64"):
        nearest_neighbor(torch.zeros(2, 2, dtype=torch.long), ref)
    with pytest.raises(TensorError, match="empty"):
        nearest_neighbor(torch.zeros(2, 2), torch.zeros(0, 2))
    with pytest.raises(ConfigError, match="chunk_size"):
        nearest_neighbor(torch.zeros(2, 2), ref, chunk_size=0)
    with pytest.raises(TensorError, match="float64"):
        nearest_neighbor(torch.zeros(2, 2, dtype=torch.float64), ref)


def test_exact_recovery_of_a_vertex_permutation(synthetic):
    mesh, ops, perm = synthetic
    evals_t, evecs_t, mass_t, faces_t, inverse = _permuted_target(mesh, ops, perm)
    n = mesh.num_vertices
    landmarks = torch.randperm(n, generator=torch.Generator().manual_seed(1))[:120]
    for search in ("exact", "cells"):
        result = dense_correspondence(
            *_pair_bases(ops, evals_t, evecs_t, mass_t),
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
    evals_t, evecs_t, mass_t, faces_t, inverse = _permuted_target(mesh, ops, perm)
    n = mesh.num_vertices
    gen = torch.Generator().manual_seed(2)
    landmarks = torch.randperm(n, generator=gen)[:150]
    matches = inverse[landmarks].clone()
    wrong = torch.arange(0, 150, 10)
    matches[wrong] = torch.randint(0, n, (len(wrong),), generator=gen)
    result = dense_correspondence(
        *_pair_bases(ops, evals_t, evecs_t, mass_t),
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


def test_module_equals_functional_and_scale_invariance(synthetic):
    mesh, ops, perm = synthetic
    evals_t, evecs_t, mass_t, faces_t, inverse = _permuted_target(mesh, ops, perm)
    landmarks = torch.arange(0, mesh.num_vertices, 9)
    module = DenseCorrespondence(final_size=30, num_subset=400, bijective=False)
    a = module(
        *_pair_bases(ops, evals_t, evecs_t, mass_t),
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


@pytest.mark.parametrize("coarse", [None, "lap", "sinkhorn"])
def test_zoomout_fixes_a_rough_initial_map(synthetic, coarse):
    """A map fitted on 8-dimensional landmarks only, then upsampled: close to the identity."""
    mesh, ops, perm = synthetic
    evals, evecs, mass = normalize_eigenbasis(ops["evals"], ops["evecs"], ops["mass"])
    evecs_t = evecs[perm]
    inverse = torch.argsort(perm)
    landmarks = torch.arange(0, mesh.num_vertices, 25)
    C0, _ = landmark_functional_map(
        evals, evecs, evals, evecs_t, landmarks, inverse[landmarks], size=8
    )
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


def test_graph_search_finds_the_exact_neighbour_from_a_nearby_start(synthetic):
    mesh, ops, perm = synthetic
    n = mesh.num_vertices
    reference = ops["evecs"][:, :20]
    neighbors = vertex_neighbors(mesh.faces, n)
    assert neighbors.shape[0] == n and bool((neighbors[:, 0] >= 0).all())
    # started one ring away the answer is one move away; two rings away nearly always found
    one_ring = neighbors[:, 0]
    found = graph_nearest_neighbor(reference, reference, neighbors, one_ring)
    assert torch.equal(found, torch.arange(n))
    start = neighbors[one_ring, 0]
    found = graph_nearest_neighbor(reference, reference, neighbors, start)
    assert (found == torch.arange(n)).double().mean() > 0.85
    # a far start gives a local minimum, never worse than the start
    far = torch.zeros(n, dtype=torch.long)
    found = graph_nearest_neighbor(reference, reference, neighbors, far)
    gain = ((reference[found] - reference) ** 2).sum(1) <= ((reference[far] - reference) ** 2).sum(
        1
    )
    assert bool(gain.all())
    with pytest.raises(TensorError, match="start"):
        graph_nearest_neighbor(reference, reference, neighbors, start[:-1])


def test_precise_map_recovers_points_inside_triangles(synthetic):
    mesh, ops, _ = synthetic
    reference = ops["evecs"][:, :15]
    faces = torch.as_tensor(mesh.faces)
    gen = torch.Generator().manual_seed(0)
    pick = torch.randperm(len(faces), generator=gen)[:200]
    bary = torch.rand(200, 3, generator=gen, dtype=torch.float64) + 0.05
    bary = bary / bary.sum(1, keepdim=True)
    query = torch.einsum("pc,pck->pk", bary, reference[faces[pick]])
    nearest = faces[pick][torch.arange(200), bary.argmax(1)]
    face, found = precise_map(query, reference, mesh.faces, nearest)
    point = torch.einsum("pc,pck->pk", found, reference[faces[face]])
    assert torch.allclose(point, query, atol=1e-9)
    assert bool((found >= -1e-12).all()) and torch.allclose(
        found.sum(1), torch.ones(200, dtype=torch.float64)
    )
    assert (face == pick).double().mean() > 0.95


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


def test_dense_geodesic_errors_against_full_rows(synthetic):
    mesh, _, _ = synthetic
    solver = GeodesicSolver(mesh, method="dijkstra")
    rng = np.random.default_rng(0)
    gt = rng.integers(0, mesh.num_vertices, mesh.num_vertices)
    pm = rng.integers(0, mesh.num_vertices, mesh.num_vertices)
    sym = rng.permutation(mesh.num_vertices)
    out = dense_geodesic_errors(solver, pm, gt, 2.0, symmetry=sym, chunk_size=17)
    full = solver.distances(gt)
    expected = full[np.arange(len(gt)), pm] / 2.0
    assert np.allclose(out["errors"], expected)
    mirrored = full[np.arange(len(gt)), sym[pm]] / 2.0
    eligible = full[np.arange(len(gt)), sym[gt]] / 2.0 > 0.05
    assert np.array_equal(out["eligible"], eligible)
    assert np.array_equal(out["flipped"], eligible & (mirrored < expected))
    sub = dense_geodesic_errors(solver, pm, gt, 2.0, subset=50, seed=1)
    assert len(sub["vertices"]) == 50 and np.allclose(sub["errors"], expected[sub["vertices"]])


@pytest.mark.slow
def test_real_camel_permuted_copy(shared_data):
    """A real remeshed 5K camel frame against its own shuffled copy: the map is recovered."""
    mesh = load_mesh(shared_data / "camel_gallop" / "camel-gallop-03.off")
    ops = compute_operators(mesh, k=50).to_torch(torch.float32)
    n = mesh.num_vertices
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(5))
    evals_t, evecs_t, mass_t, faces_t, inverse = _permuted_target(mesh, ops, perm)
    landmarks = torch.randperm(n, generator=torch.Generator().manual_seed(6))[:200]
    result = dense_correspondence(
        *_pair_bases(ops, evals_t, evecs_t, mass_t),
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


def test_cell_search_equals_exact_with_all_cells_and_nearly_with_few(synthetic):
    _, ops, perm = synthetic
    _, evecs, _ = normalize_eigenbasis(ops["evals"], ops["evecs"], ops["mass"])
    query = evecs[:, :20] + 0.05 * torch.randn(
        evecs.shape[0], 20, generator=torch.Generator().manual_seed(4), dtype=evecs.dtype
    )
    reference = evecs[perm][:, :20]
    exact = nearest_neighbor(query, reference)
    every = cell_nearest_neighbor(query, reference, num_cells=30, probes=30)
    assert torch.equal(every, exact)
    few = cell_nearest_neighbor(query, reference, num_cells=30, probes=8)
    assert (few == exact).double().mean() > 0.97
    with pytest.raises(ConfigError, match="probes"):
        cell_nearest_neighbor(query, reference, probes=0)


def test_dense_from_match_on_the_synthetic_pair():
    """The matcher's result in, a dense map out, close to the true (identity) map."""
    from unispec_torch.dense import dense_from_match
    from unispec_torch.matcher import ShapeMatcher

    source, target = synthetic_pair(0, resolution=1)
    result = ShapeMatcher(num_samples=60).match(source, target)
    dense = dense_from_match(result, final_size=40)
    assert dense.dtype == np.int64 and dense.shape == (source.num_vertices,)
    solver = GeodesicSolver(result.target_mesh, method="dijkstra")
    diameter = solver.distances([0]).max() * 1.0
    errors = dense_geodesic_errors(solver, dense, np.arange(source.num_vertices), diameter)
    assert errors["errors"].mean() < 0.03
    # its own eigenpairs: ZoomOut up to that size
    finer = dense_from_match(result, eigenpairs=60)
    errors = dense_geodesic_errors(solver, finer, np.arange(source.num_vertices), diameter)
    assert errors["errors"].mean() < 0.03
    with pytest.raises(ConfigError, match="eigenpairs"):
        dense_from_match(result, eigenpairs=0)
    with pytest.raises(ConfigError, match="unknown option|unexpected|search"):
        dense_from_match(result, search="nope")


def test_spectral_transfer_on_a_permuted_copy(synthetic):
    """Exact landmarks on every 4th vertex recover the permutation both ways; 10 % wrong and
    4 % unmatched (-1, ignored) landmarks still give > 90 %; a fit on 300 sampled vertices
    lands within 2.5 mean edge lengths; bad input raises."""
    mesh, ops, perm = synthetic
    evals_t, evecs_t, mass_t, _, inverse = _permuted_target(mesh, ops, perm)
    bases = _pair_bases(ops, evals_t, evecs_t, mass_t)
    n = mesh.num_vertices
    marks = torch.arange(0, n, 4)
    queries = torch.arange(0, n, 3)

    def run(targets, num_subset):
        fwd, back = spectral_transfer(
            *bases, marks, targets, queries, inverse[queries], size=40, num_subset=num_subset
        )
        assert fwd.shape == queries.shape and back.shape == queries.shape
        return perm[fwd], back  # both as source vertices

    for found in run(inverse[marks], n):
        assert torch.equal(found, queries)
    noisy = inverse[marks].clone()
    noisy[::10] = noisy.flip(0)[::10]
    noisy[1::25] = -1
    for found in run(noisy, n):
        assert (found == queries).float().mean() > 0.9
    # subsets: each vertex can only reach the subset's spacing (about 1.7 edges here)
    pos = torch.as_tensor(mesh.vertices)
    edge = (pos[mesh.faces[:, 0]] - pos[mesh.faces[:, 1]]).norm(dim=1).mean()
    for found in run(inverse[marks], 300):
        off = (pos[found] - pos[queries]).norm(dim=1) / edge
        assert (off < 2.5).float().mean() > 0.95, off.quantile(0.95)
    with pytest.raises(TensorError, match="at least 3"):
        spectral_transfer(*bases, marks[:2], inverse[marks[:2]], queries, queries)
    with pytest.raises(TensorError, match="source_queries"):
        spectral_transfer(*bases, marks, inverse[marks], queries + n, queries)
    with pytest.raises(ConfigError, match="size"):
        spectral_transfer(*bases, marks, inverse[marks], queries, queries, size=0)
    with pytest.raises(ConfigError, match="landmark_weight"):
        spectral_transfer(
            *bases, marks, inverse[marks], queries, queries, landmark_weight=float("nan")
        )
    # forward onto a subset of candidates: the true image where it is a candidate, else a
    # candidate; global indices either way
    candidates = inverse[torch.arange(0, n, 2)]
    fwd, _ = spectral_transfer(
        *bases, marks, inverse[marks], queries, queries, size=40, forward_candidates=candidates
    )
    assert torch.isin(fwd, candidates).all()
    even = queries % 2 == 0
    assert torch.equal(perm[fwd[even]], queries[even])
    with pytest.raises(TensorError, match="forward_candidates"):
        spectral_transfer(
            *bases, marks, inverse[marks], queries, queries, forward_candidates=candidates + n
        )


def test_descriptor_disagreement_ranks_the_true_map_first(synthetic):
    """The permuted copy: the exact landmarks keep a descriptor (disagreement ~0), shuffled
    landmarks do not, a negated descriptor reads ~2; bad descriptors raise."""
    mesh, ops, perm = synthetic
    evals_t, evecs_t, mass_t, _, inverse = _permuted_target(mesh, ops, perm)
    bases = _pair_bases(ops, evals_t, evecs_t, mass_t)
    n = mesh.num_vertices
    pos = torch.as_tensor(mesh.vertices)
    f_s = pos[:, 0] + 0.3 * pos[:, 1] ** 2  # any smooth, non-symmetric field
    f_t = f_s[perm]  # the same field on the permuted copy
    marks = torch.arange(0, n, 4)
    kw = dict(num_queries=300, num_candidates=n, size=30)
    right = descriptor_disagreement(*bases, marks, inverse[marks], f_s, f_t, **kw)
    shuffled = inverse[marks][
        torch.randperm(len(marks), generator=torch.Generator().manual_seed(0))
    ]
    wrong = descriptor_disagreement(*bases, marks, shuffled, f_s, f_t, **kw)
    assert right < 0.01 and wrong > 0.5
    assert descriptor_disagreement(*bases, marks, inverse[marks], f_s, -f_t, **kw) > 1.9
    # a constant descriptor (a flat shape's curvature) says nothing: no correlation
    flat = torch.zeros_like(f_s)
    assert descriptor_disagreement(*bases, marks, inverse[marks], flat, flat, **kw) == 1.0
    with pytest.raises(TensorError, match="descriptor_t"):
        descriptor_disagreement(*bases, marks, inverse[marks], f_s, f_t[:-1], **kw)
    bad = f_s.clone()
    bad[3] = float("nan")
    with pytest.raises(TensorError, match="NaN"):
        descriptor_disagreement(*bases, marks, inverse[marks], bad, f_t, **kw)
    with pytest.raises(ConfigError, match="num_queries"):
        descriptor_disagreement(*bases, marks, inverse[marks], f_s, f_t, num_queries=0)
