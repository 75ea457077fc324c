"""The whole correspondence stage as one differentiable composition (paper sections 4-6):
signature affinity -> SLH -> spatial affinities -> unified embedding -> cost -> soft / hard.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from unispec_torch.errors import TensorError
from unispec_torch.functional._validation import (
    check_int,
    check_mask,
    check_number,
    check_shape,
)
from unispec_torch.functional.affinity import (
    _check_pair,
    gaussian_affinity,
    median_nn_bandwidth,
    slh_orthogonalize,
    spatial_affinity,
)
from unispec_torch.functional.assignment import embedding_cost, hard_assignment, sinkhorn
from unispec_torch.functional.embedding import unified_spectral_embedding


@dataclass
class CorrespondenceResult:
    """Output of :func:`unified_spectral_correspondence` (``B`` pairs, ``n`` / ``m`` samples).

    Attributes:
        soft: ``[B, n, m]`` Sinkhorn matrix (differentiable), or None when not requested.
        hard: ``[B, n, m]`` 0/1 exact assignment, or None.
        index: ``[B, n]`` long, matched target sample per source sample (-1 = none), or None.
        embedding_s: ``[B, n, d]``; embedding_t: ``[B, m, d]`` joint spectral coordinates.
        cost: ``[B, n, m]`` embedding distances.
        evals: ``[B, d]`` kept eigenvalues of ``L u = lambda D u``.
        sigma: ``[B]`` signature bandwidth used.
        affinity: ``[B, n, m]`` the cross block ``R`` (after SLH and clipping, before balance).
    """

    soft: Tensor | None
    hard: Tensor | None
    index: Tensor | None
    embedding_s: Tensor
    embedding_t: Tensor
    cost: Tensor
    evals: Tensor
    sigma: Tensor
    affinity: Tensor


def unified_spectral_correspondence(
    features_s: Tensor,
    features_t: Tensor,
    dist_s: Tensor,
    dist_t: Tensor,
    *,
    mask_s: Tensor | None = None,
    mask_t: Tensor | None = None,
    spatial_weight: float = 0.05,
    sigma: float | Tensor | None = None,
    dim: int = 10,
    orthogonalize: bool = True,
    clip: bool = True,
    balance: bool = True,
    temperature: float = 0.05,
    max_iter: int = 200,
    tol: float = 1e-6,
    unmatched: float | None = None,
    soft: bool = True,
    hard: bool = True,
) -> CorrespondenceResult:
    """Unified spectral correspondence of a batch of shape pairs (Wu, Shou, Liu).

    1. ``R~ = exp(-||f_i^S - f_j^T||^2 / (2 sigma^2))`` (:func:`gaussian_affinity`; ``sigma``
       None = :func:`median_nn_bandwidth`), 2. ``R = max(U V^T, 0)``
       (:func:`slh_orthogonalize`, skipped with ``orthogonalize=False``), 3. ``P``, ``Q`` by
       :func:`spatial_affinity` with ``w = spatial_weight``, 4. :func:`unified_spectral_embedding`,
       5. :func:`embedding_cost`, 6. :func:`sinkhorn` (soft) and :func:`hard_assignment`
       (hard, CPU). The paper's literal constants are ``spatial_weight=0.005, sigma=0.005,
       balance=False``; the defaults follow background notes section 12.

    ``features_*`` may be any per-sample features (HKS + geodesic field, or the output of a
    network): the soft output is differentiable with respect to them and to the distances.

    Args:
        features_s: ``[B, n, C]``; features_t: ``[B, m, C]``.
        dist_s: ``[B, n, n]``; dist_t: ``[B, m, m]`` within-shape geodesic distances.
        mask_s: bool ``[B, n]``; mask_t: bool ``[B, m]``.
        Other keywords: see the composed functions.

    Returns:
        :class:`CorrespondenceResult`.

    Example:
        >>> f = torch.rand(1, 30, 4); d = torch.cdist(f, f)
        >>> res = unified_spectral_correspondence(f, f, d, d, dim=4)
        >>> res.soft.shape, res.index.shape
        (torch.Size([1, 30, 30]), torch.Size([1, 30]))
    """
    features_s, features_t, mask_s, mask_t = _check_pair(
        features_s, features_t, mask_s, mask_t, names=("features_s", "features_t")
    )
    B, n, _ = features_s.shape
    m = features_t.shape[1]
    for name, dist, rows, side in (
        ("dist_s", dist_s, n, "features_s"),
        ("dist_t", dist_t, m, "features_t"),
    ):
        square = isinstance(dist, Tensor) and dist.dim() == 3 and dist.shape[1] == dist.shape[2]
        if square and dist.shape[0] == B and dist.shape[1] != rows:
            # the usual mistake: per-vertex features where per-sample ones belong
            raise TensorError(
                f"{side} has {rows} rows but {name} is [{B}, {dist.shape[1]}, {dist.shape[2]}]: "
                f"the features must be per sample (one row per row of {name}); gather them "
                f"at the samples first"
            )
        check_shape(dist, name, (B, rows, rows))
    mask_s = check_mask(mask_s, "mask_s", B, n, features_s.device)
    dim = check_int(dim, "dim")  # before any work: 2.5 would fail in the eigensolver
    temperature = check_number(temperature, "temperature")
    if sigma is None:
        sigma = median_nn_bandwidth(features_s, features_t, mask_x=mask_s, mask_y=mask_t)
    elif not isinstance(sigma, Tensor):
        sigma = torch.full(
            (B,), check_number(sigma, "sigma"), dtype=features_s.dtype, device=features_s.device
        )
    affinity = gaussian_affinity(features_s, features_t, sigma, mask_x=mask_s, mask_y=mask_t)
    if orthogonalize:
        affinity = slh_orthogonalize(affinity, mask_x=mask_s, mask_y=mask_t, clip=clip)
    P = spatial_affinity(dist_s, spatial_weight, mask=mask_s)
    Q = spatial_affinity(dist_t, spatial_weight, mask=mask_t)
    U_s, U_t, evals = unified_spectral_embedding(
        P, Q, affinity, mask_s=mask_s, mask_t=mask_t, dim=dim, balance=balance
    )
    cost = embedding_cost(U_s, U_t, mask_s=mask_s, mask_t=mask_t)
    soft_matrix = None
    if soft:
        soft_matrix = sinkhorn(
            cost,
            mask_s=mask_s,
            mask_t=mask_t,
            temperature=temperature,
            max_iter=max_iter,
            tol=tol,
            unmatched=unmatched,
        )
    hard_matrix = index = None
    if hard:
        hard_matrix, index = hard_assignment(cost, mask_s=mask_s, mask_t=mask_t)
    return CorrespondenceResult(
        soft=soft_matrix,
        hard=hard_matrix,
        index=index,
        embedding_s=U_s,
        embedding_t=U_t,
        cost=cost,
        evals=evals,
        sigma=sigma,
        affinity=affinity,
    )
