"""Transform: geodesic distances from the samples, among them (``[n, n]``) or to every vertex."""

from __future__ import annotations

import numpy as np
import torch
from torch_geometric.data import Data
from torch_geometric.transforms import BaseTransform

from unispec_torch._checks import check_choice
from unispec_torch.errors import MeshError
from unispec_torch.transforms._convert import as_cache, data_to_mesh, recall_fields

__all__ = ["SampleGeodesics"]


class SampleGeodesics(BaseTransform):
    """Geodesics from ``data.sample_index`` with :class:`unispec_torch.mesh.GeodesicSolver`.

    Stores on the ``Data`` (float32, infinite across connected components):
        - ``sample_dist``: ``[n, n]`` among the samples, symmetrised ``(D + D^T) / 2``
          (the heat method is not exactly symmetric), zero diagonal. With ``to="samples"``
          or ``"both"``.
        - ``sample_vertex_dist``: ``[n, N]`` from each sample to every vertex. With
          ``to="vertices"`` or ``"both"``. This is what training-time metrics gather from:
          never an ``N x N`` matrix.

    Args:
        to: ``"samples"``, ``"vertices"`` or ``"both"``.
        method: solver method (``"heat"``, ``"dijkstra"``, ``"exact"``).
        cache: an :class:`~unispec_torch.mesh.OperatorCache`, a folder, or ``None``.

    Example:
        >>> from unispec_torch.mesh.synthetic import articulated_shape
        >>> from unispec_torch.transforms import SamplePoints, mesh_to_data
        >>> mesh = articulated_shape(resolution=0)
        >>> data = SampleGeodesics(to="both")(SamplePoints(10)(mesh_to_data(mesh)))
        >>> data.sample_dist.shape, data.sample_vertex_dist.shape == (10, mesh.num_vertices)
        (torch.Size([10, 10]), True)
    """

    def __init__(self, to: str = "samples", *, method: str = "heat", cache=None) -> None:
        check_choice(to, "to", ("samples", "vertices", "both"))
        self.to = to
        self.method = method
        self.cache = cache

    def distances(self, mesh, index: np.ndarray) -> np.ndarray:
        """float64 ``[n, N]`` from the given vertices, cached by mesh, method and indices.

        When :class:`SamplePoints` just computed (or loaded) the fields of these samples with
        the same method, they are taken from it: neither solved again nor cached twice (0.92 s
        per 5K mesh, and a second copy of ``[n, N]`` in the cache).
        """
        from unispec_torch.mesh import GeodesicSolver

        recent = recall_fields(mesh, self.method, index)
        if recent is not None:
            return recent

        def compute():
            return GeodesicSolver(mesh, method=self.method).distances(index)

        cache = as_cache(self.cache)
        if cache is None:
            return compute()
        params = {"method": self.method, "sources": [int(i) for i in index]}
        return cache.get_or_compute(mesh, "sample_geodesics", params, compute)

    def forward(self, data: Data) -> Data:
        index = getattr(data, "sample_index", None)
        if index is None:
            raise MeshError("SampleGeodesics needs data.sample_index: apply SamplePoints first")
        mesh = data_to_mesh(data, "SampleGeodesics")
        index = index.long().cpu().numpy()
        dist = np.asarray(self.distances(mesh, index), dtype=np.float64)
        if dist.shape != (len(index), mesh.num_vertices):
            expected = (len(index), mesh.num_vertices)
            raise MeshError(f"solver returned distances of shape {dist.shape}, expected {expected}")
        if self.to in ("samples", "both"):
            among = dist[:, index]
            among = 0.5 * (among + among.T)
            np.fill_diagonal(among, 0.0)
            data.sample_dist = torch.from_numpy(among.astype(np.float32))
        if self.to in ("vertices", "both"):
            data.sample_vertex_dist = torch.from_numpy(dist.astype(np.float32))
        return data

    def __repr__(self) -> str:
        return f"{type(self).__name__}(to={self.to!r}, method={self.method!r})"
