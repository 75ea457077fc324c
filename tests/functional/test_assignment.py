"""Cost, Sinkhorn and exact assignment against float64 references; marginals, padding,
permutation equivariance and implicit-differentiation gradients."""

import numpy as np
import pytest
import torch
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist
from scipy.special import logsumexp

from tests.functional.helpers import lengths_mask, pad_stack
from unispec_torch import functional as F

TIGHT = dict(max_iter=20000, tol=1e-13)


def _reference_sinkhorn(C, temperature, iters=20000):
    eps = temperature * C.mean()
    K = -C / eps
    f, g = np.zeros(C.shape[0]), np.zeros(C.shape[1])
    for _ in range(iters):
        f = -logsumexp(K + g[None], axis=1)
        g = -logsumexp(K + f[:, None], axis=0)
        plan = np.exp(K + f[:, None] + g[None])
        if np.abs(plan.sum(1) - 1).max() < 1e-14:
            break
    return plan


def test_embedding_cost_is_l2_distance():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((6, 4)), rng.standard_normal((8, 4))
    ours = F.embedding_cost(torch.tensor(a)[None], torch.tensor(b)[None])
    np.testing.assert_allclose(ours[0].numpy(), cdist(a, b), rtol=1e-10)
    same = F.embedding_cost(torch.tensor(a)[None], torch.tensor(a)[None])
    assert (same[0].diagonal() == 0).all()


def test_sinkhorn_matches_reference():
    rng = np.random.default_rng(1)
    C = rng.uniform(0, 1, (7, 7))
    ours = F.sinkhorn(torch.tensor(C)[None], temperature=0.2, **TIGHT)
    np.testing.assert_allclose(ours[0].numpy(), _reference_sinkhorn(C, 0.2), atol=1e-9)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sinkhorn_numpy_scaling_equals_the_torch_loop(dtype):
    # the CPU runs the scaling iterations in NumPy, other devices in torch: one result
    from unispec_torch.functional.assignment import _scaling_block

    rng = np.random.default_rng(3)
    K = torch.tensor(np.exp(-rng.uniform(0, 8, (3, 6, 5))), dtype=dtype)
    K[2, 4:] = 0.0  # padded rows: no mass either
    a = torch.ones(3, 6, 1, dtype=dtype)
    a[2, 4:] = 0.0
    b = torch.full((3, 1, 5), 1.2, dtype=dtype)
    tiny = torch.finfo(dtype).tiny
    ours = _scaling_block(K, a, b, 7, tiny, numpy=True)
    loop = _scaling_block(K, a, b, 7, tiny, numpy=False)
    for x, y in zip(_scaling_block(K, a, b, 7, tiny), ours):  # the CPU's default: NumPy
        torch.testing.assert_close(x, y, rtol=0, atol=0)
    for x, y in zip(ours, loop):
        assert x.shape == y.shape and x.dtype == dtype
        torch.testing.assert_close(x, y, rtol=1e-5 if dtype == torch.float32 else 1e-12, atol=0)


@pytest.mark.parametrize("dtype, temperature", [(torch.float32, 0.01), (torch.float64, 0.01)])
def test_sinkhorn_kernel_absorbed_by_products_equals_the_rebuilt_kernel(monkeypatch, dtype,
                                                                         temperature):
    # between exact rebuilds the kernel takes each block's factors by multiplication: the
    # plan is the one of rebuilding it by exp every block, up to rounding
    from unispec_torch.functional import assignment

    rng = np.random.default_rng(4)
    cost = torch.tensor(rng.uniform(0, 1, (3, 40, 40)) ** 2, dtype=dtype)
    absorbed = F.sinkhorn(cost, temperature=temperature, max_iter=200)
    monkeypatch.setattr(assignment, "KERNEL_DRIFT", 0.0)  # rebuild before every block
    rebuilt = F.sinkhorn(cost, temperature=temperature, max_iter=200)
    assert not torch.equal(absorbed, rebuilt)  # the products did run
    tol = 1e-5 if dtype == torch.float32 else 1e-10
    torch.testing.assert_close(absorbed, rebuilt, rtol=0, atol=tol)
    # when a pair's kernel is rebuilt is its own affair: alone, padded into a batch beside a
    # pair that converges at another pace, the same plan
    sharp = torch.tensor(rng.uniform(0, 1, (30, 35)) ** 4, dtype=dtype)
    monkeypatch.setattr(assignment, "KERNEL_DRIFT", 1.0)
    alone = F.sinkhorn(cost[:1], temperature=temperature, max_iter=200)[0]
    batch, mask_s, mask_t = torch.zeros(2, 40, 40, dtype=dtype), torch.ones(2, 40, dtype=bool), \
        torch.ones(2, 40, dtype=bool)
    batch[0], batch[1, :30, :35] = cost[0], sharp
    mask_s[1, 30:], mask_t[1, 35:] = False, False
    together = F.sinkhorn(batch, mask_s=mask_s, mask_t=mask_t, temperature=temperature,
                          max_iter=200)
    torch.testing.assert_close(together[0], alone, rtol=0, atol=tol / 10)
    assert together[1, 30:].abs().max() == 0 and together[1, :, 35:].abs().max() == 0


