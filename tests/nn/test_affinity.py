"""nn affinity layers are thin wrappers: same output as the functional ops."""

import torch

import unispec_torch.nn as unn
from unispec_torch import functional as F


def test_slh_affinity_layer_matches_functional():
    x, y = torch.rand(2, 6, 3, dtype=torch.float64), torch.rand(2, 7, 3, dtype=torch.float64)
    layer = unn.ScottLonguetHigginsAffinity(sigma=0.4)
    expected = F.slh_orthogonalize(F.gaussian_affinity(x, y, 0.4))
    torch.testing.assert_close(layer(x, y), expected)
    raw = unn.ScottLonguetHigginsAffinity(orthogonalize=False)(x, y)
    torch.testing.assert_close(raw, F.gaussian_affinity(x, y))


def test_spatial_affinity_layer_matches_functional():
    pts = torch.rand(1, 8, 3, dtype=torch.float64)
    d = torch.cdist(pts, pts)
    torch.testing.assert_close(unn.SpatialAffinity(0.2)(d), F.spatial_affinity(d, 0.2))
