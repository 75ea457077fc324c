"""Correspondence heads (paper section 5): embedding cost, soft (Sinkhorn) and hard (exact
linear assignment) correspondences between the two shapes' samples.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from unispec_torch._threads import single_blas_thread
from unispec_torch.errors import ConvergenceWarning, SolverError
from unispec_torch.functional._validation import (
    check_float,
    check_int,
    check_mask,
    check_number,
    flush_cutoff,
    pair_mask,
    pair_mask_if_padded,
)
from unispec_torch.functional.affinity import _check_pair, normalized_sq_distances


def embedding_cost(
    U_s: Tensor,
    U_t: Tensor,
    *,
    mask_s: Tensor | None = None,
    mask_t: Tensor | None = None,
) -> Tensor:
    """Cost ``C_ij = ||U_i^S - U_j^T||_2`` (L2, not squared, as in the paper).

    Distances below ``sqrt(eps)`` times the embedding's scale are rounding noise of the
    squared-distance expansion; they are returned as 0 with zero gradient (the L2 norm has
    no gradient at 0).

    Args:
        U_s: ``[B, n, d]``; U_t: ``[B, m, d]``; mask_s: bool ``[B, n]``; mask_t: bool ``[B, m]``.

    Returns:
        ``[B, n, m]`` >= 0; 0 on padded entries.

    Example:
        >>> embedding_cost(torch.zeros(1, 2, 3), torch.ones(1, 1, 3))
        tensor([[[1.7321],
                 [1.7321]]])
    """
    U_s, U_t, mask_s, mask_t = _check_pair(U_s, U_t, mask_s, mask_t, names=("U_s", "U_t"))
    # on U / s (s a power of two): huge embeddings do not overflow the squares
    d2, s = normalized_sq_distances(U_s, U_t, mask_s, mask_t)
    eps = torch.finfo(d2.dtype).eps
    scale = d2.detach().amax((1, 2), keepdim=True)  # padded entries of d2 are 0
    noise = 16.0 * eps * scale + torch.finfo(d2.dtype).tiny
    positive = d2 > noise
    distance = torch.where(positive, d2, noise).sqrt() * s.view(-1, 1, 1)
    return torch.where(positive, distance, 0.0)


def cost_scale(cost: Tensor, mask_s: Tensor, mask_t: Tensor) -> Tensor:
    """Mean of the valid entries of ``cost`` per pair ``[B]`` (1 where that is 0).

    The mean rather than the median: it is smooth, so the temperature's dependence on the
    cost does not put a kink in the gradient where costs tie (symmetric shapes).
    """
    valid = pair_mask(mask_s, mask_t)
    scale = (cost * valid).sum((1, 2)) / valid.sum((1, 2))
    return torch.where(scale > 0, scale, torch.ones_like(scale))


#: An unconverged plan is always rounded to its bounds; beyond this row marginal error (1%
#: of a row's mass) it also gets a :class:`ConvergenceWarning` (at the default temperature
#: and 200 iterations the error on the layers' synthetic benchmark is 1e-4 - 1e-3, too small
#: to warn about; the matcher's sharper costs needed more iterations, ``sinkhorn_iterations``).
SINKHORN_WARN_ERROR = 1e-2


#: Largest total log factor absorbed into Sinkhorn's kernel by products before it is built
#: again by ``exp`` (see :func:`_sinkhorn_potentials`).
KERNEL_DRIFT = 1.0


def _log_sum_exp(x: Tensor, dim: int) -> Tensor:
    return torch.logsumexp(x, dim=dim)


def _sinkhorn_potentials(
    C: Tensor,
    log_a: Tensor,
    log_b: Tensor,
    valid: Tensor,
    row_valid: Tensor,
    col_valid: Tensor,
    max_iter: int,
    tol: float,
    block: int = 20,
) -> tuple[Tensor, Tensor, int]:
    """Potentials ``f, g`` with ``P = exp(f_i + g_j - C_ij)`` having marginals ``a, b``.

    Stabilised scaling (Schmitzer 2019): one exact log-domain step, then blocks of cheap
    matrix-vector scaling iterations whose factors are absorbed into the log potentials
    after every block, so the kernel never under- or overflows. A pair's kernel
    ``K = exp(f + g - C)`` is built again by ``exp`` only when the factors absorbed since it
    was built moved its entries by more than :data:`KERNEL_DRIFT` on the log scale; otherwise it
    is multiplied by ``u_i v_j`` (a fifth of the cost; it differs from the exact kernel by a
    few float roundings and on the entries flushed to 0, which stay below
    ``e^KERNEL_DRIFT`` times the flush threshold; the plan itself is built from ``f, g``).
    (Epsilon scaling was tried and dropped: on embedding costs its warm start converged
    about 10x slower than this plain start.) Everything is per pair: a pair stops changing
    once its row marginals are within ``tol``, so a pair gives the same result alone or in
    any batch. A block that produced a non-finite factor is redone in the log domain.
    """
    B = C.shape[0]
    Cm = C.masked_fill(~valid, torch.inf)
    row_err = torch.zeros_like(log_a)
    a, b = log_a.exp() * row_valid, log_b.exp() * col_valid
    f = torch.where(row_valid, log_a - _log_sum_exp(-Cm, -1), 0.0)
    g = torch.where(col_valid, log_b - _log_sum_exp(f.unsqueeze(-1) - Cm, -2), 0.0)
    threshold = torch.finfo(C.dtype).eps ** 2  # see flush_tiny: keep subnormals out of K
    running = torch.ones(B, dtype=torch.bool, device=C.device)
    tiny = torch.finfo(C.dtype).tiny
    a_col, b_row = a.unsqueeze(-1), b.unsqueeze(-2)
    done = 1
    cutoff = flush_cutoff(C.dtype)

    def kernel(f, g, Cm):
        # below -cutoff an entry is flushed by the threshold anyway; the clamp keeps exp off
        # its slow path near underflow (see exp_neg_flushed)
        return torch.add(f.unsqueeze(-1), g.unsqueeze(-2)).sub_(Cm).clamp_min_(-cutoff).exp_()

    K = kernel(f, g, Cm)
    # per pair: the log factors absorbed into its kernel since the kernel was last built
    drift = torch.zeros(B, dtype=C.dtype, device=C.device)
    while done < max_iter and bool(running.any()):
        steps = min(block, max_iter - done)
        # K >= 0: zeroes K <= threshold in one pass
        torch.nn.functional.threshold_(K, threshold, 0.0)
        u, v = _scaling_block(K, a_col, b_row, steps, tiny)
        u = torch.where(row_valid, u.squeeze(-1), 1.0)
        v = torch.where(col_valid, v.squeeze(-1), 1.0)
        done += steps
        bad = ~(torch.isfinite(u).all(-1) & torch.isfinite(v).all(-1) & (u > 0).all(-1))
        row_err = (u * torch.bmm(K, v.unsqueeze(-2).mT).squeeze(-1) - a).abs()
        f_new = f + torch.log(u)
        g_new = g + torch.log(v)
        if bool(bad.any()):  # rare: redo this block in the log domain for those pairs
            fl, gl = f, g
            for _ in range(steps):
                fl = torch.where(row_valid, log_a - _log_sum_exp(gl.unsqueeze(-2) - Cm, -1), 0.0)
                gl = torch.where(col_valid, log_b - _log_sum_exp(fl.unsqueeze(-1) - Cm, -2), 0.0)
            plan = torch.exp(fl.unsqueeze(-1) + gl.unsqueeze(-2) - Cm)
            f_new = torch.where(bad.view(B, 1), fl, f_new)
            g_new = torch.where(bad.view(B, 1), gl, g_new)
            row_err = torch.where(bad.view(B, 1), (plan.sum(-1) - a).abs(), row_err)
        f = torch.where(running.view(B, 1), f_new, f)
        g = torch.where(running.view(B, 1), g_new, g)
        # how far this block moves each pair's kernel entries (log scale): absorbed by products
        # while the total stays within KERNEL_DRIFT, so the entries flushed to 0 stay below
        # e^KERNEL_DRIFT times the threshold; rebuilt by exp after large factors (low
        # temperatures, the first blocks) or a redone block
        absorb = (running & ~bad).view(B, 1)
        u_kept, v_kept = torch.where(absorb, u, 1.0), torch.where(absorb, v, 1.0)
        moved = u_kept.log().abs().amax(-1) + v_kept.log().abs().amax(-1)
        rebuild = running & (bad | (drift + moved > KERNEL_DRIFT))
        K.mul_(u_kept.unsqueeze(-1)).mul_(v_kept.unsqueeze(-2))
        drift = torch.where(rebuild, 0.0, drift + moved)
        if bool(rebuild.any()):  # overwrites those pairs' products whole
            index = rebuild.nonzero().flatten()
            K[index] = kernel(f[index], g[index], Cm[index])
        running = running & ~(row_err.masked_fill(~row_valid, 0.0).amax(-1) <= tol)
    if max_iter == 1:  # no scaling block ran: the log-domain start is all there is
        plan = torch.exp(f.unsqueeze(-1) + g.unsqueeze(-2) - Cm)
        running = (plan.sum(-1) - a).abs().masked_fill(~row_valid, 0.0).amax(-1) > tol
    return f, g, done, running


def _scaling_block(
    K: Tensor, a_col: Tensor, b_row: Tensor, steps: int, tiny: float, numpy: bool | None = None
):
    """``steps`` matrix-scaling iterations ``u = a / K v``, ``v = b / K^T u`` from ``v = 1``:
    ``(u [B, n, 1], v [B, m, 1])`` for ``K [B, n, m]``, ``a_col [B, n, 1]``, ``b_row [B, 1, m]``.

    Padded rows/columns of ``K`` are 0, so their factors need no masking inside the loop. On
    the CPU the loop runs in NumPy (matrix-vector products without allocations, ``K^T u`` as
    the row vector ``u^T K``, so no transposed copy: 0.17 s against torch bmm's 0.28 s for
    200 iterations on 32 x 201 x 201 here); elsewhere on torch column vectors, the stride
    layout that picks bmm's fast kernels. ``numpy`` None: NumPy exactly on the CPU.
    """
    if not (K.device.type == "cpu" if numpy is None else numpy):
        v = torch.ones_like(b_row).mT
        for _ in range(steps):
            u = torch.div(a_col, torch.bmm(K, v).clamp_min_(tiny))
            v = torch.div(b_row, torch.bmm(u.mT, K).clamp_min_(tiny)).mT
        return u, v
    kernel = K.contiguous().numpy()
    a, b = a_col.contiguous().numpy(), b_row.contiguous().numpy()
    batch = kernel.shape[0]
    u = np.empty(a.shape, dtype=kernel.dtype)  # [B, n, 1]
    v = np.ones(b.shape, dtype=kernel.dtype)  # [B, 1, m]
    u_row, v_col = u.reshape(batch, 1, -1), v.reshape(batch, -1, 1)  # views of the same data
    # errors: checked by the caller; one BLAS thread, as torch's own loop ran (NumPy's pool
    # is not bound by torch.set_num_threads, and 2 cores oversubscribe)
    with single_blas_thread(), np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        for _ in range(steps):
            np.matmul(kernel, v_col, out=u)
            np.maximum(u, tiny, out=u)
            np.divide(a, u, out=u)
            np.matmul(u_row, kernel, out=v)
            np.maximum(v, tiny, out=v)
            np.divide(b, v, out=v)
    return torch.from_numpy(u), torch.from_numpy(v_col)


def _settle_unconverged(plan, log_a, log_b, row_valid, col_valid, unconverged, done, tol):
    """Round the unconverged pairs' plans to their bounds; warn when one was far off."""
    a, b = log_a.exp() * row_valid, log_b.exp() * col_valid
    rows = (plan.sum(-1) - a).abs().masked_fill(~row_valid, 0.0).amax(-1)
    far = unconverged & (rows > SINKHORN_WARN_ERROR)
    if bool(far.any()):
        warnings.warn(
            f"sinkhorn: batch item(s) {far.nonzero().flatten().tolist()[:5]} did not converge "
            f"in {done} iterations (row marginal error {float(rows[far].max()):.2g}, tol "
            f"{tol:.2g}); the plan was scaled down to keep row and column sums <= 1 (raise "
            "max_iter or the temperature)",
            ConvergenceWarning,
            stacklevel=5,
        )
    return torch.where(unconverged.view(-1, 1, 1), _round_to_marginals(plan, a, b), plan)


