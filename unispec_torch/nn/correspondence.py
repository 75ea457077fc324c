"""The full correspondence layer: thin wrapper of
:func:`~unispec_torch.functional.unified_spectral_correspondence`."""

from __future__ import annotations

from torch import Tensor, nn

from unispec_torch.functional.correspondence import (
    CorrespondenceResult,
    unified_spectral_correspondence,
)


class UnifiedSpectralCorrespondence(nn.Module):
    """Signatures + geodesic distances of a batch of pairs -> soft / hard correspondence.

    Holds the hyper-parameters of
    :func:`~unispec_torch.functional.unified_spectral_correspondence`; the features may
    come from a network (the soft output backpropagates into them).

    Example:
        >>> import torch
        >>> f = torch.rand(1, 30, 4); d = torch.cdist(f, f)
        >>> UnifiedSpectralCorrespondence(dim=4)(f, f, d, d).index.shape
        torch.Size([1, 30])
    """

    def __init__(
        self,
        *,
        spatial_weight: float = 0.05,
        sigma: float | None = None,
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
    ):
        super().__init__()
        self.options = dict(
            spatial_weight=spatial_weight,
            sigma=sigma,
            dim=dim,
            orthogonalize=orthogonalize,
            clip=clip,
            balance=balance,
            temperature=temperature,
            max_iter=max_iter,
            tol=tol,
            unmatched=unmatched,
            soft=soft,
            hard=hard,
        )

    def forward(
        self,
        features_s: Tensor,
        features_t: Tensor,
        dist_s: Tensor,
        dist_t: Tensor,
        *,
        mask_s: Tensor | None = None,
        mask_t: Tensor | None = None,
    ) -> CorrespondenceResult:
        return unified_spectral_correspondence(
            features_s, features_t, dist_s, dist_t, mask_s=mask_s, mask_t=mask_t, **self.options
        )

    def extra_repr(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.options.items())
