"""nn signature layers are thin wrappers: same output as the functional op."""

import torch

import unispec_torch.nn as unn
from unispec_torch import functional as F


def test_heat_kernel_signature_layer_matches_functional():
    evals = torch.tensor([[0.0, 0.5, 2.0, 3.0]], dtype=torch.float64)
    evecs = torch.randn(1, 6, 4, dtype=torch.float64)
    layer = unn.HeatKernelSignature(num_times=5, scaled=True, log=True)
    expected = F.heat_kernel_signature(evals, evecs, num_times=5, scaled=True, log=True)
    torch.testing.assert_close(layer(evals, evecs), expected)
    assert "num_times=5" in repr(layer) and len(list(layer.parameters())) == 0


def test_geodesic_field_layer_matches_functional():
    dist = torch.rand(2, 5, 3)
    anchor_mask = torch.tensor([[True, False, True], [True, True, True]])
    out = unn.GeodesicFieldSignature()(dist, torch.tensor([2.0, 4.0]), anchor_mask=anchor_mask)
    torch.testing.assert_close(
        out, F.geodesic_field(dist, torch.tensor([2.0, 4.0]), anchor_mask=anchor_mask)
    )
    assert (out[0, :, 1] == 0).all()
