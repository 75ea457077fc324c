"""Padded collate: a batch of pairs of different sizes gives the layers' one-by-one outputs."""

from __future__ import annotations

import pytest
import torch
from torch_geometric.loader import DataLoader
from torch_geometric.transforms import Compose

from unispec_torch.data import PairData, collate_pairs
from unispec_torch.data.synthetic import SyntheticPairs
from unispec_torch.errors import TensorError
from unispec_torch.features import LearnedFeatureCorrespondence, SpectralFeatureNet
from unispec_torch.functional import heat_kernel_signature
from unispec_torch.nn import UnifiedSpectralCorrespondence
from unispec_torch.transforms import (
    ComputeOperators,
    HeatKernelSignature,
    SampleGeodesics,
    SamplePoints,
)


def _pairs():
    out = []
    for resolution, (k, n) in [(0, (20, 24)), (1, (30, 36))]:
        pre = Compose([ComputeOperators(k=k), HeatKernelSignature(8),
                       SamplePoints(n, start="random", seed=None), SampleGeodesics("both")])
        out.append(SyntheticPairs(1, resolution=resolution, pre_transform=pre, seed=resolution)[0])
    # a third pair whose two sides differ in size: the sample counts differ too
    a, b = out
    out.append(PairData.from_meshes(a.side("s"), b.side("t"),
                                    gt_index_s=torch.arange(0), gt_index_t=torch.arange(0)))
    return out


@pytest.fixture(scope="module")
def pairs():
    return _pairs()


def test_padding_layout(pairs):
    batch = collate_pairs(pairs)
    sizes = [p.num_vertices_s for p in pairs]
    assert batch.source.pos.shape == (3, max(sizes), 3)
    assert batch.source.vertex_mask.sum(1).tolist() == sizes
    assert batch.source.evals.shape == (3, 30)  # the largest K, zero padded
    assert batch.source.eval_mask.sum(1).tolist() == [20, 30, 20]
    assert batch.source.sample_mask.sum(1).tolist() == [24, 36, 24]
    assert batch.target.sample_mask.sum(1).tolist() == [24, 36, 36]
    assert float(batch.source.mass[0, sizes[0]:].abs().sum()) == 0.0  # padding has no mass
    assert batch.sample_gt[2].eq(-1).all()  # no ground truth for the mixed pair
    assert torch.equal(batch.sample_gt[0, :24], pairs[0].sample_index_s)  # identity
    dist, mask = batch.ground_truth_distances()
    assert dist.shape == (3, 36, 36) and mask.sum(1).tolist() == [24, 36, 0]
    # from the [m, N] table: distance from gt(i) to target sample j
    p = pairs[0]
    expected = p.sample_vertex_dist_t[:, p.sample_index_s].T
    torch.testing.assert_close(dist[0, :24, :24], expected)


def test_pyg_batch_collates_like_the_list(pairs):
    same_size = pairs[:1] * 2
    batch = next(iter(DataLoader(same_size, batch_size=2)))
    a, b = collate_pairs(batch), collate_pairs(same_size)
    assert torch.equal(a.source.sample_index, b.source.sample_index)
    assert torch.equal(a.target.evecs, b.target.evecs)


def test_batched_layers_equal_one_by_one(pairs):
    torch.manual_seed(0)
    model = LearnedFeatureCorrespondence(
        SpectralFeatureNet(in_channels=8, width=8, out_channels=6),
        UnifiedSpectralCorrespondence(dim=6),
    ).double()
    batch = collate_pairs(pairs).to(dtype=torch.float64)
    together = model(batch)
    hks = heat_kernel_signature(batch.source.evals, batch.source.evecs,
                                mask=batch.source.vertex_mask, eval_mask=batch.source.eval_mask)
    for b, pair in enumerate(pairs):
        alone_batch = collate_pairs([pair]).to(dtype=torch.float64)
        alone = model(alone_batch)
        n, m = alone.soft.shape[1:]
        # the SLH polar factor of a padded block differs from the unpadded one by ~1e-9
        # (float64 SVD round-off), which a sharp Sinkhorn amplifies to ~1e-5
        torch.testing.assert_close(together.affinity[b, :n, :m], alone.affinity[0], atol=1e-7,
                                   rtol=0, msg=f"pair {b}")
        torch.testing.assert_close(together.soft[b, :n, :m], alone.soft[0], atol=5e-4, rtol=0,
                                   msg=f"pair {b}")
        assert torch.equal(together.index[b, :n], alone.index[0])
        assert float(together.soft[b, n:].abs().sum() + together.soft[b, :, m:].abs().sum()) == 0
        features = model.sample_features(batch.source)[b, :n]
        torch.testing.assert_close(features, model.sample_features(alone_batch.source)[0])
        N = pair.num_vertices_s
        single_hks = heat_kernel_signature(alone_batch.source.evals, alone_batch.source.evecs)
        torch.testing.assert_close(hks[b, :N], single_hks[0])


def test_inconsistent_pairs_are_rejected(pairs):
    with pytest.raises(TensorError, match="at least one"):
        collate_pairs([])
    partial = pairs[0].clone()
    del partial.hks_s
    with pytest.raises(TensorError, match="hks_s"):
        collate_pairs([pairs[0], partial])
    bad = pairs[0].clone()
    bad.sample_index_s = bad.sample_index_s + 10_000
    with pytest.raises(TensorError, match="outside"):
        collate_pairs([bad])
