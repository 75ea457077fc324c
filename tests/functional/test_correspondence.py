"""The composed correspondence: padding, permutation equivariance, gradients through the
whole chain (random and degenerate), training a feature MLP, exact recovery on meshes."""

import math
import warnings

import numpy as np
import pytest
import torch

from tests.functional.helpers import lengths_mask
from unispec_torch import functional as F

TIGHT = dict(max_iter=5000, tol=1e-13)


def _random_pair(n, m, rng, channels=4):
    fs = torch.tensor(rng.standard_normal((n, channels)))
    ft = torch.tensor(rng.standard_normal((m, channels)))
    xs, xt = torch.tensor(rng.standard_normal((n, 3))), torch.tensor(rng.standard_normal((m, 3)))
    return fs, ft, torch.cdist(xs, xs), torch.cdist(xt, xt)


def _batch(pairs):
    n = max(p[0].shape[0] for p in pairs)
    m = max(p[1].shape[0] for p in pairs)
    B, C = len(pairs), pairs[0][0].shape[1]
    nan = float("nan")
    fs = torch.full((B, n, C), nan, dtype=torch.float64)
    ft = torch.full((B, m, C), nan, dtype=torch.float64)
    ds = torch.full((B, n, n), nan, dtype=torch.float64)
    dt = torch.full((B, m, m), nan, dtype=torch.float64)
    for b, (a, c, d, e) in enumerate(pairs):
        fs[b, : len(a)], ft[b, : len(c)] = a, c
        ds[b, : len(a), : len(a)], dt[b, : len(c), : len(c)] = d, e
    mask_s = lengths_mask([len(p[0]) for p in pairs], n)
    mask_t = lengths_mask([len(p[1]) for p in pairs], m)
    return fs, ft, ds, dt, mask_s, mask_t


def test_mixed_size_batch_equals_each_pair_alone():
    rng = np.random.default_rng(0)
    pairs = [_random_pair(n, m, rng) for n, m in [(20, 24), (30, 17), (25, 25)]]
    fs, ft, ds, dt, mask_s, mask_t = _batch(pairs)
    opts = dict(spatial_weight=0.3, dim=5, temperature=0.1)
    batch = F.unified_spectral_correspondence(fs, ft, ds, dt, mask_s=mask_s, mask_t=mask_t, **opts)
    for b, pair in enumerate(pairs):
        n, m = len(pair[0]), len(pair[1])
        alone = F.unified_spectral_correspondence(*(t[None] for t in pair), **opts)
        torch.testing.assert_close(batch.cost[b, :n, :m], alone.cost[0])
        torch.testing.assert_close(batch.soft[b, :n, :m], alone.soft[0], rtol=1e-9, atol=1e-12)
        torch.testing.assert_close(batch.index[b, :n], alone.index[0])
        torch.testing.assert_close(batch.evals[b], alone.evals[0])
        assert batch.soft[b, n:].abs().sum() == 0 and batch.soft[b, :, m:].abs().sum() == 0
        assert (batch.index[b, n:] == -1).all()


def test_permuting_target_samples_permutes_the_outputs():
    rng = np.random.default_rng(1)
    fs, ft, ds, dt = _random_pair(25, 25, rng)
    perm = torch.tensor(rng.permutation(25))
    opts = dict(spatial_weight=0.3, dim=5, temperature=0.1)
    res = F.unified_spectral_correspondence(fs[None], ft[None], ds[None], dt[None], **opts)
    res_p = F.unified_spectral_correspondence(
        fs[None], ft[perm][None], ds[None], dt[perm][:, perm][None], **opts
    )
    torch.testing.assert_close(res_p.soft, res.soft[:, :, perm])
    torch.testing.assert_close(res_p.hard, res.hard[:, :, perm])
    torch.testing.assert_close(perm[res_p.index], res.index)


