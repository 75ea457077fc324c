"""Transform: heat kernel signature of every vertex from the stored eigenbasis."""

from __future__ import annotations

import torch
from torch_geometric.data import Data
from torch_geometric.transforms import BaseTransform

from unispec_torch._checks import check_positive_int
from unispec_torch.errors import MeshError

__all__ = ["HeatKernelSignature"]


class HeatKernelSignature(BaseTransform):
    r"""Per-vertex HKS (Sun, Ovsjanikov, Guibas 2009) through
    :func:`unispec_torch.functional.heat_kernel_signature`.

    :math:`h(x, t) = \sum_k e^{-\lambda_k t} \phi_k(x)^2`, optionally divided by the heat
    trace :math:`\sum_k e^{-\lambda_k t}` (``scaled``) and logged (``log``). Times are
    given or log-spaced in :math:`[4\ln 10/\lambda_{max}, 4\ln 10/\lambda_1]` per shape.
    Needs ``evals`` and ``evecs`` (:class:`ComputeOperators` first).

    Stores on the ``Data``:
        - ``hks``: float32 ``[N, T]``.
        - ``hks_times``: float32 ``[T]``, the times used.

    Args:
        num_times: ``T`` when ``times`` is None.
        times: optional fixed ``[T]`` times.
        scaled: divide by the heat trace (removes the dependence on area).
        log: store ``log h``.

    Example:
        >>> from unispec_torch.mesh.synthetic import articulated_shape
        >>> from unispec_torch.transforms import ComputeOperators, mesh_to_data
        >>> mesh = articulated_shape(resolution=0)
        >>> data = ComputeOperators(k=20)(mesh_to_data(mesh))
        >>> HeatKernelSignature(num_times=8)(data).hks.shape == (mesh.num_vertices, 8)
        True
    """

    def __init__(
        self,
        num_times: int = 16,
        *,
        times: torch.Tensor | None = None,
        scaled: bool = True,
        log: bool = False,
    ) -> None:
        if times is None:
            check_positive_int(num_times, "num_times")
        if times is not None:
            times = torch.as_tensor(times, dtype=torch.float64).reshape(-1)
        self.num_times = num_times
        self.times = times
        self.scaled = scaled
        self.log = log

    def forward(self, data: Data) -> Data:
        from unispec_torch.functional import heat_kernel_signature, hks_times

        evals = getattr(data, "evals", None)
        evecs = getattr(data, "evecs", None)
        if evals is None or evecs is None:
            raise MeshError("HeatKernelSignature needs data.evals and data.evecs: apply "
                            "ComputeOperators first")
        # float64 for the sums, stored as float32
        evals64 = evals.double().reshape(1, -1)
        times = self.times if self.times is not None else hks_times(evals64, self.num_times)[0]
        hks = heat_kernel_signature(
            evals64, evecs.double().unsqueeze(0), times, scaled=self.scaled, log=self.log
        )
        data.hks = hks[0].float()
        data.hks_times = times.float()
        return data

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(num_times={self.num_times}, scaled={self.scaled}, "
                f"log={self.log})")
