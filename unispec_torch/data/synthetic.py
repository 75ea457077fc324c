"""Random pose pairs of the embedded articulated shape as a dataset (exact identity ground truth).

Each item draws two random poses (and body proportions) of
:func:`unispec_torch.mesh.synthetic.articulated_shape` from its index, runs the per-mesh
transforms on both and returns a :class:`~unispec_torch.data.PairData` with identity ground
truth and the shape's mirror map (``sym_s``/``sym_t``). Deterministic per index; pass an
:class:`~unispec_torch.mesh.OperatorCache` to the transforms to compute each mesh once.

Example:
    >>> from torch_geometric.transforms import Compose
    >>> from unispec_torch.transforms import ComputeOperators, SamplePoints
    >>> pairs = SyntheticPairs(4, resolution=0, pre_transform=SamplePoints(10))
    >>> pair = pairs[1]
    >>> pair.sample_index_s.shape, bool((pair.gt_index_s == pair.gt_index_t).all())
    (torch.Size([10]), True)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch.utils.data import Dataset

from unispec_torch._checks import check_positive_int
from unispec_torch.data.pair import PairData
from unispec_torch.transforms._convert import mesh_to_data

__all__ = ["SyntheticPairs"]


class SyntheticPairs(Dataset):
    """``num_pairs`` random pose pairs of the procedural animal.

    Args:
        num_pairs: dataset length.
        resolution: subdivision level of the shape (0: 266, 1: about 1K, 2: about 3.5K
            vertices).
        pre_transform: per-mesh transform (``Data -> Data``), e.g. a ``Compose`` of the
            :mod:`unispec_torch.transforms`.
        transform: applied to the :class:`PairData`.
        seed: base seed; item ``i`` uses ``[seed, i]``.
        amplitude: pose amplitude of :func:`~unispec_torch.mesh.synthetic.random_pose`.
        vary_shape: draw the body proportions per item too (otherwise one animal).
    """

    def __init__(
        self,
        num_pairs: int,
        *,
        resolution: int = 1,
        pre_transform: Callable | None = None,
        transform: Callable | None = None,
        seed: int = 0,
        amplitude: float = 1.0,
        vary_shape: bool = True,
    ) -> None:
        self.num_pairs = check_positive_int(num_pairs, "num_pairs")
        self.resolution = resolution
        self.pre_transform = pre_transform
        self.transform = transform
        self.seed = seed
        self.amplitude = amplitude
        self.vary_shape = vary_shape

    def __len__(self) -> int:
        return self.num_pairs

    def __getitem__(self, index: int) -> PairData:
        from unispec_torch.mesh.synthetic import articulated_shape, random_pose, symmetry_map

        if not 0 <= index < self.num_pairs:
            raise IndexError(f"index {index} out of range for {self.num_pairs} pairs")
        rng = np.random.default_rng([self.seed, index])
        shape_seed = int(rng.integers(1 << 30)) if self.vary_shape else self.seed
        meshes = []
        for side in ("s", "t"):
            pose = random_pose(rng, amplitude=self.amplitude)
            mesh = articulated_shape(
                pose, seed=shape_seed, resolution=self.resolution,
                name=f"synthetic-{self.seed}-{index}-{side}",
            )
            data = mesh_to_data(mesh)
            meshes.append(self.pre_transform(data) if self.pre_transform else data)
        n = meshes[0].pos.shape[0]
        mirror = torch.from_numpy(symmetry_map(resolution=self.resolution))
        pair = PairData.from_meshes(
            *meshes,
            gt_index_s=torch.arange(n),
            gt_index_t=torch.arange(n),
            name=f"synthetic-{self.seed}-{index}",
        )
        pair.sym_s = mirror
        pair.sym_t = mirror.clone()
        return self.transform(pair) if self.transform else pair
