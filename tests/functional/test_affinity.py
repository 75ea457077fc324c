"""Affinities and SLH against float64 numpy/scipy references; polar-factor gradients."""

import warnings

import numpy as np
import pytest
import torch
from scipy.spatial.distance import cdist

from tests.functional.helpers import lengths_mask, pad_stack, random_orthonormal
from unispec_torch import functional as F
from unispec_torch.functional.affinity import default_singular_rtol, polar_factor


def _reference_polar(x, rtol=1e-10):
    u, s, vt = np.linalg.svd(x, full_matrices=False)
    keep = s > rtol * s[0]
    return u[:, keep] @ vt[keep]


def test_gaussian_affinity_and_bandwidth_match_reference():
    rng = np.random.default_rng(0)
    x, y = rng.standard_normal((9, 4)), rng.standard_normal((11, 4)) + 0.3
    d = cdist(x, y)
    sigma = float(np.sort(np.concatenate([d.min(1), d.min(0)]))[(9 + 11 - 1) // 2])
    ours_sigma = F.median_nn_bandwidth(torch.tensor(x)[None], torch.tensor(y)[None])
    np.testing.assert_allclose(ours_sigma.numpy(), [sigma], rtol=1e-10)
    ours = F.gaussian_affinity(torch.tensor(x)[None], torch.tensor(y)[None], 0.7)
    np.testing.assert_allclose(ours[0].numpy(), np.exp(-(d**2) / (2 * 0.7**2)), rtol=1e-10)


def test_bandwidth_of_identical_sets_is_positive():
    x = torch.rand(1, 10, 3, dtype=torch.float64)
    sigma = F.median_nn_bandwidth(x, x[:, torch.randperm(10)])
    assert float(sigma) > 0


def test_paper_sigma_underflows_without_nan():
    """sigma = 0.005 on unit-scale signatures: R~ rows underflow to 0 (the paper's literal
    behaviour); this warns, and SLH + embedding stay finite."""
    rng = np.random.default_rng(1)
    x = torch.tensor(rng.uniform(0, 1, (1, 30, 6)), dtype=torch.float32)
    noise = torch.tensor(rng.standard_normal((1, 30, 6)), dtype=torch.float32)
    y = x + noise * torch.where(torch.arange(30) < 15, 0.05, 0.002).view(1, 30, 1)
    with pytest.warns(RuntimeWarning, match="entirely zero"):
        r_tilde = F.gaussian_affinity(x, y, 0.005)
    assert (r_tilde.amax(-1) == 0).any()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        r = F.slh_orthogonalize(r_tilde)
        d = torch.cdist(x, x)
        P = F.spatial_affinity(d, 0.005)
        U_s, U_t, evals = F.unified_spectral_embedding(P, P, r, dim=3, balance=False)
    assert (P == 0).all()  # w_S = 0.005: the spatial affinity is numerically the identity
    assert torch.isfinite(r).all() and torch.isfinite(U_s).all() and torch.isfinite(evals).all()


def test_spatial_affinity_matches_reference():
    rng = np.random.default_rng(2)
    pts = rng.standard_normal((8, 3))
    d = cdist(pts, pts)
    ours = F.spatial_affinity(torch.tensor(d)[None], 0.2)
    ref = np.exp(-(d**2) / (2 * (0.2 * d.max()) ** 2))
    np.fill_diagonal(ref, 0.0)
    np.testing.assert_allclose(ours[0].numpy(), ref, rtol=1e-10)


def test_spatial_affinity_padding_and_infinite_distances():
    rng = np.random.default_rng(3)
    pts = rng.standard_normal((6, 3))
    d = cdist(pts, pts)
    d[0, 5] = d[5, 0] = np.inf  # different components
    alone = F.spatial_affinity(torch.tensor(d)[None], 0.3)
    padded = torch.full((1, 9, 9), float("nan"), dtype=torch.float64)
    padded[0, :6, :6] = torch.tensor(d)
    out = F.spatial_affinity(padded, 0.3, mask=lengths_mask([6], 9))
    torch.testing.assert_close(out[0, :6, :6], alone[0])
    assert out[0, 0, 5] == 0 and (out[0, 6:] == 0).all() and (out[0, :, 6:] == 0).all()


@pytest.mark.parametrize("shape", [(7, 7), (5, 8), (8, 5)])
def test_slh_matches_reference(shape):
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 1, shape)
    ref = _reference_polar(x)
    ours = F.slh_orthogonalize(torch.tensor(x)[None], clip=False)
    np.testing.assert_allclose(ours[0].numpy(), ref, atol=1e-12)
    clipped = F.slh_orthogonalize(torch.tensor(x)[None])
    np.testing.assert_allclose(clipped[0].numpy(), np.maximum(ref, 0), atol=1e-12)


def test_slh_thresholds_rank_deficient_input_and_ignores_padding():
    rng = np.random.default_rng(5)
    x = rng.uniform(0, 1, (6, 3)) @ rng.uniform(0, 1, (3, 7))  # rank 3
    ref = _reference_polar(x)
    assert np.linalg.matrix_rank(ref) == 3
    padded = torch.zeros(2, 9, 8, dtype=torch.float64)
    padded[0, :6, :7] = torch.tensor(x)
    padded[1] = torch.rand(9, 8, dtype=torch.float64)
    out = F.slh_orthogonalize(
        padded, mask_x=lengths_mask([6, 9]), mask_y=lengths_mask([7, 8]), clip=False
    )
    np.testing.assert_allclose(out[0, :6, :7].numpy(), ref, atol=1e-10)
    assert (out[0, 6:] == 0).all() and (out[0, :, 7:] == 0).all()
    assert (F.slh_orthogonalize(torch.zeros(1, 3, 3)) == 0).all()


def test_balance_matches_reference():
    rng = np.random.default_rng(6)
    P, Q, R = rng.uniform(0, 1, (4, 4)), rng.uniform(0, 1, (5, 5)), rng.uniform(0, 0.1, (4, 5))
    beta = (P.sum() + Q.sum()) / 9 / (2 * R.sum() / 9)
    ours = F.balance(torch.tensor(P)[None], torch.tensor(Q)[None], torch.tensor(R)[None])
    np.testing.assert_allclose(ours.numpy(), [beta], rtol=1e-12)


def _repeated_singular_values(n, m, rng, values):
    u = random_orthonormal(n, len(values), rng)
    v = random_orthonormal(m, len(values), rng)
    return u @ np.diag(values) @ v.T


@pytest.mark.parametrize("shape", [(6, 6), (4, 7), (7, 4)])
def test_polar_factor_gradcheck_random_and_repeated(shape):
    rng = np.random.default_rng(7)
    weight = torch.tensor(rng.standard_normal(shape))[None]
    k = min(shape)
    inputs = [
        torch.tensor(rng.standard_normal(shape))[None],
        torch.tensor(_repeated_singular_values(*shape, rng, [2.0] * (k - 1) + [0.5]))[None],
    ]
    for x in inputs:
        x.requires_grad_(True)
        assert torch.autograd.gradcheck(lambda a: (polar_factor(a) * weight).sum(), (x,))


def test_polar_factor_float32_grads_match_float64_on_repeated_values():
    rng = np.random.default_rng(8)
    x64 = torch.tensor(_repeated_singular_values(6, 6, rng, [3.0, 3.0, 3.0, 1.0, 1.0, 0.5]))
    w = torch.tensor(rng.standard_normal((6, 6)))
    grads = []
    for dtype in (torch.float64, torch.float32):
        x = x64.to(dtype)[None].requires_grad_(True)
        (polar_factor(x) * w.to(dtype)).sum().backward()
        grads.append(x.grad.double())
    assert torch.isfinite(grads[1]).all()
    assert float((grads[1] - grads[0]).norm() / grads[0].norm()) < 1e-3


@pytest.mark.parametrize("shape", [(7, 7), (5, 9), (9, 5)])
def test_polar_factor_float32_gram_route_matches_float64_svd(shape):
    # float32 goes through eigh of the float64 Gram matrix; a rank-deficient input must give
    # the same partial isometry as the float64 SVD (the dropped directions stay out)
    rng = np.random.default_rng(10)
    values = [3.0, 2.0, 2.0, 1e-3]  # rank 4 < min(shape)
    x64 = torch.tensor(_repeated_singular_values(*shape, rng, values))
    x = x64.float()
    ours = polar_factor(x[None])[0]
    assert ours.dtype == torch.float32
    reference = polar_factor(x.double()[None], rtol=default_singular_rtol(torch.float32))[0]
    torch.testing.assert_close(ours.double(), reference, atol=1e-6, rtol=0)
    assert abs(float(torch.linalg.matrix_norm(ours, "fro") ** 2) - len(values)) < 1e-4


def test_polar_factor_small_rtol_and_empty_inputs_take_the_svd():
    # below GRAM_MIN_RTOL the Gram route would resolve noise directions: the SVD keeps a
    # factor of norm 1; an empty matrix has an empty factor
    rng = np.random.default_rng(11)
    x = torch.tensor(_repeated_singular_values(30, 30, rng, [3.0, 2.0, 1.0, 0.5])).float()
    factor = polar_factor(x[None], rtol=1e-7)[0]
    assert float(torch.linalg.matrix_norm(factor, 2)) < 1.0 + 1e-4
    assert polar_factor(torch.zeros(2, 0, 3)).shape == (2, 0, 3)


def test_slh_padding_never_changes_a_result():
    rng = np.random.default_rng(9)
    mats = [torch.tensor(rng.uniform(0, 1, s)) for s in [(5, 7), (8, 6)]]
    batch = pad_stack(mats, (0, 1))
    out = F.slh_orthogonalize(batch, mask_x=lengths_mask([5, 8]), mask_y=lengths_mask([7, 6]))
    for b, m in enumerate(mats):
        torch.testing.assert_close(
            out[b, : m.shape[0], : m.shape[1]], F.slh_orthogonalize(m[None])[0]
        )


def test_singular_threshold_follows_the_dtype():
    """float32 round-off directions are dropped, so float32 agrees with float64 at the same
    threshold, and float64 keeps its 1e-10."""
    from unispec_torch.errors import TensorError
    from unispec_torch.functional import default_singular_rtol

    assert default_singular_rtol(torch.float64) == 1e-10
    assert default_singular_rtol(torch.float32) == pytest.approx(100 * 2.0**-23)
    with pytest.raises(TensorError, match="floating dtype"):
        default_singular_rtol(torch.int64)
    # a Gaussian affinity of smooth 1-D signatures: singular values fall to 1e-14 and below
    x = torch.linspace(0, 1, 60, dtype=torch.float64)[:, None]
    y = torch.linspace(0.01, 1.01, 60, dtype=torch.float64)[:, None]
    affinity = torch.exp(-torch.cdist(x, y) ** 2 / (2 * 0.15**2))[None]
    s = torch.linalg.svdvals(affinity[0])
    assert (s < 1e-4 * s[0]).sum() > 10  # the case the threshold is for
    r64 = F.slh_orthogonalize(affinity, rtol=default_singular_rtol(torch.float32))
    r32 = F.slh_orthogonalize(affinity.float())
    assert (r32.double() - r64).abs().max() < 5e-3
    # the same row maxima wherever the float64 maximum leads by more than twice the float32
    # error (BLAS kernels differ between machines: a closer tie may break either way)
    top2 = r64[0].topk(2, dim=1).values
    clear = (top2[:, 0] - top2[:, 1]) > 2 * (r32.double() - r64).abs().max()
    assert clear.sum() > 10
    assert torch.equal(r32[0].argmax(1)[clear], r64[0].argmax(1)[clear])
    # the old fixed 1e-10 in float32 let round-off directions in with full weight
    old32 = F.slh_orthogonalize(affinity.float(), rtol=1e-10)
    old64 = F.slh_orthogonalize(affinity)
    assert (old32.double() - old64).abs().max() > 0.1
    # float64 default unchanged
    torch.testing.assert_close(
        F.slh_orthogonalize(affinity), F.slh_orthogonalize(affinity, rtol=1e-10)
    )


@pytest.mark.slow
def test_singular_threshold_makes_float32_agree_on_camel(shared_data):
    """Real samples (camel frames 01 / 02, HKS + geodesic field): float32 SLH with the dtype's
    threshold gives the float64 result at that threshold; the fixed 1e-10 did not."""
    from tests.functional.test_correspondence import _shape_tensors
    from unispec_torch.mesh import farthest_point_sampling, load_mesh

    shapes = []
    for frame in ("01", "02"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the camel's known repairs
            mesh = load_mesh(shared_data / "camel_gallop" / f"camel-gallop-{frame}.off")
        samples, _ = farthest_point_sampling(mesh, 200)
        shapes.append(_shape_tensors(mesh, samples, np.arange(4)))
    (hs, ys, _), (ht, yt, _) = shapes
    fs, ft = F.combine_signature_pair(hs, ys, ht, yt, 1.0)
    affinity = F.gaussian_affinity(fs, ft, F.median_nn_bandwidth(fs, ft))
    rtol32 = F.default_singular_rtol(torch.float32)
    r64 = F.slh_orthogonalize(affinity, rtol=rtol32)
    r32 = F.slh_orthogonalize(affinity.float())
    old32 = F.slh_orthogonalize(affinity.float(), rtol=1e-10)
    same = (r32[0].argmax(1) == r64[0].argmax(1)).double().mean()
    old_same = (old32[0].argmax(1) == F.slh_orthogonalize(affinity)[0].argmax(1)).double().mean()
    assert same >= 0.99 and same >= old_same  # measured: 1.000 against 0.995


@pytest.mark.parametrize("shape", [(40, 40), (30, 45), (45, 30)])
def test_polar_factor_forward_only_route_matches_the_differentiable_one(shape):
    # without a gradient the float32 factor comes from NumPy's float64 products, without the
    # singular triplets; it must equal the route that keeps them, rank-deficient included
    rng = np.random.default_rng(12)
    values = [3.0, 2.0, 2.0, 1.0, 1e-3, 1e-7]  # the last one is below the float32 rtol
    x = torch.tensor(_repeated_singular_values(*shape, rng, values)).float()[None]
    forward_only = polar_factor(x)
    with_grad = polar_factor(x.clone().requires_grad_(True))
    assert forward_only.dtype == torch.float32 and forward_only.shape == x.shape
    torch.testing.assert_close(forward_only, with_grad.detach(), atol=1e-6, rtol=0)
    assert abs(float(torch.linalg.matrix_norm(forward_only, "fro") ** 2) - 5) < 1e-4


def test_polar_factor_forward_only_route_keeps_any_leading_shape():
    # the NumPy route takes [..., n, m] like the differentiable one: no batch, or two axes
    rng = np.random.default_rng(13)
    for shape in [(6, 4), (4, 6), (2, 3, 6, 4), (2, 3, 4, 6)]:
        x = torch.tensor(rng.standard_normal(shape)).float()
        ours = polar_factor(x)
        reference = polar_factor(x.clone().requires_grad_(True)).detach()
        assert ours.shape == x.shape
        torch.testing.assert_close(ours, reference, atol=1e-6, rtol=0)
    # a non-finite input fails as it did in torch's route, not with a NumPy error
    bad = torch.full((1, 4, 4), float("nan"))
    with pytest.raises(RuntimeError):
        polar_factor(bad)
