"""Transform: feature-point samples of a mesh (geodesic farthest-point or importance sampling)."""

from __future__ import annotations

import numpy as np
import torch
from torch_geometric.data import Data
from torch_geometric.transforms import BaseTransform

from unispec_torch.errors import ConfigError, SamplingError
from unispec_torch.transforms._convert import as_cache, data_to_mesh

__all__ = ["SamplePoints"]


class SamplePoints(BaseTransform):
    """Pick ``num_samples`` vertices with :func:`unispec_torch.mesh.farthest_point_sampling`
    (``method="fps"``) or :func:`unispec_torch.mesh.importance_sampling` (``"importance"``,
    Hilaga et al. 2001, the paper's section 3).

    Stores on the ``Data``:
        - ``sample_index``: int64 ``[n]`` vertex indices (distinct), in sampling order.

    The geodesic distances the sampler computes on the way (``[n, N]``) are kept in the
    cache, where :class:`SampleGeodesics` finds them without a second solve.

    Args:
        num_samples: ``n``; a mesh with fewer vertices raises :class:`SamplingError`.
        method: ``"fps"`` or ``"importance"``.
        seed: the sampler's seed (FPS starts from an extremity vertex, so it is
            deterministic whatever the seed).
        geodesics: geodesic solver method (``"heat"``, ``"dijkstra"``, ``"exact"``).
        cache: an :class:`~unispec_torch.mesh.OperatorCache`, a folder, or ``None``.

    Example:
        >>> from unispec_torch.mesh.synthetic import articulated_shape
        >>> from unispec_torch.transforms import mesh_to_data
        >>> data = SamplePoints(10)(mesh_to_data(articulated_shape(resolution=0)))
        >>> data.sample_index.shape, data.sample_index.dtype
        (torch.Size([10]), torch.int64)
    """

    def __init__(
        self,
        num_samples: int = 200,
        *,
        method: str = "fps",
        seed: int = 0,
        geodesics: str = "heat",
        cache=None,
    ) -> None:
        if not isinstance(num_samples, int) or num_samples < 1:
            raise ConfigError(f"num_samples must be a positive int, got {num_samples!r}")
        if method not in ("fps", "importance"):
            raise ConfigError(f"method must be 'fps' or 'importance', got {method!r}")
        self.num_samples = num_samples
        self.method = method
        self.seed = seed
        self.geodesics = geodesics
        self.cache = cache

    def params(self) -> dict:
        return {"n": self.num_samples, "method": self.method, "seed": self.seed,
                "geodesics": self.geodesics}

    def sample(self, mesh) -> tuple[np.ndarray, np.ndarray]:
        """``(indices int64 [n], distances float64 [n, N])`` for a TriMesh, cached."""
        from unispec_torch.mesh import GeodesicSolver, farthest_point_sampling, importance_sampling

        if self.num_samples > mesh.num_vertices:
            raise SamplingError(
                f"cannot draw {self.num_samples} samples from a mesh of {mesh.num_vertices} "
                "vertices"
            )

        def compute():
            solver = GeodesicSolver(mesh, method=self.geodesics)
            sampler = farthest_point_sampling if self.method == "fps" else importance_sampling
            index, dist = sampler(mesh, self.num_samples, solver=solver, seed=self.seed)
            return np.asarray(index, dtype=np.int64), np.asarray(dist, dtype=np.float64)

        cache = as_cache(self.cache)
        if cache is None:
            return compute()
        return cache.get_or_compute(mesh, "samples", self.params(), compute)

    def forward(self, data: Data) -> Data:
        mesh = data_to_mesh(data, "SamplePoints")
        index, _ = self.sample(mesh)
        data.sample_index = torch.from_numpy(np.ascontiguousarray(index, dtype=np.int64))
        return data

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_samples={self.num_samples}, method={self.method!r})"
