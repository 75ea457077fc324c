"""Tests of unispec_torch/baselines/jain_zhang.py (exhaustive sign / order alignment)."""

from __future__ import annotations

import math

import pytest
import torch

from tests.baselines.conftest import accuracy, pad
from unispec_torch.baselines.jain_zhang import (
    _KERNEL_CACHE,
    BruteForceAlignment,
    JainZhangCorrespondence,
    alignment_candidates,
    brute_force_alignment,
    chamfer_alignment_costs,
    geodesic_affinity_embedding,
    jain_zhang_correspondence,
    num_alignment_candidates,
)
from unispec_torch.errors import ConfigError, TensorError


def naive_costs(e_s: torch.Tensor, e_t: torch.Tensor) -> torch.Tensor:
    """Reference: one candidate at a time, explicit cdist (one unbatched pair)."""
    _, signs, perms = alignment_candidates(e_s.shape[-1], dtype=e_s.dtype)
    out = []
    for s, p in zip(signs, perms):
        out.append(torch.cdist(e_s, e_t[:, p] * s).pow(2).amin(-1).sum())
    return torch.stack(out)


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5, 6])
def test_candidates_are_all_distinct_signed_permutations(k):
    transforms, signs, perms = alignment_candidates(k, dtype=torch.float64)
    count = num_alignment_candidates(k)
    assert count == 2**k * math.factorial(k)
    assert transforms.shape == (count, k, k)
    eye = torch.eye(k, dtype=torch.float64)
    assert torch.allclose(transforms @ transforms.mT, eye.expand(count, k, k))
    assert torch.unique(transforms.reshape(count, -1), dim=0).shape[0] == count
    # the documented convention: E_T[:, pi] * s == E_T @ T^T
    e = torch.randn(7, k, dtype=torch.float64)
    for i in torch.randint(count, (5,)).tolist():
        assert torch.allclose(e[:, perms[i]] * signs[i], e @ transforms[i].T)


def test_candidate_counts_of_table_1():
    assert [num_alignment_candidates(k) for k in (3, 4, 5, 6)] == [48, 384, 3840, 46080]


