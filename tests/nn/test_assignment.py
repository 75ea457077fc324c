"""nn correspondence heads are thin wrappers: same output as the functional ops."""

import torch

import unispec_torch.nn as unn
from unispec_torch import functional as F


def test_sinkhorn_and_hard_layers_match_functional():
    cost = torch.rand(2, 5, 6, dtype=torch.float64)
    soft = unn.SinkhornCorrespondence(temperature=0.2, unmatched=0.5)(cost)
    torch.testing.assert_close(soft, F.sinkhorn(cost, temperature=0.2, unmatched=0.5))
    matrix, index = unn.HardCorrespondence()(cost)
    ref_matrix, ref_index = F.hard_assignment(cost)
    torch.testing.assert_close(matrix, ref_matrix)
    torch.testing.assert_close(index, ref_index)