def _round_to_marginals(plan: Tensor, a: Tensor, b: Tensor) -> Tensor:
    """Scale rows, then columns, down to at most their marginals ``a [B, n]``, ``b [B, m]``
    (Altschuler et al. 2017, first two steps of their rounding): an unconverged plan keeps
    the documented bounds (row and column sums <= the marginals)."""
    tiny = torch.finfo(plan.dtype).tiny
    plan = plan * (a / plan.sum(-1).clamp_min(tiny)).clamp(max=1.0).unsqueeze(-1)
    return plan * (b / plan.sum(-2).clamp_min(tiny)).clamp(max=1.0).unsqueeze(-2)


class _SinkhornPlan(torch.autograd.Function):
    """Entropic transport plan ``P = argmin <P, C> - H(P)`` with marginals ``a, b``.

    Backward by implicit differentiation of the optimality conditions (exact at the fixed
    point, memory independent of the iteration count): with ``W = G * P``,
    ``[x; y] = H^+ [W 1; W^T 1]``, ``H = [[diag(a), P], [P^T, diag(b)]]``,
    ``dC_ij = P_ij (x_i + y_j - G_ij)``.
    """

    @staticmethod
    def forward(ctx, C, log_a, log_b, valid, row_valid, col_valid, max_iter, tol):
        with torch.no_grad():
            f, g, done, unconverged = _sinkhorn_potentials(
                C, log_a, log_b, valid, row_valid, col_valid, max_iter, tol
            )
            plan = torch.exp(f.unsqueeze(-1) + g.unsqueeze(-2) - C.masked_fill(~valid, torch.inf))
            if bool(unconverged.any()):
                plan = _settle_unconverged(
                    plan, log_a, log_b, row_valid, col_valid, unconverged, done, tol
                )
        ctx.save_for_backward(plan, row_valid, col_valid)
        return plan

    @staticmethod
    def backward(ctx, grad):
        plan, row_valid, col_valid = ctx.saved_tensors
        W = grad * plan
        a = plan.sum(-1)
        b = plan.sum(-2)
        a_safe = torch.where(row_valid & (a > 0), a, torch.ones_like(a))
        cv = col_valid.to(plan.dtype)
        # Schur complement on the columns; 1 1^T (valid columns) fixes the gauge f + c, g - c
        S = torch.diag_embed(b) - plan.mT @ (plan / a_safe.unsqueeze(-1))
        S = S + cv.unsqueeze(-1) * cv.unsqueeze(-2) + torch.diag_embed(1.0 - cv)
        # A near-permutation plan has a barely connected support: S then has one near-null
        # direction per loosely coupled block, along which x_i + y_j is constant inside the
        # block and the plan is ~0 across blocks, so those directions barely enter dC. The
        # ridge (sqrt(eps) of the largest column mass) keeps them bounded; it shifts the
        # well-conditioned directions by a relative sqrt(eps) / gap.
        ridge = math.sqrt(torch.finfo(S.dtype).eps) * b.amax(-1).clamp_min(1.0)
        S = S + ridge.view(-1, 1, 1) * torch.eye(S.shape[-1], dtype=S.dtype, device=S.device)
        factor, info = torch.linalg.cholesky_ex(S)
        rhs = W.sum(-2) - (plan.mT @ (W.sum(-1) / a_safe).unsqueeze(-1)).squeeze(-1)
        rhs = (rhs * cv).unsqueeze(-1)
        if bool((info != 0).any()):  # pragma: no cover - S + ridge is positive definite
            y = torch.linalg.lstsq(S, rhs).solution.squeeze(-1)
        else:
            y = torch.cholesky_solve(rhs, factor).squeeze(-1)
        x = (W.sum(-1) - (plan @ y.unsqueeze(-1)).squeeze(-1)) / a_safe
        x = x * row_valid
        dC = plan * (x.unsqueeze(-1) + y.unsqueeze(-2) - grad)
        return dC, None, None, None, None, None, None, None