# the compiled kernel recompiles per k (seconds each): one k covers it
@pytest.mark.parametrize("k, backend", [(2, "eager"), (3, "eager"), (4, "eager"), (3, "compiled")])
def test_vectorised_costs_equal_naive_loop(k, backend):
    gen = torch.Generator().manual_seed(k)
    e_s = torch.randn(13, k, generator=gen, dtype=torch.float64)
    e_t = torch.randn(17, k, generator=gen, dtype=torch.float64)
    costs = chamfer_alignment_costs(e_s[None], e_t[None], chunk_size=5, backend=backend)
    if backend == "compiled" and _KERNEL_CACHE.get("kernel") is None:
        pytest.skip("torch.compile is unavailable here: the eager fallback ran")
    assert torch.allclose(costs[0], naive_costs(e_s, e_t), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("backend", ["eager", "compiled"])
def test_padding_never_changes_the_costs(backend):
    gen = torch.Generator().manual_seed(3)
    k = 3
    items = [
        (torch.randn(n, k, generator=gen), torch.randn(m, k, generator=gen))
        for n, m in ((9, 12), (14, 6))
    ]
    e_s = torch.stack([pad(s, 14, (0,), value=float("nan")) for s, _ in items])
    e_t = torch.stack([pad(t, 12, (0,), value=1e6) for _, t in items])
    mask_s = torch.arange(14)[None] < torch.tensor([[9], [14]])
    mask_t = torch.arange(12)[None] < torch.tensor([[12], [6]])
    costs = chamfer_alignment_costs(e_s, e_t, mask_s=mask_s, mask_t=mask_t, backend=backend)
    for b, (s, t) in enumerate(items):
        alone = chamfer_alignment_costs(s[None], t[None], backend="eager")[0]
        assert torch.allclose(costs[b], alone, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("k", [3, 4, 5])
def test_search_finds_a_planted_sign_and_order(k):
    gen = torch.Generator().manual_seed(10 + k)
    # distinct column scales, as spectral embeddings have; rows shuffled on the target side
    e_s = torch.randn(1, 80, k, generator=gen) * torch.linspace(1.0, 0.4, k)
    perm_rows = torch.randperm(80, generator=gen)
    planted_order = torch.randperm(k, generator=gen)
    planted_signs = torch.where(torch.rand(k, generator=gen) < 0.5, -1.0, 1.0)
    # target column planted_order[c] holds source column c times planted_signs[c]
    e_t = torch.empty_like(e_s)
    e_t[0, :, planted_order] = e_s[0, perm_rows] * planted_signs
    res = brute_force_alignment(e_s, e_t, return_costs=True)
    assert res.permutation[0].tolist() == planted_order.tolist()
    assert res.signs[0].tolist() == planted_signs.tolist()
    assert float(res.cost[0]) < 1e-8
    assert torch.allclose(res.aligned_t[0], e_s[0, perm_rows], atol=1e-5)
    # every other candidate is strictly worse: the search had to look at all of them
    assert int((res.costs[0] < 1e-6).sum()) == 1
    assert res.costs.shape == (1, num_alignment_candidates(k))


def test_planted_alignment_with_noise_and_different_sample_counts():
    gen = torch.Generator().manual_seed(0)
    e_s = torch.randn(1, 120, 4, generator=gen) * torch.tensor([1.0, 0.8, 0.6, 0.5])
    keep = torch.randperm(120, generator=gen)[:90]
    signs = torch.tensor([-1.0, 1.0, -1.0, -1.0])
    e_t = e_s[:, keep][:, :, [2, 0, 3, 1]] * signs[[2, 0, 3, 1]]
    e_t = e_t + 0.01 * torch.randn(e_t.shape, generator=gen)
    res = brute_force_alignment(e_t, e_s)  # 90 -> 120 and reversed roles
    assert torch.allclose(res.aligned_t[0, keep], e_t[0], atol=0.05)


def test_embedding_is_the_top_eigenvectors_of_the_gaussian_kernel():
    gen = torch.Generator().manual_seed(1)
    pts = torch.rand(1, 40, 3, generator=gen, dtype=torch.float64)
    d = torch.cdist(pts, pts)
    emb, evals = geodesic_affinity_embedding(d, 4, sigma_scale=0.5, eigenvalue_weighting=False)
    sigma = 0.5 * d.max()
    affinity = torch.exp(-(d**2) / (2 * sigma**2))[0]
    ref = torch.linalg.eigvalsh(affinity).flip(0)[:4]
    assert torch.allclose(evals[0], ref)
    # columns are eigenvectors scaled to RMS 1
    vec = emb[0] / math.sqrt(40)
    assert torch.allclose(affinity @ vec, vec * evals[0], atol=1e-10)
    assert torch.allclose((emb[0] ** 2).mean(0), torch.ones(4, dtype=torch.float64))


@pytest.mark.parametrize("n", [40, 400])  # 400: the Lanczos path of the partial solver
def test_forward_only_embedding_equals_the_full_eigh(n):
    gen = torch.Generator().manual_seed(3)
    pts = torch.rand(1, n, 3, generator=gen, dtype=torch.float64) * torch.tensor([3, 2, 1])
    d = torch.cdist(pts, pts)
    fast, evals = geodesic_affinity_embedding(d, 5)  # no gradient: top-5 only
    full, evals_full = geodesic_affinity_embedding(d.requires_grad_(True), 5)  # full eigh
    torch.testing.assert_close(evals, evals_full.detach(), rtol=1e-12, atol=1e-12)
    # the same columns up to sign (the spectrum of this anisotropic set is simple)
    signs = torch.sign((fast[0] * full[0].detach()).sum(0))
    torch.testing.assert_close(fast[0], full[0].detach() * signs, rtol=0, atol=1e-8)


def test_embedding_ignores_padding():
    gen = torch.Generator().manual_seed(2)
    pts = torch.rand(30, 3, generator=gen, dtype=torch.float64)
    d = torch.cdist(pts, pts)
    alone, evals = geodesic_affinity_embedding(d[None], 3)
    padded = pad(d, 36, (0, 1), value=float("inf"))[None]
    mask = (torch.arange(36) < 30)[None]
    emb, evals_p = geodesic_affinity_embedding(padded, 3, mask=mask)
    assert torch.allclose(evals_p, evals)
    assert torch.allclose(emb[0, :30].abs(), alone[0].abs(), atol=1e-8)
    assert bool((emb[0, 30:] == 0).all())


def test_recovers_a_shuffled_copy_of_a_mesh(sample_set):
    """Exactly permuted copy: the permutation is recovered (k = 6 in the slow test)."""
    for k in (3, 5):
        res = jain_zhang_correspondence(sample_set.dist, sample_set.dist_shuffled, k=k)
        assert accuracy(res.index, sample_set.truth) == 1.0, (sample_set.name, k)
        assert float(res.alignment.cost[0]) < 1e-6


@pytest.mark.slow
def test_k6_on_a_shuffled_real_mesh(camel_samples):
    # the first 60 FPS samples are an FPS set themselves; 46080 candidates on 60 x 60
    n = 60
    dist = camel_samples.dist[:, :n, :n]
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(6))
    res = JainZhangCorrespondence(k=6)(dist, dist[:, perm][:, :, perm])
    assert accuracy(res.index, torch.argsort(perm)) == 1.0


def test_mixed_batch_with_padding(synthetic_samples, camel_samples):
    """Two pairs of different sizes in one padded batch give the per-pair answers."""
    n_small = 70
    small = synthetic_samples.dist[:, :n_small, :n_small]
    perm = torch.randperm(n_small, generator=torch.Generator().manual_seed(4))
    small_t = small[:, perm][:, :, perm]
    size = camel_samples.dist.shape[1]
    dist_s = torch.cat([pad(small, size, (1, 2)), camel_samples.dist])
    dist_t = torch.cat([pad(small_t, size, (1, 2)), camel_samples.dist_shuffled])
    mask = torch.stack([torch.arange(size) < n_small, torch.ones(size, dtype=torch.bool)])
    res = jain_zhang_correspondence(dist_s, dist_t, mask_s=mask, mask_t=mask, k=4)
    assert accuracy(res.index[0, :n_small], torch.argsort(perm)) == 1.0
    assert bool((res.index[0, n_small:] == -1).all())
    assert accuracy(res.index[1], camel_samples.truth) == 1.0


def test_module_forms():
    # float64: in float32 the expanded ||a||^2 + ||b||^2 - 2ab of an exact copy rounds to ~1e-5
    generator = torch.Generator().manual_seed(0)
    e = torch.randn(2, 25, 3, generator=generator, dtype=torch.float64)
    perm = torch.randperm(25, generator=generator)
    res = BruteForceAlignment(chunk_size=7, backend="eager")(e, e[:, perm])
    assert torch.all(res.cost < 1e-5)
    assert "k=5" in repr(JainZhangCorrespondence())


def test_bad_inputs_raise():
    e = torch.randn(1, 10, 3)
    with pytest.raises(TensorError, match="dimensions"):
        brute_force_alignment(e, torch.randn(1, 10, 4))
    with pytest.raises(TensorError, match="NaN"):
        brute_force_alignment(e, torch.full((1, 10, 3), float("nan")))
    with pytest.raises(TensorError, match="batch sizes"):
        chamfer_alignment_costs(e, torch.randn(2, 10, 3))
    with pytest.raises(ConfigError, match="backend"):
        chamfer_alignment_costs(e, e, backend="gpu")
    with pytest.raises(ConfigError, match="chunk_size"):
        chamfer_alignment_costs(e, e, chunk_size=0)
    with pytest.raises(ConfigError, match="1..8"):
        alignment_candidates(9)
    d = torch.cdist(e, e)
    with pytest.raises(ConfigError, match="k"):
        geodesic_affinity_embedding(d, 0)
    with pytest.raises(TensorError, match="fewer than"):
        geodesic_affinity_embedding(d, 10)
    bad = d.clone()
    bad[0, 1, 2] = float("inf")
    with pytest.raises(TensorError, match="components"):
        jain_zhang_correspondence(bad, d, k=3)
    with pytest.raises(TensorError, match="all zero"):
        geodesic_affinity_embedding(torch.zeros(1, 10, 10), 3)
    with pytest.raises(ConfigError, match="sigma_scale"):
        geodesic_affinity_embedding(d, 3, sigma_scale=0.0)
