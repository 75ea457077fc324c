"""nn embedding layer is a thin wrapper: same output as the functional op."""

import torch

import unispec_torch.nn as unn
from unispec_torch import functional as F


def test_embedding_layer_matches_functional():
    P = torch.rand(2, 7, 7, dtype=torch.float64)
    Q = torch.rand(2, 6, 6, dtype=torch.float64)
    R = torch.rand(2, 7, 6, dtype=torch.float64)
    ours = unn.UnifiedSpectralEmbedding(dim=3, balance=False)(P, Q, R)
    ref = F.unified_spectral_embedding(P, Q, R, dim=3, balance=False)
    for a, b in zip(ours, ref):
        torch.testing.assert_close(a, b)