def sinkhorn(
    cost: Tensor,
    *,
    mask_s: Tensor | None = None,
    mask_t: Tensor | None = None,
    temperature: float = 0.05,
    max_iter: int = 200,
    tol: float = 1e-6,
    unmatched: float | None = None,
) -> Tensor:
    """Soft correspondence: masked entropic optimal transport (log-stabilised Sinkhorn).

    ``S = argmin_S <S, C> - eps H(S)`` with ``eps = temperature * mean(valid C)`` (so the
    temperature means the same at every cost scale). Marginals:

    - ``unmatched=None`` (the paper's rule, section 5): every sample of the smaller set has
      mass 1 and every sample of the larger set receives at most 1; the surplus
      ``|n - m|`` goes to a zero-cost dustbin. ``n == m`` gives a doubly stochastic matrix.
    - ``unmatched=u``: both sides get a dustbin at cost ``u * mean(valid C)``; any sample
      may stay (partly) unmatched, rows and columns sum to at most 1.

    Iterates until the row marginals are within ``max(tol, 32 eps_dtype)`` or ``max_iter``
    iterations; the gradient (implicit differentiation of the fixed point, memory
    independent of the iteration count) is exact at convergence, approximate otherwise.
    A pair that stops unconverged has its plan scaled down row- then column-wise so that
    every row and column still sums to at most 1; when a row was off by more than
    :data:`SINKHORN_WARN_ERROR` (very low temperatures need many iterations) it also gets a
    :class:`~unispec_torch.errors.ConvergenceWarning`.

    Args:
        cost: ``[B, n, m]`` finite costs; mask_s: bool ``[B, n]``; mask_t: bool ``[B, m]``.
        temperature, max_iter, tol, unmatched: see above.

    Returns:
        ``[B, n, m]`` soft matrix (0 on padding), dtype of ``cost``.

    Example:
        >>> S = sinkhorn(torch.rand(2, 5, 5), temperature=0.5)
        >>> torch.allclose(S.sum(-1), torch.ones(2, 5), atol=1e-4)
        True
    """
    check_float(cost, "cost", ndim=3, finite=False)
    B, n, m = cost.shape
    mask_s = check_mask(mask_s, "mask_s", B, n, cost.device)
    mask_t = check_mask(mask_t, "mask_t", B, m, cost.device)
    valid = pair_mask(mask_s, mask_t)
    check_float(cost, "cost", mask=valid)
    cost = cost.masked_fill(~valid, 0.0)
    temperature = check_number(temperature, "temperature")
    max_iter = check_int(max_iter, "max_iter")
    tol = check_number(tol, "tol")
    if unmatched is not None:
        unmatched = check_number(unmatched, "unmatched", positive=False)
    dtype, device = cost.dtype, cost.device
    scale = cost_scale(cost, mask_s, mask_t)
    scaled = cost / (temperature * scale).view(B, 1, 1)
    n_valid = mask_s.sum(-1).to(dtype)
    m_valid = mask_t.sum(-1).to(dtype)
    if unmatched is None:
        row_bin = (m_valid - n_valid).clamp_min(0.0)
        col_bin = (n_valid - m_valid).clamp_min(0.0)
        bin_cost = 0.0
        bin_bin = torch.zeros(B, dtype=torch.bool, device=device)
    else:
        row_bin, col_bin = m_valid, n_valid
        bin_cost = unmatched / temperature
        bin_bin = torch.ones(B, dtype=torch.bool, device=device)
    row_valid = torch.cat([mask_s, (row_bin > 0).unsqueeze(-1)], -1)
    col_valid = torch.cat([mask_t, (col_bin > 0).unsqueeze(-1)], -1)
    aug_valid = pair_mask(row_valid, col_valid)
    aug_valid[:, n, m] = bin_bin & row_valid[:, n] & col_valid[:, m]
    C = torch.full((B, n + 1, m + 1), bin_cost, dtype=dtype, device=device)
    C[:, :n, :m] = scaled
    C[:, n, m] = 0.0
    tiny = torch.finfo(dtype).tiny
    log_a = torch.cat(
        [
            torch.zeros_like(n_valid).unsqueeze(-1).expand(B, n),
            row_bin.clamp_min(tiny).log().unsqueeze(-1),
        ],
        -1,
    )
    log_b = torch.cat(
        [
            torch.zeros_like(m_valid).unsqueeze(-1).expand(B, m),
            col_bin.clamp_min(tiny).log().unsqueeze(-1),
        ],
        -1,
    )
    tol = max(tol, 32.0 * torch.finfo(dtype).eps)
    plan = _SinkhornPlan.apply(C, log_a, log_b, aug_valid, row_valid, col_valid, max_iter, tol)
    return plan[:, :n, :m] * valid


