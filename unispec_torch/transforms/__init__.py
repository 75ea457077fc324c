"""torch-geometric transforms: per-mesh preprocessing for the learning layers.

Each is a :class:`torch_geometric.transforms.BaseTransform` on ``Data(pos [N, 3], face [3, F])``
and composes with :class:`torch_geometric.transforms.Compose`::

    from torch_geometric.transforms import Compose
    from unispec_torch.transforms import (ComputeOperators, HeatKernelSignature,
                                          SamplePoints, SampleGeodesics)
    pre = Compose([ComputeOperators(k=100, cache="cache/"), HeatKernelSignature(16),
                   SamplePoints(200, cache="cache/"), SampleGeodesics("both", cache="cache/")])

:class:`PairAnchors` works on a :class:`~unispec_torch.data.PairData`.
"""

from unispec_torch.transforms._convert import data_to_mesh, mesh_to_data
from unispec_torch.transforms.compute_operators import ComputeOperators
from unispec_torch.transforms.heat_kernel_signature import HeatKernelSignature
from unispec_torch.transforms.pair_anchors import PairAnchors
from unispec_torch.transforms.sample_geodesics import SampleGeodesics
from unispec_torch.transforms.sample_points import SamplePoints

__all__ = [
    "ComputeOperators",
    "HeatKernelSignature",
    "SamplePoints",
    "SampleGeodesics",
    "PairAnchors",
    "data_to_mesh",
    "mesh_to_data",
]
