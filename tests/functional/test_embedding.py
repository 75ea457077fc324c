"""Unified spectral embedding against scipy's generalized eigensolver; trivial modes,
isolated nodes, padding; gradients on random and on exactly degenerate spectra."""

import warnings

import numpy as np
import pytest
import scipy.linalg
import torch

from tests.functional.helpers import lengths_mask
from unispec_torch import functional as F
from unispec_torch.errors import SolverError


def _random_blocks(n, m, rng, coupling=0.3):
    P = rng.uniform(0, 1, (n, n))
    Q = rng.uniform(0, 1, (m, m))
    P, Q = (P + P.T) / 2, (Q + Q.T) / 2
    np.fill_diagonal(P, 0)
    np.fill_diagonal(Q, 0)
    return P, Q, coupling * rng.uniform(0, 1, (n, m))


def _reference(P, Q, R, dim, tol=1e-9):
    A = np.block([[P, R], [R.T, Q]])
    D = np.diag(A.sum(1))
    evals, evecs = scipy.linalg.eigh(D - A, D)
    start = int((evals < tol).sum())
    keep = slice(start, start + dim)
    U = evecs[:, keep]
    return U[: len(P)], U[len(P) :], evals[keep], start


def _torch(*arrays):
    return [torch.tensor(a)[None] for a in arrays]


def test_matches_generalized_eigenproblem():
    rng = np.random.default_rng(0)
    P, Q, R = _random_blocks(9, 7, rng)
    U_s, U_t, evals = F.unified_spectral_embedding(*_torch(P, Q, R), dim=4, balance=False)
    ref_s, ref_t, ref_evals, trivial = _reference(P, Q, R, 4)
    assert trivial == 1
    np.testing.assert_allclose(evals[0].numpy(), ref_evals, rtol=1e-9)
    ours = np.concatenate([U_s[0].numpy(), U_t[0].numpy()])
    ref = np.concatenate([ref_s, ref_t])
    D = np.diag(np.block([[P, R], [R.T, Q]]).sum(1))
    # same columns up to sign: |ours^T D ref| = I and ours^T D ours = I
    np.testing.assert_allclose(np.abs(ours.T @ D @ ref), np.eye(4), atol=1e-8)
    np.testing.assert_allclose(ours.T @ D @ ours, np.eye(4), atol=1e-10)


def test_balance_rescales_the_cross_block():
    rng = np.random.default_rng(1)
    P, Q, R = _random_blocks(6, 6, rng, coupling=0.01)
    beta = float(F.balance(*_torch(P, Q, R)))
    _, _, ref_evals, _ = _reference(P, Q, beta * R, 3)
    _, _, evals = F.unified_spectral_embedding(*_torch(P, Q, R), dim=3, balance=True)
    np.testing.assert_allclose(evals[0].numpy(), ref_evals, rtol=1e-9)


def test_drops_every_trivial_mode_per_pair():
    rng = np.random.default_rng(2)
    P, Q, R = _random_blocks(6, 5, rng)
    # item 0: R = 0 (two components, two zero modes); item 1: connected (one)
    Ps = torch.tensor(np.stack([P, P]))
    Qs = torch.tensor(np.stack([Q, Q]))
    Rs = torch.tensor(np.stack([0 * R, R]))
    _, _, evals = F.unified_spectral_embedding(Ps, Qs, Rs, dim=3, balance=False)
    for b, r in enumerate([0 * R, R]):
        A = np.block([[P, r], [r.T, Q]])
        all_evals = scipy.linalg.eigh(np.diag(A.sum(1)) - A, np.diag(A.sum(1)), eigvals_only=True)
        nontrivial = all_evals[all_evals > 1e-9]
        assert (all_evals <= 1e-9).sum() == (2 if b == 0 else 1)
        np.testing.assert_allclose(evals[b].numpy(), nontrivial[:3], rtol=1e-9)


def test_isolated_nodes_get_zero_embedding_and_change_nothing_else():
    rng = np.random.default_rng(3)
    P, Q, R = _random_blocks(7, 6, rng)
    P[2, :] = P[:, 2] = 0
    R[2, :] = 0  # source node 2 is isolated
    with pytest.warns(RuntimeWarning, match="1 isolated"):
        U_s, U_t, evals = F.unified_spectral_embedding(*_torch(P, Q, R), dim=3, balance=False)
    assert (U_s[0, 2] == 0).all()
    keep = [0, 1, 3, 4, 5, 6]
    _, _, ref_evals, _ = _reference(P[np.ix_(keep, keep)], Q, R[keep], 3)
    np.testing.assert_allclose(evals[0].numpy(), ref_evals, rtol=1e-9)


