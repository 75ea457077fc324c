"""Signatures against direct float64 numpy references; invariances; padding."""

import math

import numpy as np
import pytest
import torch

from tests.functional.helpers import lengths_mask, pad_stack, random_orthonormal
from unispec_torch import functional as F


def _reference_times(evals, T, tol=1e-8):
    lam_max = evals.max()
    lam_min = evals[evals > tol * lam_max].min()
    return np.geomspace(4 * math.log(10) / lam_max, 4 * math.log(10) / lam_min, T)


def _reference_hks(evals, evecs, times, scaled):
    h = np.stack([(np.exp(-evals * t) * evecs**2).sum(1) for t in times], 1)
    if scaled:
        h = h / np.exp(-np.outer(times, evals)).sum(1)[None]
    return h


@pytest.fixture
def spectrum():
    rng = np.random.default_rng(0)
    # two zero eigenvalues (two components), then increasing ones
    evals = np.concatenate([[0.0, 1e-12], np.sort(rng.uniform(0.5, 20.0, 8))])
    evecs = rng.standard_normal((30, 10))
    return evals, evecs


def test_hks_times_skip_every_zero_eigenvalue(spectrum):
    evals, _ = spectrum
    times = F.hks_times(torch.tensor(evals)[None], 7)
    np.testing.assert_allclose(times[0].numpy(), _reference_times(evals, 7), rtol=1e-12)


@pytest.mark.parametrize("scaled", [False, True])
def test_hks_matches_reference(spectrum, scaled):
    evals, evecs = spectrum
    times = _reference_times(evals, 5)
    ours = F.heat_kernel_signature(
        torch.tensor(evals)[None], torch.tensor(evecs)[None], torch.tensor(times), scaled=scaled
    )
    np.testing.assert_allclose(
        ours[0].numpy(), _reference_hks(evals, evecs, times, scaled), rtol=1e-10
    )
    logged = F.heat_kernel_signature(
        torch.tensor(evals)[None], torch.tensor(evecs)[None], num_times=5, scaled=scaled, log=True
    )
    np.testing.assert_allclose(logged[0].numpy(), np.log(ours[0].numpy()), rtol=1e-10)


def test_hks_invariant_to_signs_and_rotations_in_repeated_eigenspace():
    rng = np.random.default_rng(1)
    evals = np.array([0.0, 1.0, 2.0, 2.0, 2.0, 5.0])  # triple eigenvalue 2
    evecs = random_orthonormal(40, 6, rng)
    rotation = random_orthonormal(3, 3, rng)
    changed = evecs.copy()
    changed[:, 2:5] = changed[:, 2:5] @ rotation
    changed[:, [1, 5]] *= -1
    args = dict(times=torch.tensor([0.1, 0.7, 3.0]), scaled=True)
    a = F.heat_kernel_signature(torch.tensor(evals)[None], torch.tensor(evecs)[None], **args)
    b = F.heat_kernel_signature(torch.tensor(evals)[None], torch.tensor(changed)[None], **args)
    torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)


def test_hks_padding_never_changes_a_result():
    rng = np.random.default_rng(2)
    shapes = [(12, 5), (20, 8)]
    evals = [
        torch.tensor(np.concatenate([[0.0], np.sort(rng.uniform(1, 9, k - 1))])) for _, k in shapes
    ]
    evecs = [torch.tensor(rng.standard_normal(s)) for s in shapes]
    batch_vals = pad_stack(evals, (0,), value=float("nan"))
    batch_vecs = pad_stack(evecs, (0, 1), value=float("nan"))
    mask = lengths_mask([12, 20])
    eval_mask = lengths_mask([5, 8])
    out = F.heat_kernel_signature(batch_vals, batch_vecs, mask=mask, eval_mask=eval_mask, log=True)
    assert torch.isfinite(out).all()
    for b in range(2):
        alone = F.heat_kernel_signature(evals[b][None], evecs[b][None], log=True)
        torch.testing.assert_close(out[b, : shapes[b][0]], alone[0], rtol=1e-12, atol=1e-12)
        assert (out[b, shapes[b][0] :] == 0).all()


def test_heat_kernel_map_matches_reference(spectrum):
    evals, evecs = spectrum
    times = np.array([0.05, 0.5])
    sources = np.array([3, 17])
    ours = F.heat_kernel_map(
        torch.tensor(evals)[None],
        torch.tensor(evecs)[None],
        torch.tensor(sources)[None],
        torch.tensor(times),
    )
    ref = np.einsum("nk,sk,tk->nst", evecs, evecs[sources], np.exp(-np.outer(times, evals)))
    np.testing.assert_allclose(ours[0].numpy(), ref, rtol=1e-10)
    # the diagonal of the heat kernel map is the HKS
    hks = F.heat_kernel_signature(
        torch.tensor(evals)[None], torch.tensor(evecs)[None], torch.tensor(times), scaled=False
    )
    torch.testing.assert_close(ours[0, sources, [0, 1]], hks[0, sources])


def test_geodesic_field_divides_and_masks_anchors():
    rng = np.random.default_rng(3)
    dist = rng.uniform(0, 5, (2, 6, 3))
    d_max = np.array([5.0, 10.0])
    anchor_mask = torch.tensor([[True, True, True], [True, False, True]])
    out = F.geodesic_field(torch.tensor(dist), torch.tensor(d_max), anchor_mask=anchor_mask)
    ref = dist / d_max[:, None, None]
    ref[1, :, 1] = 0.0
    np.testing.assert_allclose(out.numpy(), ref, rtol=1e-14)


def test_combine_signatures_eq6_and_block_normalisation():
    rng = np.random.default_rng(4)
    h_s, h_t = rng.standard_normal((1, 7, 4)) * 30 + 5, rng.standard_normal((1, 9, 4)) * 30 + 5
    y_s, y_t = rng.uniform(0, 1, (1, 7, 3)), rng.uniform(0, 1, (1, 9, 3))
    raw = F.combine_signatures(torch.tensor(h_s), torch.tensor(y_s), 2.0, normalize=False)
    np.testing.assert_allclose(raw[0].numpy(), np.concatenate([h_s[0], 2.0 * y_s[0]], 1))
    f_s, f_t = F.combine_signature_pair(
        torch.tensor(h_s), torch.tensor(y_s), torch.tensor(h_t), torch.tensor(y_t), 2.0
    )

    def spread(a, b):
        x = np.concatenate([a[0], b[0]])
        return np.sqrt(((x - x.mean(0)) ** 2).sum(1).mean())

    np.testing.assert_allclose(f_s[0, :, :4].numpy(), h_s[0] / spread(h_s, h_t), rtol=1e-12)
    np.testing.assert_allclose(f_t[0, :, 4:].numpy(), 2.0 * y_t[0] / spread(y_s, y_t), rtol=1e-12)
    # after normalisation both blocks have unit spread over the pair
    joint = torch.cat([f_s, f_t], 1)[0]
    for block in (joint[:, :4], joint[:, 4:] / 2.0):
        assert abs(float(((block - block.mean(0)) ** 2).sum(1).mean().sqrt()) - 1.0) < 1e-12
