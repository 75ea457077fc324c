"""Correspondence heads: thin wrappers of :mod:`unispec_torch.functional.assignment`."""

from __future__ import annotations

from torch import Tensor, nn

from unispec_torch.functional.assignment import hard_assignment, sinkhorn


class SinkhornCorrespondence(nn.Module):
    """Soft correspondence from a cost matrix; see :func:`~unispec_torch.functional.sinkhorn`.

    Example:
        >>> import torch
        >>> SinkhornCorrespondence()(torch.rand(2, 4, 4)).shape
        torch.Size([2, 4, 4])
    """

    def __init__(
        self,
        temperature: float = 0.05,
        *,
        max_iter: int = 200,
        tol: float = 1e-6,
        unmatched: float | None = None,
    ):
        super().__init__()
        self.temperature = temperature
        self.max_iter = max_iter
        self.tol = tol
        self.unmatched = unmatched

    def forward(
        self, cost: Tensor, *, mask_s: Tensor | None = None, mask_t: Tensor | None = None
    ) -> Tensor:
        return sinkhorn(
            cost,
            mask_s=mask_s,
            mask_t=mask_t,
            temperature=self.temperature,
            max_iter=self.max_iter,
            tol=self.tol,
            unmatched=self.unmatched,
        )

    def extra_repr(self) -> str:
        return (
            f"temperature={self.temperature}, max_iter={self.max_iter}, unmatched={self.unmatched}"
        )


class HardCorrespondence(nn.Module):
    """Exact linear assignment (CPU, scipy); see :func:`~unispec_torch.functional.hard_assignment`.

    Example:
        >>> import torch
        >>> matrix, index = HardCorrespondence()(torch.tensor([[[1.0, 0.0], [0.0, 1.0]]]))
        >>> index
        tensor([[1, 0]])
    """

    def forward(
        self, cost: Tensor, *, mask_s: Tensor | None = None, mask_t: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        return hard_assignment(cost, mask_s=mask_s, mask_t=mask_t)
