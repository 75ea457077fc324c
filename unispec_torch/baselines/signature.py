r"""Signature-only baselines: HKS matching and SLH-only assignment (no embedding).

- :func:`hks_matching`: the cost ``C_ij = ||h_i^S - h_j^T||_2`` between the samples' heat
  kernel signatures, matched by linear assignment (``method="assignment"``, one-to-one) or
  by nearest neighbour (``method="nearest"``, many-to-one allowed).
- :func:`slh_assignment`: the Scott-Longuet-Higgins affinity of the paper's section 6.2,
  ``R = max(U V^T, 0)`` of ``R~_ij = exp(-||f_i^S - f_j^T||^2 / 2 sigma^2)``, assigned
  directly by maximising ``sum_i R_{i, pi(i)}``: the paper's pipeline without the unified
  embedding (background notes section 11, pitfall 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from unispec_torch._checks import check_choice
from unispec_torch.baselines._common import check_pair, check_points
from unispec_torch.functional import (
    embedding_cost,
    gaussian_affinity,
    hard_assignment,
    slh_orthogonalize,
)
from unispec_torch.functional._validation import pair_mask

_METHODS = ("assignment", "nearest")


@dataclass
class SignatureMatchResult:
    """Output of :func:`hks_matching` and :func:`slh_assignment`.

    Attributes:
        index: ``[B, n]`` long matched target sample per source sample (-1 unmatched/padded).
        cost: ``[B, n, m]`` the cost that was minimised (0 on padding).
    """

    index: Tensor
    cost: Tensor


def _match(cost: Tensor, mask_s: Tensor, mask_t: Tensor, method: str) -> Tensor:
    if method == "assignment":
        return hard_assignment(cost, mask_s=mask_s, mask_t=mask_t)[1]
    # "nearest" (the callers checked the method)
    filled = cost.masked_fill(~pair_mask(mask_s, mask_t), float("inf"))
    index = filled.argmin(-1)
    return torch.where(mask_s, index, torch.full_like(index, -1))


def hks_matching(
    hks_s: Tensor,
    hks_t: Tensor,
    *,
    mask_s: Tensor | None = None,
    mask_t: Tensor | None = None,
    method: str = "assignment",
) -> SignatureMatchResult:
    """Match samples by the L2 distance of their heat kernel signatures.

    Use comparable signatures on both sides, e.g. the scaled log-HKS of
    :func:`unispec_torch.functional.heat_kernel_signature` (``scaled=True, log=True``) at
    the same diffusion times.

    Args:
        hks_s: ``[B, n, T]`` float source signatures; hks_t: ``[B, m, T]`` target.
        mask_s, mask_t: ``[B, n]`` / ``[B, m]`` bool.
        method: ``"assignment"`` (linear assignment, one-to-one) or ``"nearest"``.

    Returns:
        :class:`SignatureMatchResult` with ``cost = ||h_i^S - h_j^T||_2``.

    Example:
        >>> h = torch.rand(1, 20, 8)
        >>> perm = torch.randperm(20)
        >>> res = hks_matching(h, h[:, perm])
        >>> bool((perm[res.index[0]] == torch.arange(20)).all())
        True
    """
    check_choice(method, "method", _METHODS)
    mask_s = check_points("hks_s", hks_s, mask_s)
    mask_t = check_points("hks_t", hks_t, mask_t)
    check_pair(hks_s, hks_t, ("hks_s", "hks_t"))
    cost = embedding_cost(hks_s, hks_t, mask_s=mask_s, mask_t=mask_t)
    return SignatureMatchResult(index=_match(cost, mask_s, mask_t, method), cost=cost)


def slh_assignment(
    features_s: Tensor,
    features_t: Tensor,
    *,
    mask_s: Tensor | None = None,
    mask_t: Tensor | None = None,
    sigma: Tensor | float | None = None,
    clip: bool = True,
) -> SignatureMatchResult:
    """Assignment on the SLH affinity of two signature sets, without the embedding.

    Args:
        features_s: ``[B, n, C]`` float signatures (e.g. the combined HKS + geodesic field of
            :func:`unispec_torch.functional.combine_signature_pair`); features_t: ``[B, m, C]``.
        mask_s, mask_t: ``[B, n]`` / ``[B, m]`` bool.
        sigma: Gaussian width, float or ``[B]``; None = the median nearest-neighbour
            heuristic (:func:`unispec_torch.functional.median_nn_bandwidth`).
        clip: the paper's ``R = max(R*, 0)``.

    Returns:
        :class:`SignatureMatchResult` with ``cost = -R`` (padding 0), one-to-one ``index``.

    Example:
        >>> f = torch.rand(1, 15, 4)
        >>> perm = torch.randperm(15)
        >>> res = slh_assignment(f, f[:, perm])
        >>> bool((perm[res.index[0]] == torch.arange(15)).all())
        True
    """
    mask_s = check_points("features_s", features_s, mask_s)
    mask_t = check_points("features_t", features_t, mask_t)
    check_pair(features_s, features_t, ("features_s", "features_t"))
    affinity = gaussian_affinity(features_s, features_t, sigma, mask_x=mask_s, mask_y=mask_t)
    slh = slh_orthogonalize(affinity, mask_x=mask_s, mask_y=mask_t, clip=clip)
    cost = -slh
    index = hard_assignment(cost, mask_s=mask_s, mask_t=mask_t)[1]
    return SignatureMatchResult(index=index, cost=cost)


class HKSMatching(nn.Module):
    """Module form of :func:`hks_matching` (stores ``method``).

    Example:
        >>> h = torch.rand(2, 10, 4)
        >>> HKSMatching("nearest")(h, h).index.shape
        torch.Size([2, 10])
    """

    def __init__(self, method: str = "assignment") -> None:
        super().__init__()
        check_choice(method, "method", _METHODS)
        self.method = method

    def forward(self, hks_s, hks_t, *, mask_s=None, mask_t=None) -> SignatureMatchResult:
        return hks_matching(hks_s, hks_t, mask_s=mask_s, mask_t=mask_t, method=self.method)

    def extra_repr(self) -> str:
        return f"method={self.method!r}"


class SLHAssignment(nn.Module):
    """Module form of :func:`slh_assignment` (stores ``sigma`` and ``clip``).

    Example:
        >>> f = torch.rand(1, 10, 3)
        >>> SLHAssignment()(f, f).index.shape
        torch.Size([1, 10])
    """

    def __init__(self, sigma: float | None = None, clip: bool = True) -> None:
        super().__init__()
        self.sigma = sigma
        self.clip = clip

    def forward(self, features_s, features_t, *, mask_s=None, mask_t=None):
        return slh_assignment(
            features_s,
            features_t,
            mask_s=mask_s,
            mask_t=mask_t,
            sigma=self.sigma,
            clip=self.clip,
        )

    def extra_repr(self) -> str:
        return f"sigma={self.sigma}, clip={self.clip}"