def hard_assignment(
    cost: Tensor,
    *,
    mask_s: Tensor | None = None,
    mask_t: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Hard correspondence: exact minimum-cost linear assignment per pair.

    Every sample of the smaller set is matched exactly once, every sample of the larger set
    at most once (paper section 5, rectangular case). **Runs on the CPU**: each pair's valid
    block is detached, copied to the host and solved by
    :func:`scipy.optimize.linear_sum_assignment`; the results are returned on the input's
    device. Not differentiable (use :func:`sinkhorn` for gradients).

    Args:
        cost: ``[B, n, m]`` finite costs; mask_s: bool ``[B, n]``; mask_t: bool ``[B, m]``.

    Returns:
        ``matrix [B, n, m]`` 0/1 in the dtype of ``cost``, and ``index [B, n]`` long: the
        matched target sample of each source sample, -1 when unmatched or padded.

    Example:
        >>> M, idx = hard_assignment(torch.tensor([[[1.0, 0.0], [0.0, 1.0]]]))
        >>> idx
        tensor([[1, 0]])
    """
    check_float(cost, "cost", ndim=3, finite=False)
    B, n, m = cost.shape
    mask_s = check_mask(mask_s, "mask_s", B, n, cost.device)
    mask_t = check_mask(mask_t, "mask_t", B, m, cost.device)
    valid = pair_mask_if_padded(mask_s, mask_t)
    check_float(cost, "cost", mask=valid)
    host = cost.detach().to("cpu", torch.float64).numpy()
    ms = mask_s.cpu().numpy()
    mt = mask_t.cpu().numpy()
    index = np.full((B, n), -1, dtype=np.int64)
    for b in range(B):
        rows = np.flatnonzero(ms[b])
        cols = np.flatnonzero(mt[b])
        block = host[b] if valid is None else host[b][np.ix_(rows, cols)]
        try:
            r, c = linear_sum_assignment(block)
        except ValueError as exc:  # pragma: no cover - inputs are validated finite
            raise SolverError(f"linear assignment failed on batch item {b}: {exc}") from exc
        index[b, rows[r]] = cols[c]
    index_t = torch.from_numpy(index).to(cost.device)
    matrix = torch.zeros(B, n, m + 1, dtype=cost.dtype, device=cost.device)
    matrix.scatter_(-1, torch.where(index_t >= 0, index_t, m).unsqueeze(-1), 1.0)
    return matrix[..., :m].contiguous(), index_t
