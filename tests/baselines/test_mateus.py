"""Tests of unispec_torch/baselines/mateus.py (eigenmaps, eigensignatures, EM alignment)."""

from __future__ import annotations

import pytest
import torch

from tests.baselines.conftest import accuracy, pad
from unispec_torch.baselines.mateus import (
    MateusCorrespondence,
    eigensignature_histograms,
    em_orthogonal_alignment,
    histogram_alignment,
    laplacian_eigenmap,
    mateus_correspondence,
)
from unispec_torch.errors import ConfigError, TensorError


def test_eigenmap_solves_the_generalised_problem(synthetic_samples):
    d = synthetic_samples.dist
    emb, evals, trivial = laplacian_eigenmap(d, 5, num_neighbors=6)
    assert int(trivial) == 1
    assert bool((evals[0, :-1] <= evals[0, 1:]).all()) and float(evals[0, 0]) > 1e-6
    # rebuild W and check L f = lambda D f and f^T D 1 = 0 (the constant was dropped)
    n = d.shape[1]
    near = d[0].masked_fill(torch.eye(n, dtype=torch.bool), float("inf")).topk(6, largest=False)
    h = near.values[:, -1].median()
    chosen = torch.zeros(n, n, dtype=torch.bool)
    chosen.scatter_(1, near.indices, True)
    chosen = chosen | chosen.T
    w = torch.exp(-(d[0] ** 2) / (2 * h**2)) * chosen
    deg = w.sum(1)
    lap = torch.diag(deg) - w
    f = emb[0]
    assert torch.allclose(lap @ f, deg[:, None] * f * evals[0], atol=1e-8)
    assert torch.allclose(deg @ f, torch.zeros(5, dtype=f.dtype), atol=1e-8)
    # degree-weighted mean square 1 per column
    assert torch.allclose((deg[:, None] * f**2).sum(0) / deg.sum(), torch.ones(5, dtype=f.dtype))


def test_eigenmap_counts_components_and_ignores_padding():
    # two far apart clusters of different sizes; random spacing (no ties among neighbours)
    gen = torch.Generator().manual_seed(5)
    jitter = 0.01 * torch.rand(40, generator=gen)
    two = (torch.cat([torch.linspace(0, 1, 24), torch.linspace(10, 12, 16)]) + jitter).double()
    d = (two[:, None] - two[None]).abs()
    emb, _, trivial = laplacian_eigenmap(d[None], 2, num_neighbors=6)
    assert int(trivial) == 2
    padded = pad(d, 45, (0, 1), value=float("nan"))[None]
    mask = (torch.arange(45) < 40)[None]
    emb_p, _, trivial_p = laplacian_eigenmap(padded, 2, mask=mask, num_neighbors=6)
    assert int(trivial_p) == 2
    assert torch.allclose(emb_p[0, :40].abs(), emb[0].abs(), atol=1e-8)
    assert bool((emb_p[0, 40:] == 0).all())


def test_histograms_mirror_under_a_sign_flip_and_ignore_order():
    gen = torch.Generator().manual_seed(0)
    e = torch.randn(1, 50, 3, generator=gen) ** 3
    h = eigensignature_histograms(e, num_bins=16)
    assert torch.allclose(h.sum(-1), torch.ones(1, 3))
    h_flip = eigensignature_histograms(-e, num_bins=16)
    assert torch.allclose(h_flip, h.flip(-1), atol=1e-6)
    h_perm = eigensignature_histograms(e[:, torch.randperm(50, generator=gen)], num_bins=16)
    assert torch.allclose(h_perm, h, atol=1e-6)


def test_histogram_alignment_finds_a_planted_sign_and_order():
    gen = torch.Generator().manual_seed(1)
    # skewed columns of distinct shapes, so histograms tell signs and columns apart
    columns = [torch.randn(300, generator=gen) ** p for p in (1, 3, 5)]
    e_s = torch.stack(columns + [torch.rand(300, generator=gen)], -1)[None]
    e_s[..., 0] = e_s[..., 0].abs() - 0.5
    order = torch.tensor([2, 0, 3, 1])
    signs = torch.tensor([-1.0, 1.0, 1.0, -1.0])
    e_t = torch.empty_like(e_s)
    e_t[0, :, order] = e_s[0, torch.randperm(300, generator=gen)] * signs
    transform, found_signs, perm = histogram_alignment(e_s, e_t)
    assert perm[0].tolist() == order.tolist()
    assert found_signs[0].tolist() == signs.tolist()
    assert torch.equal(e_t @ transform.mT, e_t[:, :, order] * signs)