def _circle_pair(n=12):
    """Points on a circle (source) and the rotated circle (target) with circular geodesics:
    every stage is circulant, so R~ has exactly repeated singular values and the
    embedding exactly repeated eigenvalues (pairs)."""
    angles = 2 * math.pi * torch.arange(n, dtype=torch.float64) / n

    def circle(offset):
        a = angles + offset
        return torch.stack([a.cos(), a.sin(), torch.full_like(a, 0.3)], -1)

    k = torch.arange(n)
    steps = (k[None] - k[:, None]).abs()
    steps = torch.minimum(steps, n - steps).to(torch.float64) * 2 * math.pi / n
    return circle(0.0)[None], circle(0.21)[None], steps[None], 1.3 * steps[None]


def _soft_loss(weight, dim, **extra):
    def loss(fs, ft, ds, dt):
        res = F.unified_spectral_correspondence(
            fs,
            ft,
            ds,
            dt,
            spatial_weight=0.15,
            dim=dim,
            temperature=0.2,
            hard=False,
            **TIGHT,
            **extra,
        )
        return (res.soft * weight).sum()

    return loss


def test_degenerate_fixture_is_degenerate():
    fs, ft, ds, dt = _circle_pair()
    s = torch.linalg.svdvals(F.gaussian_affinity(fs, ft, 0.5))[0]
    assert abs(float(s[1] - s[2])) < 1e-12
    res = F.unified_spectral_correspondence(fs, ft, ds, dt, spatial_weight=0.15, sigma=0.5, dim=8)
    ev = res.evals[0]
    assert abs(float(ev[0] - ev[1])) < 1e-12 and abs(float(ev[2] - ev[3])) < 1e-12


@pytest.mark.parametrize("case", ["random", "degenerate"])
def test_gradcheck_through_the_whole_chain(case):
    rng = np.random.default_rng(2)
    if case == "random":
        inputs = [t[None] for t in _random_pair(10, 9, rng)]
        loss = _soft_loss(torch.tensor(rng.standard_normal((1, 10, 9))), 4, sigma=None)
    else:  # kept subspace = two repeated pairs (dim 4): no gap at the cut
        inputs = list(_circle_pair())
        loss = _soft_loss(torch.tensor(rng.standard_normal((1, 12, 12))), 4, sigma=0.5)
    inputs = [t.clone().requires_grad_(True) for t in inputs]
    # fast mode: random-direction Jacobian checks, 2 evaluations per input instead of 2 per entry
    assert torch.autograd.gradcheck(loss, inputs, fast_mode=True)


def test_float32_grads_match_float64_on_degenerate_input():
    weight = torch.tensor(np.random.default_rng(3).standard_normal((1, 12, 12)))
    grads = []
    for dtype in (torch.float64, torch.float32):
        inputs = [t.to(dtype).requires_grad_(True) for t in _circle_pair()]
        res = F.unified_spectral_correspondence(
            *inputs,
            spatial_weight=0.15,
            sigma=0.5,
            dim=4,
            temperature=0.2,
            hard=False,
            max_iter=2000,
            tol=1e-13,
        )
        (res.soft * weight.to(dtype)).sum().backward()
        grads.append(torch.cat([t.grad.double().flatten() for t in inputs]))
    assert torch.isfinite(grads[1]).all()
    assert float((grads[1] - grads[0]).norm() / grads[0].norm()) < 1e-3


