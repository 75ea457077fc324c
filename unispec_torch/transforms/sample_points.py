"""Transform: feature-point samples of a mesh (geodesic farthest-point or importance sampling)."""

from __future__ import annotations

import hashlib

import numpy as np
import torch
from torch_geometric.data import Data
from torch_geometric.transforms import BaseTransform

from unispec_torch._checks import check_choice, check_positive_int
from unispec_torch.errors import SamplingError
from unispec_torch.transforms._convert import as_cache, data_to_mesh, remember_fields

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
        start: FPS start, ``"extremity"`` (deterministic) or ``"random"`` (seeded).
        seed: the seed of importance sampling and of ``start="random"``; ``None`` derives it
            from the mesh's coordinates, so two meshes (e.g. the two sides of a training pair)
            get independent samples while each result stays reproducible.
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
        start: str = "extremity",
        seed: int | None = 0,
        geodesics: str = "heat",
        cache=None,
    ) -> None:
        self.num_samples = check_positive_int(num_samples, "num_samples")
        check_choice(method, "method", ("fps", "importance"))
        check_choice(start, "start", ("extremity", "random"))
        self.method = method
        self.start = start
        self.seed = seed
        self.geodesics = geodesics
        self.cache = cache

    def _seed(self, mesh) -> int:
        if self.seed is not None:
            return int(self.seed)
        digest = hashlib.sha1(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
        return int.from_bytes(digest.digest()[:4], "little")

    def params(self, mesh) -> dict:
        return {"n": self.num_samples, "method": self.method, "start": self.start,
                "seed": self._seed(mesh), "geodesics": self.geodesics}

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
            seed = self._seed(mesh)
            if self.method == "fps":
                index, dist = farthest_point_sampling(
                    mesh, self.num_samples, solver=solver, start=self.start, seed=seed
                )
            else:
                index, dist = importance_sampling(mesh, self.num_samples, solver=solver, seed=seed)
            return np.asarray(index, dtype=np.int64), np.asarray(dist, dtype=np.float64)

        cache = as_cache(self.cache)
        if cache is None:
            index, dist = compute()
        else:
            index, dist = cache.get_or_compute(mesh, "samples", self.params(mesh), compute)
        remember_fields(mesh, self.geodesics, index, dist)
        return index, dist

    def forward(self, data: Data) -> Data:
        mesh = data_to_mesh(data, "SamplePoints")
        index, _ = self.sample(mesh)
        data.sample_index = torch.from_numpy(np.ascontiguousarray(index, dtype=np.int64))
        return data

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_samples={self.num_samples}, method={self.method!r})"
