"""The full correspondence module: same result as the functional composition, and it
trains a feature network (gradients reach the network's parameters)."""

import torch

import unispec_torch.nn as unn
from unispec_torch import functional as F


def test_module_matches_functional_and_backpropagates():
    torch.manual_seed(0)
    pts = torch.randn(1, 30, 3)
    perm = torch.randperm(30)
    d_s, d_t = torch.cdist(pts, pts), torch.cdist(pts[:, perm], pts[:, perm])
    net = torch.nn.Linear(3, 5)
    layer = unn.UnifiedSpectralCorrespondence(spatial_weight=0.2, dim=5, temperature=0.1)
    res = layer(net(pts), net(pts[:, perm]), d_s, d_t)
    ref = F.unified_spectral_correspondence(
        net(pts), net(pts[:, perm]), d_s, d_t, spatial_weight=0.2, dim=5, temperature=0.1
    )
    torch.testing.assert_close(res.soft, ref.soft)
    torch.testing.assert_close(res.index, ref.index)
    assert (res.index[0] == torch.argsort(perm)).float().mean() == 1.0
    res.soft[0, torch.arange(30), torch.argsort(perm)].log().mean().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())
    assert "dim=5" in repr(layer)
