"""Transform: Laplace-Beltrami eigenpairs and lumped mass of a mesh (float32 storage)."""

from __future__ import annotations

from torch_geometric.data import Data
from torch_geometric.transforms import BaseTransform

from unispec_torch._checks import check_choice, check_positive_int
from unispec_torch.transforms._convert import as_cache, data_to_mesh

__all__ = ["ComputeOperators"]


class ComputeOperators(BaseTransform):
    r"""Compute the Laplacian eigenbasis with :func:`unispec_torch.mesh.compute_operators`.

    Solves :math:`L \phi = \lambda M \phi` (robust or cotangent Laplacian ``L``, lumped mass
    ``M``) for the ``k`` smallest eigenpairs, normalised so that
    :math:`\phi^T M \phi = I`; computed in float64, stored in float32.

    Stores on the ``Data``:
        - ``evals``: float32 ``[K]`` ascending (one ~0 per connected component).
        - ``evecs``: float32 ``[N, K]`` mass-orthonormal eigenvectors.
        - ``mass``: float32 ``[N]`` lumped vertex areas (> 0).

    Args:
        k: number of eigenpairs ``K``.
        method: ``"robust"`` (intrinsic Delaunay, valid on non-manifold meshes) or ``"cotan"``.
        cache: an :class:`~unispec_torch.mesh.OperatorCache`, a folder for one, or ``None``;
            results are keyed by the mesh's content and these parameters.

    Example:
        >>> import torch
        >>> from unispec_torch.mesh.synthetic import articulated_shape
        >>> from unispec_torch.transforms import ComputeOperators, mesh_to_data
        >>> mesh = articulated_shape(resolution=0)
        >>> data = ComputeOperators(k=20)(mesh_to_data(mesh))
        >>> data.evals.shape, data.evecs.shape == (mesh.num_vertices, 20), data.evecs.dtype
        (torch.Size([20]), True, torch.float32)
    """

    def __init__(self, k: int = 100, *, method: str = "robust", cache=None) -> None:
        self.k = check_positive_int(k, "k")
        check_choice(method, "method", ("robust", "cotan"))
        self.method = method
        self.cache = cache

    def forward(self, data: Data) -> Data:
        from unispec_torch.mesh import compute_operators

        mesh = data_to_mesh(data, "ComputeOperators")
        ops = compute_operators(mesh, k=self.k, method=self.method, cache=as_cache(self.cache))
        tensors = ops.to_torch()
        data.evals = tensors["evals"]
        data.evecs = tensors["evecs"]
        data.mass = tensors["mass"]
        return data

    def __repr__(self) -> str:
        return f"{type(self).__name__}(k={self.k}, method={self.method!r})"