def test_padding_never_changes_a_result():
    rng = np.random.default_rng(4)
    sizes = [(6, 8), (9, 5), (7, 7)]
    pairs = [_random_blocks(n, m, rng) for n, m in sizes]
    n_max, m_max = 9, 8
    P = torch.full((3, n_max, n_max), float("nan"), dtype=torch.float64)
    Q = torch.full((3, m_max, m_max), float("nan"), dtype=torch.float64)
    R = torch.full((3, n_max, m_max), float("nan"), dtype=torch.float64)
    for b, ((n, m), (p, q, r)) in enumerate(zip(sizes, pairs)):
        P[b, :n, :n], Q[b, :m, :m], R[b, :n, :m] = map(torch.tensor, (p, q, r))
    mask_s = lengths_mask([n for n, _ in sizes])
    mask_t = lengths_mask([m for _, m in sizes])
    U_s, U_t, evals = F.unified_spectral_embedding(P, Q, R, mask_s=mask_s, mask_t=mask_t, dim=3)
    for b, ((n, m), blocks) in enumerate(zip(sizes, pairs)):
        a_s, a_t, a_evals = F.unified_spectral_embedding(*_torch(*blocks), dim=3)
        torch.testing.assert_close(evals[b], a_evals[0])
        torch.testing.assert_close(U_s[b, :n], a_s[0])
        torch.testing.assert_close(U_t[b, :m], a_t[0])
        assert (U_s[b, n:] == 0).all() and (U_t[b, m:] == 0).all()


def test_too_few_nodes_raise():
    P = torch.ones(1, 3, 3) - torch.eye(3)
    with pytest.raises(SolverError, match="fewer connected nodes"):
        F.unified_spectral_embedding(P, P, torch.eye(3)[None], dim=6)


def _circulant(row):
    n = len(row)
    i = np.arange(n)
    return row[(i[None, :] - i[:, None]) % n]


def _symmetric_row(n, weights):
    row = np.zeros(n)
    for k, w in enumerate(weights, 1):
        row[k] = row[-k] = w
    return row


def degenerate_blocks(n=8, seed=5):
    """Cyclic-symmetric P, Q, R: the spectrum has exactly repeated pairs (2D irreps)."""
    rng = np.random.default_rng(seed)
    P = _circulant(_symmetric_row(n, [1.0, 0.3]))
    Q = _circulant(_symmetric_row(n, [0.8, 0.5]))
    R = _circulant(rng.uniform(0.1, 1.1, n))
    return P, Q, R


def _distance_loss(weight, dim):
    def loss(P, Q, R):
        U_s, U_t, _ = F.unified_spectral_embedding(P, Q, R, dim=dim)
        return (F.embedding_cost(U_s, U_t) * weight).sum()

    return loss


def test_degenerate_fixture_has_repeated_eigenvalues():
    P, Q, R = degenerate_blocks()
    _, _, evals = F.unified_spectral_embedding(*_torch(P, Q, R), dim=7)
    ev = evals[0].numpy()
    assert abs(ev[0] - ev[1]) < 1e-12 and abs(ev[2] - ev[3]) < 1e-12 and ev[4] - ev[3] > 0.1


@pytest.mark.parametrize("case", ["random", "degenerate"])
def test_gradcheck(case):
    rng = np.random.default_rng(6)
    if case == "random":
        blocks, dim = _random_blocks(7, 6, rng), 3
    else:  # kept subspace = two exactly repeated pairs + one simple eigenvalue
        blocks, dim = degenerate_blocks(), 5
    weight = torch.tensor(rng.standard_normal((len(blocks[0]), len(blocks[1]))))[None]
    inputs = [t.requires_grad_(True) for t in _torch(*blocks)]
    assert torch.autograd.gradcheck(_distance_loss(weight, dim), inputs)


def test_float32_grads_match_float64_on_degenerate_input():
    P, Q, R = degenerate_blocks()
    weight = torch.tensor(np.random.default_rng(7).standard_normal((8, 8)))[None]
    grads = []
    for dtype in (torch.float64, torch.float32):
        inputs = [t.to(dtype).requires_grad_(True) for t in _torch(P, Q, R)]
        _distance_loss(weight.to(dtype), 5)(*inputs).backward()
        grads.append(torch.cat([t.grad.double().flatten() for t in inputs]))
    assert torch.isfinite(grads[1]).all()
    assert float((grads[1] - grads[0]).norm() / grads[0].norm()) < 1e-3


def test_gap_at_the_cut_warns_and_stays_finite():
    P, Q, R = degenerate_blocks()
    inputs = [t.requires_grad_(True) for t in _torch(P, Q, R)]
    weight = torch.ones(1, 8, 8, dtype=torch.float64)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _distance_loss(weight, 3)(*inputs).backward()  # dim 3 splits the second pair
    assert any("repeated across the cut" in str(w.message) for w in caught)
    assert all(torch.isfinite(t.grad).all() for t in inputs)
