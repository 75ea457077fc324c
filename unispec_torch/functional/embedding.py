"""The unified spectral embedding (paper section 4, eq. 1-3).

``A = [[P, R], [R^T, Q]]``, ``D = diag(A 1)``, ``L = D - A``; the generalized problem
``L u = lambda D u`` is solved through ``L_sym = I - D^-1/2 A D^-1/2`` (same eigenvalues,
``u = D^-1/2 g``) with batched :func:`torch.linalg.eigh` (forward-only on the CPU: a
partial solver, Lanczos for large systems), every trivial (near-zero) eigenvector is
dropped and the bottom ``d`` non-trivial ones are kept.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import scipy.linalg
import scipy.sparse.linalg
import torch
from torch import Tensor

from unispec_torch._threads import single_blas_thread
from unispec_torch.errors import SolverError, TensorError
from unispec_torch.functional._validation import (
    check_float,
    check_int,
    check_mask,
    check_same_device,
    check_shape,
    flush_tiny,
    pair_mask,
)
from unispec_torch.functional.affinity import balance as coupling_balance

# L_sym's spectrum lies in [0, 2]; padded and isolated nodes are parked on this decoupled
# diagonal value so that they sort above every real eigenvalue and are never kept.
_PARKED_EIGENVALUE = 3.0


def default_trivial_tol(dtype: torch.dtype) -> float:
    """Eigenvalues of ``L_sym`` below this count as zero (one per connected component)."""
    return 1e-9 if dtype == torch.float64 else 1e-5


#: From this many nodes (``n + m``) on, the forward-only path uses Lanczos (ARPACK) instead of
#: LAPACK ``syevr``: O(N^2) per iteration against O(N^3); measured break-even about 300 here.
LANCZOS_MIN_NODES = 320

# Fixed Lanczos start (the same run gives the same rounding; any dense vector works, not the
# trivial eigenvector D^1/2 1 itself, whose Krylov space is one-dimensional).
_START_SEED = 0x5EED


class _DenseOperator(scipy.sparse.linalg.LinearOperator):
    """A dense symmetric matrix for ARPACK with a bare ``matvec``: the generic wrapper's
    shape checks cost about a matrix-vector product of 400 rows each, on every one of the
    ~70 Lanczos steps (0.3 ms of 3.6 ms at 400 nodes; same results)."""

    def __init__(self, matrix: np.ndarray):
        super().__init__(matrix.dtype, matrix.shape)
        self.matrix = matrix

    def _matvec(self, x):
        return self.matrix @ x

    matvec = _matvec


def partial_eigh(
    L: np.ndarray, count: int, method: str | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Bottom ``count`` eigenpairs (ascending) of a symmetric matrix ``L [N, N]`` (numpy,
    float32 or float64; forward only, no gradient): ``(w [count], v [N, count])``.

    ``method="evr"``: LAPACK ``syevr`` restricted to an index range (skips most of the
    back-transformation of a full ``eigh``). ``method="lanczos"``: ARPACK's implicitly
    restarted Lanczos to machine precision (``tol=0``) from a fixed start vector; dense
    matrix-vector products only, so O(N^2) per iteration. Its restarts also recover exactly
    repeated eigenvalues (the start vector has a component in every eigenspace; tested on a
    doubled spectrum). Falls back to ``syevr`` if ARPACK does not converge. Both run with one
    BLAS thread (:func:`unispec_torch._threads.single_blas_thread`). ``method``
    None: Lanczos from :data:`LANCZOS_MIN_NODES` rows on, else ``syevr``.
    """
    N = L.shape[0]
    if method is None:
        method = "lanczos" if N >= LANCZOS_MIN_NODES else "evr"
    with single_blas_thread():
        if method == "lanczos" and count < N // 2:
            start = np.random.default_rng(_START_SEED).standard_normal(N).astype(L.dtype)
            # the top of c I - L (c >= every eigenvalue, Gershgorin) instead of the bottom of
            # L: ARPACK's stopping test is relative to each Ritz value, and near 0 it asked
            # for far more than rounding; at c = 2 (L_sym) the residuals are ~ c eps, and the
            # solve took 20-25% fewer iterations here
            shift = float(np.abs(L).sum(1).max())
            flipped = -L
            flipped.flat[:: N + 1] += shift
            try:
                w, v = scipy.sparse.linalg.eigsh(
                    _DenseOperator(flipped), k=count, which="LA", tol=0, v0=start
                )
            except scipy.sparse.linalg.ArpackNoConvergence:
                pass
            else:
                order = np.argsort(-w)
                return (shift - w[order]).astype(L.dtype, copy=False), v[:, order]
        return scipy.linalg.eigh(
            L, subset_by_index=[0, count - 1], driver="evr", check_finite=False
        )


