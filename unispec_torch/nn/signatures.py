"""Signature layers: thin wrappers of :mod:`unispec_torch.functional.signatures`."""

from __future__ import annotations

from torch import Tensor, nn

from unispec_torch.functional.signatures import geodesic_field, heat_kernel_signature


class HeatKernelSignature(nn.Module):
    """Heat kernel signature layer; see :func:`~unispec_torch.functional.heat_kernel_signature`.

    Example:
        >>> import torch
        >>> layer = HeatKernelSignature(num_times=4, log=True)
        >>> evals = torch.tensor([[0.0, 1.0, 2.0]]); evecs = torch.eye(3)[None]
        >>> layer(evals, evecs).shape
        torch.Size([1, 3, 4])
    """

    def __init__(self, num_times: int = 16, *, scaled: bool = True, log: bool = False):
        super().__init__()
        self.num_times = num_times
        self.scaled = scaled
        self.log = log

    def forward(
        self,
        evals: Tensor,
        evecs: Tensor,
        times: Tensor | None = None,
        *,
        mask: Tensor | None = None,
        eval_mask: Tensor | None = None,
    ) -> Tensor:
        return heat_kernel_signature(
            evals,
            evecs,
            times,
            num_times=self.num_times,
            scaled=self.scaled,
            log=self.log,
            mask=mask,
            eval_mask=eval_mask,
        )

    def extra_repr(self) -> str:
        return f"num_times={self.num_times}, scaled={self.scaled}, log={self.log}"


class GeodesicFieldSignature(nn.Module):
    """Geodesic field layer; see :func:`~unispec_torch.functional.geodesic_field`.

    Example:
        >>> import torch
        >>> GeodesicFieldSignature()(torch.tensor([[[1.0, 2.0]]]), torch.tensor([4.0]))
        tensor([[[0.2500, 0.5000]]])
    """

    def forward(
        self,
        anchor_distances: Tensor,
        d_max: Tensor | float,
        *,
        anchor_mask: Tensor | None = None,
        mask: Tensor | None = None,
    ) -> Tensor:
        return geodesic_field(anchor_distances, d_max, anchor_mask=anchor_mask, mask=mask)
