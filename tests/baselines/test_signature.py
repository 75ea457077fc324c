"""Tests of unispec_torch/baselines/signature.py (HKS matching, SLH-only assignment)."""

from __future__ import annotations

import pytest
import torch

from tests.baselines.conftest import accuracy, pad
from unispec_torch.baselines.signature import (
    HKSMatching,
    SLHAssignment,
    hks_matching,
    slh_assignment,
)
from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.functional import embedding_cost


@pytest.mark.parametrize("method", ["assignment", "nearest"])
def test_hks_recovers_a_shuffled_copy_of_a_mesh(sample_set, method):
    res = hks_matching(sample_set.hks, sample_set.hks_shuffled, method=method)
    assert accuracy(res.index, sample_set.truth) == 1.0
    assert torch.allclose(res.cost, embedding_cost(sample_set.hks, sample_set.hks_shuffled))


def test_nearest_is_many_to_one_and_assignment_is_one_to_one():
    h_s = torch.tensor([[[0.0], [0.1], [5.0]]])
    h_t = torch.tensor([[[0.0], [4.0], [9.0]]])
    nearest = HKSMatching("nearest")(h_s, h_t).index
    lap = HKSMatching("assignment")(h_s, h_t).index
    assert nearest.tolist() == [[0, 0, 1]]
    assert sorted(lap[0].tolist()) == [0, 1, 2]
    assert lap[0, 2] == 1 or lap[0, 2] == 2


@pytest.mark.parametrize("method", ["assignment", "nearest"])
def test_hks_padding_never_changes_a_result(synthetic_samples, method):
    h_s, h_t = synthetic_samples.hks, synthetic_samples.hks_shuffled
    n = h_s.shape[1]
    small_s = h_s[:, :60]
    small_t = h_t[:, 10:90]
    batch_s = torch.cat([h_s, pad(small_s, n, (1,), value=float("nan"))])
    batch_t = torch.cat([h_t, pad(small_t, n, (1,), value=-1e9)])
    mask_s = torch.stack([torch.ones(n, dtype=torch.bool), torch.arange(n) < 60])
    mask_t = torch.stack([torch.ones(n, dtype=torch.bool), torch.arange(n) < 80])
    res = hks_matching(batch_s, batch_t, mask_s=mask_s, mask_t=mask_t, method=method)
    alone = hks_matching(small_s, small_t, method=method)
    assert torch.equal(res.index[1, :60], alone.index[0])
    assert bool((res.index[1, 60:] == -1).all())
    assert accuracy(res.index[0], synthetic_samples.truth) == 1.0


def test_slh_recovers_a_shuffled_copy_of_a_mesh(sample_set):
    # geodesic distances to five samples as the signature, plus the HKS
    anchors = sample_set.dist[:, :, :5] / sample_set.scale
    perm = torch.argsort(sample_set.truth)  # target position -> source sample
    anchors_t = sample_set.dist_shuffled[:, :, torch.argsort(perm)[:5]] / sample_set.scale
    f_s = torch.cat([anchors, sample_set.hks / sample_set.hks.std()], -1)
    f_t = torch.cat([anchors_t, sample_set.hks_shuffled / sample_set.hks.std()], -1)
    res = SLHAssignment()(f_s, f_t)
    assert accuracy(res.index, sample_set.truth) == 1.0
    assert float(res.cost.max()) <= 0.0 and float(res.cost.min()) >= -1.0 - 1e-9


def test_slh_assignment_is_not_plain_signature_assignment():
    # SLH re-weights by the global structure: a row that is ambiguous in R~ follows the others
    f = torch.tensor([[[0.0], [1.0], [2.0]]])
    res = slh_assignment(f, f, sigma=0.8)
    assert res.index.tolist() == [[0, 1, 2]]
    unclipped = slh_assignment(f, f, sigma=0.8, clip=False)
    assert unclipped.index.tolist() == [[0, 1, 2]]
    assert float(unclipped.cost.max()) > 0  # negative entries of R* kept without the clip


def test_bad_inputs_raise():
    with pytest.raises(ConfigError, match="method"):
        hks_matching(torch.rand(1, 3, 2), torch.rand(1, 3, 2), method="greedy")
    with pytest.raises(ConfigError, match="method"):
        HKSMatching("greedy")
    with pytest.raises(TensorError, match="NaN"):
        hks_matching(torch.full((1, 3, 2), float("nan")), torch.rand(1, 3, 2))
    with pytest.raises(TensorError, match="batch sizes"):
        slh_assignment(torch.rand(1, 3, 2), torch.rand(2, 3, 2))
    with pytest.raises(TensorError):
        slh_assignment(torch.rand(1, 3, 2), torch.rand(1, 3, 2), sigma=-1.0)
