"""Embedding layer: thin wrapper of :mod:`unispec_torch.functional.embedding`."""

from __future__ import annotations

from torch import Tensor, nn

from unispec_torch.functional.embedding import unified_spectral_embedding


class UnifiedSpectralEmbedding(nn.Module):
    """Joint spectral coordinates from ``P``, ``Q``, ``R``; see
    :func:`~unispec_torch.functional.unified_spectral_embedding`.

    Example:
        >>> import torch
        >>> P = torch.ones(1, 6, 6) - torch.eye(6)
        >>> U_s, U_t, evals = UnifiedSpectralEmbedding(dim=2)(P, P, torch.eye(6)[None])
        >>> evals.shape
        torch.Size([1, 2])
    """

    def __init__(
        self,
        dim: int = 10,
        *,
        balance: bool = True,
        trivial_tol: float | None = None,
        gap_tol: float | None = None,
    ):
        super().__init__()
        self.dim = dim
        self.balance = balance
        self.trivial_tol = trivial_tol
        self.gap_tol = gap_tol

    def forward(
        self,
        P: Tensor,
        Q: Tensor,
        R: Tensor,
        *,
        mask_s: Tensor | None = None,
        mask_t: Tensor | None = None,
    ) -> tuple[Tensor, Tensor, Tensor]:
        return unified_spectral_embedding(
            P,
            Q,
            R,
            mask_s=mask_s,
            mask_t=mask_t,
            dim=self.dim,
            balance=self.balance,
            trivial_tol=self.trivial_tol,
            gap_tol=self.gap_tol,
        )

    def extra_repr(self) -> str:
        return f"dim={self.dim}, balance={self.balance}"