def test_training_a_feature_mlp_lowers_the_soft_loss():
    """50 Adam steps of a tiny MLP on raw coordinates through the whole layer."""
    torch.manual_seed(0)
    rng = np.random.default_rng(4)
    n = 30
    x = torch.tensor(rng.standard_normal((n, 3)), dtype=torch.float32)
    perm = torch.tensor(rng.permutation(n))
    rotation = torch.linalg.qr(torch.randn(3, 3))[0]
    y = (x @ rotation.T)[perm] + 0.02 * torch.randn(n, 3)  # target: rotated, noisy, permuted
    ds, dt = torch.cdist(x, x)[None], torch.cdist(y, y)[None]
    truth = torch.argsort(perm)
    mlp = torch.nn.Sequential(torch.nn.Linear(3, 16), torch.nn.Tanh(), torch.nn.Linear(16, 8))
    # features of the distance profile (rotation-invariant input to the MLP)
    prof_s = torch.sort(ds[0], -1).values[:, 1:4]
    prof_t = torch.sort(dt[0], -1).values[:, 1:4]
    layer_opts = dict(spatial_weight=0.2, dim=6, temperature=0.1, hard=False, max_iter=50)
    optimizer = torch.optim.Adam(mlp.parameters(), lr=3e-2)
    losses = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for _ in range(50):
            res = F.unified_spectral_correspondence(
                mlp(prof_s)[None], mlp(prof_t)[None], ds, dt, **layer_opts
            )
            loss = -torch.log(res.soft[0, torch.arange(n), truth].clamp_min(1e-12)).mean()
            optimizer.zero_grad()
            loss.backward()
            assert all(torch.isfinite(p.grad).all() for p in mlp.parameters())
            optimizer.step()
            losses.append(float(loss.detach()))
    assert all(math.isfinite(v) for v in losses)
    assert min(losses[-5:]) < 0.9 * losses[0]


# --- exact recovery on meshes: target = the source with vertices and samples permuted ---


def _permuted_copy(mesh, rng):
    from unispec_torch.mesh import load_mesh

    order = rng.permutation(mesh.num_vertices)  # new vertex k = old vertex order[k]
    inverse = np.argsort(order)
    copy = load_mesh((mesh.vertices[order], inverse[mesh.faces]), fix_winding=False)
    return copy, inverse


def _shape_tensors(mesh, samples, anchors, k=60):
    """Scaled log-HKS and geodesic distances of one shape, computed on that mesh alone."""
    from unispec_torch.mesh import GeodesicSolver, compute_operators

    ops = compute_operators(mesh, k=k)
    D = GeodesicSolver(mesh).distances(samples)[:, samples]
    D = torch.tensor(0.5 * (D + D.T))[None]
    hks = F.heat_kernel_signature(
        torch.tensor(ops.evals)[None], torch.tensor(ops.evecs[samples])[None], log=True
    )
    field = F.geodesic_field(D[:, :, anchors], D.amax((1, 2)))
    return hks, field, D


def recovery_rate(mesh, n_samples, seed=0, n_anchors=4):
    """Fraction of source samples matched to their own permuted copy."""
    from unispec_torch.mesh import farthest_point_sampling

    rng = np.random.default_rng(seed)
    samples, _ = farthest_point_sampling(mesh, n_samples)
    target, inverse = _permuted_copy(mesh, rng)
    order = rng.permutation(n_samples)  # target sample j = source sample order[j]
    anchors = np.arange(n_anchors)  # the first FPS samples (extremities), known on both
    hs, ys, Ds = _shape_tensors(mesh, samples, anchors)
    ht, yt, Dt = _shape_tensors(target, inverse[samples][order], np.argsort(order)[anchors])
    fs, ft = F.combine_signature_pair(hs, ys, ht, yt, 1.0)
    res = F.unified_spectral_correspondence(fs, ft, Ds, Dt, dim=10)
    truth = torch.tensor(np.argsort(order))
    soft_rate = float((res.soft[0].argmax(-1) == truth).double().mean())
    return float((res.index[0] == truth).double().mean()), soft_rate


def test_exact_recovery_on_the_synthetic_shape():
    from unispec_torch.mesh.synthetic import articulated_shape

    hard_rate, soft_rate = recovery_rate(articulated_shape(resolution=1), 100)
    assert hard_rate == 1.0 and soft_rate == 1.0


@pytest.mark.slow
def test_exact_recovery_on_camel(shared_data):
    from unispec_torch.mesh import load_mesh

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the camel's known repairs
        camel = load_mesh(shared_data / "camel_gallop" / "camel-gallop-01.off")
    hard_rate, _ = recovery_rate(camel, 200)
    assert hard_rate >= 0.98