@pytest.mark.parametrize("n,m", [(6, 6), (5, 9), (9, 5)])
def test_sinkhorn_marginals_paper_rule(n, m):
    rng = np.random.default_rng(2)
    S = F.sinkhorn(torch.tensor(rng.uniform(0, 1, (2, n, m))), temperature=0.25, **TIGHT)
    rows, cols = S.sum(-1), S.sum(-2)
    small, large = (rows, cols) if n <= m else (cols, rows)
    torch.testing.assert_close(small, torch.ones_like(small), atol=1e-9, rtol=0)
    assert (large <= 1 + 1e-9).all()
    torch.testing.assert_close(S.sum((1, 2)), torch.full((2,), float(min(n, m)), dtype=S.dtype))


def test_sinkhorn_dustbin_allows_unmatched_mass():
    rng = np.random.default_rng(3)
    C = rng.uniform(0, 1, (1, 6, 8))
    C[0, 0] += 10.0  # source 0 is far from everything: it should mostly stay unmatched
    S = F.sinkhorn(torch.tensor(C), temperature=0.1, unmatched=1.0, **TIGHT)
    assert (S.sum(-1) <= 1 + 1e-9).all() and (S.sum(-2) <= 1 + 1e-9).all()
    assert float(S[0, 0].sum()) < 0.05 and float(S[0, 1:].sum(-1).min()) > 0.5


def test_sinkhorn_padding_never_changes_a_result():
    rng = np.random.default_rng(4)
    costs = [torch.tensor(rng.uniform(0, 1, s)) for s in [(5, 7), (8, 6)]]
    batch = pad_stack(costs, (0, 1), value=float("nan"))
    mask_s, mask_t = lengths_mask([5, 8]), lengths_mask([7, 6])
    out = F.sinkhorn(batch, mask_s=mask_s, mask_t=mask_t, temperature=0.25, **TIGHT)
    for b, c in enumerate(costs):
        alone = F.sinkhorn(c[None], temperature=0.25, **TIGHT)[0]
        torch.testing.assert_close(out[b, : c.shape[0], : c.shape[1]], alone)
        assert out[b, c.shape[0] :].abs().sum() == 0 and out[b, :, c.shape[1] :].abs().sum() == 0


@pytest.mark.parametrize(
    "n,m,unmatched", [(5, 5, None), (4, 6, None), (6, 4, None), (5, 5, 0.5), (4, 6, 1.0)]
)
def test_sinkhorn_gradcheck(n, m, unmatched):
    rng = np.random.default_rng(5)
    C = torch.tensor(rng.uniform(0, 1, (2, n, m)), requires_grad=True)
    W = torch.tensor(rng.standard_normal((2, n, m)))

    def loss(c):
        return (F.sinkhorn(c, temperature=0.5, unmatched=unmatched, **TIGHT) * W).sum()

    assert torch.autograd.gradcheck(loss, (C,))


@pytest.mark.parametrize("n,m", [(6, 6), (4, 7), (7, 4)])
def test_hard_assignment_is_optimal(n, m):
    rng = np.random.default_rng(6)
    C = rng.uniform(0, 1, (3, n, m))
    matrix, index = F.hard_assignment(torch.tensor(C))
    for b in range(3):
        r, c = linear_sum_assignment(C[b])
        assert np.isclose((matrix[b].numpy() * C[b]).sum(), C[b][r, c].sum())
        assert (matrix[b].sum(-1) <= 1).all() and (matrix[b].sum(-2) <= 1).all()
        assert int(matrix[b].sum()) == min(n, m)
        matched = index[b] >= 0
        assert int(matched.sum()) == min(n, m)
        rows = torch.arange(n)[matched]
        assert (matrix[b, rows, index[b][matched]] == 1).all()


def test_hard_assignment_padding_and_device():
    rng = np.random.default_rng(7)
    costs = [torch.tensor(rng.uniform(0, 1, s), dtype=torch.float32) for s in [(4, 6), (6, 3)]]
    batch = pad_stack(costs, (0, 1), value=float("nan"))
    matrix, index = F.hard_assignment(
        batch, mask_s=lengths_mask([4, 6]), mask_t=lengths_mask([6, 3])
    )
    assert matrix.dtype == torch.float32 and index.dtype == torch.long
    assert (index[0, 4:] == -1).all() and (index[1] < 3).all()
    for b, c in enumerate(costs):
        alone_m, alone_i = F.hard_assignment(c[None])
        torch.testing.assert_close(index[b, : c.shape[0]], alone_i[0])


def test_soft_and_hard_outputs_are_permutation_equivariant():
    rng = np.random.default_rng(8)
    C = torch.tensor(rng.uniform(0, 1, (1, 9, 9)))
    perm = torch.tensor(rng.permutation(9))
    S = F.sinkhorn(C, temperature=0.25, **TIGHT)
    S_perm = F.sinkhorn(C[:, :, perm], temperature=0.25, **TIGHT)
    torch.testing.assert_close(S_perm, S[:, :, perm])
    _, index = F.hard_assignment(C)
    _, index_perm = F.hard_assignment(C[:, :, perm])
    torch.testing.assert_close(perm[index_perm], index)