def test_em_recovers_a_rotation_from_a_nearby_start():
    gen = torch.Generator().manual_seed(2)
    x = torch.randn(1, 150, 3, generator=gen, dtype=torch.float64) * torch.tensor([3.0, 2, 1])
    angle = torch.tensor(0.35, dtype=torch.float64)
    c, s = torch.cos(angle), torch.sin(angle)
    rot = torch.stack(
        [
            torch.stack([c, -s, 0 * c]),
            torch.stack([s, c, 0 * c]),
            torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64),
        ]
    )
    y = (x[0, torch.randperm(150, generator=gen)] @ rot)[None]  # y_j = R^T x_{p(j)}
    y = y + 0.01 * torch.randn(y.shape, generator=gen, dtype=torch.float64)
    res = em_orthogonal_alignment(x, y, num_iter=100)
    assert torch.allclose(res.rotation[0], rot, atol=0.02)
    assert float(res.sigma2[0]) < 1e-3
    assert res.posterior.shape == (1, 150, 150)
    assert bool((res.posterior.sum(-1) <= 1 + 1e-9).all())


def test_em_outliers_get_low_posterior():
    gen = torch.Generator().manual_seed(3)
    y = torch.randn(1, 80, 2, generator=gen, dtype=torch.float64)
    x = torch.cat([y, 6 + torch.rand(1, 10, 2, generator=gen, dtype=torch.float64)], 1)
    res = em_orthogonal_alignment(x, y, outlier_weight=0.2)
    mass = res.posterior.sum(-1)[0]
    assert float(mass[:80].min()) > 0.5
    assert float(mass[80:].max()) < 0.1


def test_recovers_a_shuffled_copy_of_a_mesh(sample_set):
    res = mateus_correspondence(sample_set.dist, sample_set.dist_shuffled, k=5)
    assert accuracy(res.index, sample_set.truth) == 1.0, sample_set.name
    assert res.em.num_iter >= 1
    assert torch.allclose(
        res.em.rotation[0] @ res.em.rotation[0].T, torch.eye(5, dtype=torch.float64), atol=1e-8
    )


def test_padded_batch_equals_single_pairs(synthetic_samples):
    n = synthetic_samples.dist.shape[1]
    small = 80
    d_small = synthetic_samples.dist[:, :small, :small]
    dist_s = torch.cat([synthetic_samples.dist, pad(d_small, n, (1, 2))])
    dist_t = torch.cat([synthetic_samples.dist_shuffled, pad(d_small, n, (1, 2))])
    mask = torch.stack([torch.ones(n, dtype=torch.bool), torch.arange(n) < small])
    module = MateusCorrespondence(k=4)
    res = module(dist_s, dist_t, mask_s=mask, mask_t=mask)
    alone = module(d_small, d_small)
    assert torch.equal(res.index[1, :small], alone.index[0])
    assert accuracy(res.index[0], synthetic_samples.truth) == 1.0


def test_bad_inputs_raise():
    d = torch.cdist(torch.rand(1, 12, 3), torch.rand(1, 12, 3))
    d = 0.5 * (d + d.mT)
    with pytest.raises(ConfigError, match="num_neighbors"):
        laplacian_eigenmap(d, 2, num_neighbors=0)
    with pytest.raises(TensorError, match="fewer than"):
        laplacian_eigenmap(d, 12)
    with pytest.raises(ConfigError, match="outlier_weight"):
        em_orthogonal_alignment(torch.rand(1, 5, 2), torch.rand(1, 5, 2), outlier_weight=1.0)
    with pytest.raises(TensorError, match="rotation"):
        em_orthogonal_alignment(torch.rand(1, 5, 2), torch.rand(1, 5, 2), rotation=torch.eye(3))
    with pytest.raises(TensorError, match="dimensions"):
        histogram_alignment(torch.rand(1, 5, 2), torch.rand(1, 5, 3))
    with pytest.raises(ConfigError, match="num_bins"):
        eigensignature_histograms(torch.rand(1, 5, 2), num_bins=1)
    with pytest.raises(TensorError, match="NaN"):
        mateus_correspondence(torch.full((1, 12, 12), float("nan")), d)
