"""The full correspondence module: same result as the functional composition, and it
trains a feature network (gradients reach the network's parameters)."""

import pytest
import torch

import unispec_torch.nn as unn
from unispec_torch import functional as F
from unispec_torch.errors import TensorError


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

def _random_dist(n: int) -> torch.Tensor:
    x = torch.rand(1, n, 3, generator=torch.Generator().manual_seed(n))
    return torch.cdist(x, x)


def test_missing_sample_distances_name_the_argument():
    f = torch.randn(1, 20, 4)
    with pytest.raises(TensorError, match="dist_s must be a torch.Tensor, got NoneType"):
        unn.UnifiedSpectralCorrespondence(hard=False)(f, f, None, _random_dist(20))


def test_per_vertex_features_get_a_shape_error_not_a_nan():
    vertices = torch.randn(1, 50, 4)
    with pytest.raises(TensorError, match="features_s has 50 rows.*per sample"):
        dist = _random_dist(20)
        unn.UnifiedSpectralCorrespondence(hard=False)(vertices, vertices, dist, dist)


def test_learned_feature_correspondence_names_a_missing_sample_dist():
    from types import SimpleNamespace

    from unispec_torch.features import LearnedFeatureCorrespondence

    side = SimpleNamespace(sample_dist=None)
    with pytest.raises(TensorError, match="source has no sample_dist.*SampleGeodesics"):
        LearnedFeatureCorrespondence()(SimpleNamespace(source=side, target=side))
