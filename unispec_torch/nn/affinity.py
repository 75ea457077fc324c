"""Affinity layers: thin wrappers of :mod:`unispec_torch.functional.affinity`."""

from __future__ import annotations

from torch import Tensor, nn

from unispec_torch.functional.affinity import gaussian_affinity, slh_orthogonalize, spatial_affinity


class ScottLonguetHigginsAffinity(nn.Module):
    """Signature affinity ``R = max(U V^T, 0)`` of ``R~ = exp(-|f_s - f_t|^2 / (2 sigma^2))``.

    ``sigma=None`` uses the median nearest-neighbour bandwidth;
    ``orthogonalize=False`` returns ``R~`` itself. See
    :func:`~unispec_torch.functional.gaussian_affinity` and
    :func:`~unispec_torch.functional.slh_orthogonalize`.

    Example:
        >>> import torch
        >>> ScottLonguetHigginsAffinity()(torch.rand(2, 5, 3), torch.rand(2, 6, 3)).shape
        torch.Size([2, 5, 6])
    """

    def __init__(
        self,
        sigma: float | None = None,
        *,
        orthogonalize: bool = True,
        clip: bool = True,
        rtol: float | None = None,
    ):
        super().__init__()
        self.sigma = sigma
        self.orthogonalize = orthogonalize
        self.clip = clip
        self.rtol = rtol

    def forward(
        self,
        features_s: Tensor,
        features_t: Tensor,
        *,
        mask_s: Tensor | None = None,
        mask_t: Tensor | None = None,
        sigma: Tensor | float | None = None,
    ) -> Tensor:
        sigma = self.sigma if sigma is None else sigma
        affinity = gaussian_affinity(features_s, features_t, sigma, mask_x=mask_s, mask_y=mask_t)
        if not self.orthogonalize:
            return affinity
        return slh_orthogonalize(
            affinity, mask_x=mask_s, mask_y=mask_t, clip=self.clip, rtol=self.rtol
        )

    def extra_repr(self) -> str:
        return f"sigma={self.sigma}, orthogonalize={self.orthogonalize}, clip={self.clip}"


class SpatialAffinity(nn.Module):
    """Within-shape affinity ``exp(-d^2 / (2 (w d_max)^2))`` with zero diagonal; see
    :func:`~unispec_torch.functional.spatial_affinity`.

    Example:
        >>> import torch
        >>> SpatialAffinity(1.0)(torch.tensor([[[0.0, 1.0], [1.0, 0.0]]]))[0, 0, 1]
        tensor(0.6065)
    """

    def __init__(self, weight: float = 0.05):
        super().__init__()
        self.weight = weight

    def forward(self, distances: Tensor, *, mask: Tensor | None = None) -> Tensor:
        return spatial_affinity(distances, self.weight, mask=mask)

    def extra_repr(self) -> str:
        return f"weight={self.weight}"
