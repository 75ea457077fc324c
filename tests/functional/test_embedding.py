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


# --- the forward-only partial eigensolvers (Lanczos from LANCZOS_MIN_NODES nodes, syevr) ---


def _geometric_laplacian(n, seed, copies=1):
    """``L_sym`` of a Gaussian affinity on random points in the unit square (a smooth
    spectrum like the real one); ``copies`` identical disconnected copies repeat every
    eigenvalue exactly."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, (n, 2))
    A = np.exp(-((x[:, None] - x[None]) ** 2).sum(-1) / (2 * 0.1**2))
    np.fill_diagonal(A, 0)
    A = scipy.linalg.block_diag(*[A] * copies)
    s = 1 / np.sqrt(A.sum(1))
    return np.eye(len(A)) - s[:, None] * A * s[None]


def _same_subspace(v, ref, atol):
    """Both have orthonormal columns spanning the same space (sign and rotation free)."""
    np.testing.assert_allclose(v @ (v.T @ ref), ref, atol=atol)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_lanczos_equals_dense_partial_eigh(dtype):
    from unispec_torch.functional.embedding import partial_eigh

    L = _geometric_laplacian(400, 8).astype(dtype)
    w, v = partial_eigh(L, 14, "lanczos")
    w_ref, v_ref = np.linalg.eigh(L.astype(np.float64))
    tol = 1e-12 if dtype == np.float64 else 1e-5
    assert w.dtype == dtype and v.shape == (400, 14)
    np.testing.assert_allclose(w, w_ref[:14], atol=tol)
    np.testing.assert_allclose(v.T @ v, np.eye(14), atol=10 * tol)
    # columns 0..12: the gap to the 14th is what a subspace's accuracy depends on
    _same_subspace(v[:, :13].astype(np.float64), v_ref[:, :13], atol=1e3 * tol)
    w_evr, _ = partial_eigh(L, 14, "evr")
    np.testing.assert_allclose(w, w_evr, atol=tol)


def test_lanczos_finds_exactly_repeated_eigenvalues():
    from unispec_torch.functional.embedding import partial_eigh

    L = _geometric_laplacian(200, 9, copies=2)  # every eigenvalue twice, two zero modes
    w, v = partial_eigh(L, 12, "lanczos")
    w_ref = np.linalg.eigvalsh(L)[:12]
    np.testing.assert_allclose(w, w_ref, atol=1e-12)
    assert abs(w[0]) < 1e-12 and abs(w[1]) < 1e-12 and w[2] > 1e-3
    np.testing.assert_allclose(w[2::2], w[3::2], atol=1e-12)
    np.testing.assert_allclose(v.T @ v, np.eye(12), atol=1e-10)


def _kept_projector(U_s, U_t):
    U = torch.cat([U_s, U_t], 1)[0]
    return U @ U.mT


@pytest.mark.parametrize("method", ["lanczos", "evr"])
def test_forward_only_path_equals_the_differentiable_one(method, monkeypatch):
    import unispec_torch.functional.embedding as embedding

    rng = np.random.default_rng(10)
    P, Q, R = (torch.tensor(a)[None] for a in _random_blocks(170, 180, rng, coupling=0.05))
    forced = embedding._bottom_eigenpairs
    monkeypatch.setattr(
        embedding, "_bottom_eigenpairs", lambda L, d, t: forced(L, d, t, method=method)
    )
    fast = F.unified_spectral_embedding(P, Q, R, dim=10)  # no grad: the partial solver
    inputs = [t.clone().requires_grad_(True) for t in (P, Q, R)]
    full = F.unified_spectral_embedding(*inputs, dim=10)  # full eigh with backward
    torch.testing.assert_close(fast[2], full[2].detach(), rtol=0, atol=1e-12)
    torch.testing.assert_close(
        _kept_projector(*fast[:2]),
        _kept_projector(*(u.detach() for u in full[:2])),
        rtol=0,
        atol=1e-10,
    )


def test_lanczos_is_used_from_the_threshold_and_drops_two_trivial_modes(monkeypatch):
    import unispec_torch.functional.embedding as embedding
    from unispec_torch.functional.embedding import LANCZOS_MIN_NODES

    calls = []
    arpack = embedding.scipy.sparse.linalg.eigsh
    monkeypatch.setattr(
        embedding.scipy.sparse.linalg,
        "eigsh",
        lambda L, k, **kw: calls.append((L.shape[0], k)) or arpack(L, k, **kw),
    )
    rng = np.random.default_rng(11)
    n = LANCZOS_MIN_NODES // 2
    P, Q, R = (torch.tensor(a)[None] for a in _random_blocks(n, n, rng))
    # R = 0: two components, so two zero modes; the range must grow past them
    _, _, evals = F.unified_spectral_embedding(P, Q, 0 * R, dim=12, balance=False)
    A = scipy.linalg.block_diag(P[0].numpy(), Q[0].numpy())
    s = 1 / np.sqrt(A.sum(1))
    all_evals = np.linalg.eigvalsh(np.eye(2 * n) - s[:, None] * A * s[None])
    assert (all_evals < 1e-9).sum() == 2
    np.testing.assert_allclose(evals[0].numpy(), all_evals[2:14], atol=1e-12)
    # Lanczos; the first range (dim + 1) holds one trivial mode, so it doubles once
    assert calls == [(2 * n, 13), (2 * n, 26)]


@pytest.mark.slow
def test_lanczos_gives_the_same_matches_on_camel(shared_data, monkeypatch):
    import unispec_torch.functional.embedding as embedding
    from tests.functional.test_correspondence import _shape_tensors
    from unispec_torch.mesh import farthest_point_sampling, load_mesh

    shapes = []
    for frame in ("01", "02"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the camel's known repairs
            mesh = load_mesh(shared_data / "camel_gallop" / f"camel-gallop-{frame}.off")
        samples, _ = farthest_point_sampling(mesh, 200)  # 400 nodes: the Lanczos path
        shapes.append(_shape_tensors(mesh, samples, np.arange(4)))
    (hs, ys, Ds), (ht, yt, Dt) = shapes
    fs, ft = F.combine_signature_pair(hs, ys, ht, yt, 1.0)
    solver = embedding._bottom_eigenpairs
    results = {}
    for method in ("lanczos", "evr"):
        monkeypatch.setattr(
            embedding, "_bottom_eigenpairs", lambda L, d, t, m=method: solver(L, d, t, method=m)
        )
        results[method] = F.unified_spectral_correspondence(fs, ft, Ds, Dt, dim=10, soft=False)
    fast, dense = results["lanczos"], results["evr"]
    torch.testing.assert_close(fast.evals, dense.evals, rtol=0, atol=1e-12)
    torch.testing.assert_close(fast.cost, dense.cost, rtol=0, atol=1e-9)
    assert torch.equal(fast.index, dense.index)


def test_partial_solvers_run_with_one_blas_thread(monkeypatch):
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import unispec_torch.functional.embedding as embedding

    seen = []
    arpack, lapack = embedding.scipy.sparse.linalg.eigsh, embedding.scipy.linalg.eigh

    def record(solver):
        def wrapped(*args, **kwargs):
            blas = [i for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
            seen.append(max((i["num_threads"] for i in blas), default=1))
            return solver(*args, **kwargs)

        return wrapped

    monkeypatch.setattr(embedding.scipy.sparse.linalg, "eigsh", record(arpack))
    monkeypatch.setattr(embedding.scipy.linalg, "eigh", record(lapack))
    L = _geometric_laplacian(200, 12)
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        embedding.partial_eigh(L, 8, "lanczos")
        embedding.partial_eigh(L, 8, "evr")
    assert seen == [1, 1]