def _bottom_eigenpairs(
    L: Tensor, dim: int, trivial_tol: float, method: str | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """Forward-only CPU path of :class:`_KeptEigenpairs`: only the bottom eigenpairs.

    ``method`` None picks Lanczos from :data:`LANCZOS_MIN_NODES` nodes on (measured 3x
    faster in float64 and 4x in float32 than ``syevr`` for 800 nodes), else ``syevr``
    (see :func:`partial_eigh`). The range starts at ``dim + 1`` (one trivial mode: a connected
    affinity; 20% faster than ``dim + 4`` at 400 nodes) and doubles until it holds
    every trivial mode plus ``dim``.
    """
    B, N, _ = L.shape
    host = L.detach().numpy()
    kept_evecs = torch.empty(B, N, dim, dtype=L.dtype)
    kept_evals = torch.empty(B, dim, dtype=L.dtype)
    trivial = torch.empty(B, dtype=torch.long)
    for b in range(B):
        count = min(dim + 1, N)
        while True:
            w, v = partial_eigh(host[b], count, method)
            c = int((w < trivial_tol).sum())
            if c + dim <= count or count == N:
                break
            count = min(2 * count, N)
        index = np.minimum(c + np.arange(dim), count - 1)  # too few nodes: checked by caller
        kept_evals[b] = torch.from_numpy(w[index])
        kept_evecs[b] = torch.from_numpy(v[:, index])
        trivial[b] = c
    return kept_evecs, kept_evals, trivial


class _KeptEigenpairs(torch.autograd.Function):
    """Eigenpairs ``c_b .. c_b + d - 1`` of a batch of symmetric matrices (``c_b`` = trivial
    count of item ``b``), with a backward that keeps only the projector-invariant part.

    The usual eigenvector derivative has ``(v_i^T g_j) / (lambda_j - lambda_i)`` for every
    ``i != j``. Downstream losses here depend on distances between rows of the embedding,
    which are invariant to rotations inside the kept subspace; for them ``V_K^T G`` is
    symmetric and the terms with ``i, j`` both kept cancel exactly. They are dropped, so
    repeated eigenvalues inside the kept subspace cost nothing. Terms across the cut (the
    trivial eigenvectors below, the dropped ones above) use the spectral gap. Where a gap is
    at or below ``gap_tol`` (a repeated eigenvalue split by the cut) the subspace, and so
    the loss, is not differentiable: those terms are set to 0 with a RuntimeWarning.
    """

    @staticmethod
    def forward(ctx, L: Tensor, dim: int, trivial_tol: float, gap_tol: float):
        if not ctx.needs_input_grad[0] and L.device.type == "cpu":
            return _bottom_eigenpairs(L, dim, trivial_tol)
        evals, evecs = torch.linalg.eigh(L)
        B, N = evals.shape
        trivial = (evals < trivial_tol).sum(-1)  # [B]
        offset = torch.arange(dim, device=L.device)
        index = (trivial.unsqueeze(-1) + offset).clamp_max(N - 1)  # [B, d]; checked by caller
        kept_evals = evals.gather(-1, index)
        kept_evecs = evecs.gather(-1, index.unsqueeze(1).expand(B, N, dim))
        ctx.save_for_backward(evals, evecs, index, kept_evals, kept_evecs)
        ctx.gap_tol = gap_tol
        ctx.mark_non_differentiable(trivial)
        return kept_evecs, kept_evals, trivial

    @staticmethod
    def backward(ctx, grad_evecs, grad_evals, _grad_trivial):
        evals, evecs, index, kept_evals, kept_evecs = ctx.saved_tensors
        B, N = evals.shape
        dim = index.shape[-1]
        positions = torch.arange(N, device=evals.device).view(1, N, 1)
        first = index[:, :1].unsqueeze(1)
        is_kept = (positions >= first) & (positions < first + dim)  # [B, N, 1]
        dgrad = torch.zeros_like(evecs[..., :0])
        if grad_evecs is not None:
            proj = evecs.mT @ grad_evecs  # [B, N, d]
            gap = kept_evals.unsqueeze(-2) - evals.unsqueeze(-1)  # [B, N, d]
            singular = (gap.abs() <= ctx.gap_tol) & ~is_kept
            if bool(singular.any()):
                warnings.warn(
                    "unified_spectral_embedding backward: an eigenvalue is repeated across "
                    "the cut between kept and dropped eigenvectors; the embedding is not "
                    f"differentiable there ({int(singular.sum())} term(s) set to 0)",
                    RuntimeWarning,
                    stacklevel=2,
                )
            use = ~is_kept & ~singular
            coeff = torch.where(use, proj / torch.where(use, gap, torch.ones_like(gap)), 0.0)
            dgrad = evecs @ coeff  # [B, N, d]
        dL = dgrad @ kept_evecs.mT if grad_evecs is not None else 0.0
        if grad_evals is not None:
            dL = dL + (kept_evecs * grad_evals.unsqueeze(-2)) @ kept_evecs.mT
        if not isinstance(dL, Tensor):
            return None, None, None, None
        return 0.5 * (dL + dL.mT), None, None, None


def unified_spectral_embedding(
    P: Tensor,
    Q: Tensor,
    R: Tensor,
    *,
    mask_s: Tensor | None = None,
    mask_t: Tensor | None = None,
    dim: int = 10,
    balance: bool = True,
    trivial_tol: float | None = None,
    gap_tol: float | None = None,
    fix_signs: bool = True,
) -> tuple[Tensor, Tensor, Tensor]:
    """Joint spectral coordinates of two shapes' samples (paper eq. 1-3).

    ``A = [[P, beta R], [beta R^T, Q]]`` with ``beta`` from
    :func:`~unispec_torch.functional.affinity.balance` (``balance=True``) or 1 (the paper);
    ``L_sym = I - D^-1/2 A D^-1/2`` is diagonalised with batched ``torch.linalg.eigh``
    (when no gradient is needed on the CPU: only the bottom eigenpairs, per pair through
    scipy: ARPACK Lanczos from :data:`LANCZOS_MIN_NODES` nodes on, LAPACK ``syevr`` below;
    same eigenpairs up to rounding and sign).
    Per pair, every eigenvalue below ``trivial_tol`` (one per connected component of ``A``;
    counted, not assumed to be one) is dropped, the next ``dim`` are kept and
    ``U = D^-1/2 g`` is returned, so that ``L u = lambda D u`` and ``U^T D U = I``.

    Padded nodes and isolated valid nodes (degree 0, e.g. from an underflowing affinity)
    are parked on a decoupled diagonal above the spectrum: they never produce a spurious
    mode; isolated nodes get the zero embedding (with a RuntimeWarning).

    Gradients: custom backward exact for losses that depend on the embedding only through
    distances between its rows (invariant to rotations of the kept subspace), finite for
    repeated eigenvalues inside the kept subspace. No gradient exists when an eigenvalue is
    repeated exactly across the cut (``lambda_{c+d} = lambda_{c+d-1}``): those terms are set
    to 0 with a RuntimeWarning (``gap_tol`` widens the test). A loss on raw coordinates
    (not rotation-invariant) does not get its exact gradient.

    Args:
        P: ``[B, n, n]`` source spatial affinity; Q: ``[B, m, m]`` (both symmetrised);
            R: ``[B, n, m]`` cross affinity.
        mask_s: bool ``[B, n]``; mask_t: bool ``[B, m]``.
        dim: ``d``, number of kept eigenvectors.
        balance: rescale ``R`` by ``beta``.
        trivial_tol: eigenvalue threshold for trivial modes (default 1e-9 in float64,
            1e-5 in float32; ``L_sym``'s spectrum lies in ``[0, 2]``).
        gap_tol: gaps at or below this are treated as zero in the backward (default
            ``64 eps`` of the dtype: the eigenvalues' rounding level).
        fix_signs: make the largest-magnitude entry of each eigenvector positive
            (deterministic output; distances are unaffected).

    Returns:
        ``U_s [B, n, d]``, ``U_t [B, m, d]`` (0 on padding), ``evals [B, d]`` ascending.

    Raises:
        SolverError: a pair has fewer than ``trivial + dim`` connected (valid, non-isolated)
            nodes.

    Example:
        >>> P = torch.ones(1, 6, 6) - torch.eye(6); R = torch.eye(6)[None]
        >>> U_s, U_t, evals = unified_spectral_embedding(P, P, R, dim=2)
        >>> U_s.shape, evals.shape
        (torch.Size([1, 6, 2]), torch.Size([1, 2]))
    """
    check_float(P, "P", ndim=3, finite=False)
    check_float(Q, "Q", ndim=3, finite=False)
    check_float(R, "R", ndim=3, finite=False)
    check_same_device(("P", P), ("Q", Q), ("R", R))
    B, n, m = R.shape
    check_shape(P, "P", (B, n, n))
    check_shape(Q, "Q", (B, m, m))
    mask_s = check_mask(mask_s, "mask_s", B, n, R.device)
    mask_t = check_mask(mask_t, "mask_t", B, m, R.device)
    dim = check_int(dim, "dim")  # 2.5 would fail deep inside the eigensolver
    # the common unpadded case skips every mask pass (each is a full pass over an n x m block)
    padded = not (bool(mask_s.all()) and bool(mask_t.all()))
    blocks = {"P": (P, mask_s, mask_s), "Q": (Q, mask_t, mask_t), "R": (R, mask_s, mask_t)}
    for name, (x, mask_x, mask_y) in blocks.items():
        valid = pair_mask(mask_x, mask_y) if padded else None
        low, high = x.detach().aminmax()  # finite extremes: no NaN or inf anywhere
        if not (math.isfinite(float(low)) and math.isfinite(float(high))):
            check_float(x, name, mask=valid)  # raises unless the bad values are padding
        if padded:
            x = x.masked_fill(~valid, 0.0)
            low, high = x.detach().aminmax()
        # tolerance: rounding (or a finite-difference probe) may push a 0 slightly below
        if bool(low < -1e-5 * torch.maximum(high, -low).clamp_min(1.0)):
            raise TensorError(f"{name} must be a non-negative affinity")
        blocks[name] = x
    P, Q, R = blocks["P"], blocks["Q"], blocks["R"]
    # eigh reads one triangle only; symmetrising makes the gradient the symmetric one
    P = 0.5 * (P + P.mT)
    Q = 0.5 * (Q + Q.mT)
    if balance:
        R = R * coupling_balance(P, Q, R, mask_s=mask_s, mask_t=mask_t).view(B, 1, 1)
    nodes = torch.cat([mask_s, mask_t], -1)  # [B, N]
    degree = torch.cat([P.sum(-1) + R.sum(-1), Q.sum(-1) + R.sum(-2)], -1)  # A 1; padding is 0
    active = nodes & (degree > 0)
    isolated = int((nodes & ~active).sum())
    if isolated:
        warnings.warn(
            f"unified_spectral_embedding: {isolated} isolated node(s) (degree 0); they get "
            "the zero embedding",
            RuntimeWarning,
            stacklevel=2,
        )
    safe_degree = torch.where(active, degree, torch.ones_like(degree))
    d_inv_sqrt = torch.where(active, safe_degree.rsqrt(), torch.zeros_like(degree))
    d_s, d_t = d_inv_sqrt[:, :n], d_inv_sqrt[:, n:]

    def off_diagonal(block: Tensor, left: Tensor, right: Tensor) -> Tensor:
        # -D^-1/2 A D^-1/2, block by block: the 2n x 2n matrix A is never formed
        return flush_tiny((left.unsqueeze(-1) * block) * (-right).unsqueeze(-2))

    # written block by block into one buffer: a cat of row cats copied L twice (16 of the
    # embedding's 36 ms outside the eigensolver at 32 x 400 x 400)
    L = R.new_empty(B, n + m, n + m)
    Rn = off_diagonal(R, d_s, d_t)
    L[:, :n, :n] = off_diagonal(P, d_s, d_s)
    L[:, :n, n:] = Rn
    L[:, n:, :n] = Rn.mT
    L[:, n:, n:] = off_diagonal(Q, d_t, d_t)
    # d_inv_sqrt is 0 on padded and isolated nodes, so their rows/columns are already 0;
    # they are parked on the diagonal above the spectrum
    diagonal = torch.where(active, 1.0, _PARKED_EIGENVALUE).to(L.dtype)
    L.diagonal(dim1=-2, dim2=-1).add_(diagonal)
    tol = default_trivial_tol(L.dtype) if trivial_tol is None else trivial_tol
    if gap_tol is None:
        gap_tol = 64.0 * torch.finfo(L.dtype).eps
    g, evals, trivial = _KeptEigenpairs.apply(L, dim, tol, gap_tol)
    short = (active.sum(-1) < trivial + dim).nonzero().flatten().tolist()
    if short:
        raise SolverError(
            f"unified_spectral_embedding: batch item(s) {short[:5]} have fewer connected nodes "
            f"({active.sum(-1)[short[:5]].tolist()}) than trivial modes "
            f"({trivial[short[:5]].tolist()}) + dim ({dim})"
        )
    if fix_signs:
        peak = g.detach().abs().argmax(1, keepdim=True)
        sign = torch.sign(g.detach().gather(1, peak))
        g = g * torch.where(sign == 0, 1.0, sign)
    U = d_inv_sqrt.unsqueeze(-1) * g
    return U[:, :n], U[:, n:], evals
