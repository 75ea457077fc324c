"""PairData: index attributes shifted by their own side's vertex count when batched."""

from __future__ import annotations

import torch
from torch_geometric.loader import DataLoader

from unispec_torch.data import PairData


def random_pair(n_s: int, n_t: int, n: int = 4, k: int = 3, seed: int = 0) -> PairData:
    g = torch.Generator().manual_seed(seed)
    return PairData(
        pos_s=torch.rand(n_s, 3, generator=g),
        face_s=torch.randint(0, n_s, (3, 2 * n_s), generator=g),
        evals_s=torch.rand(6, generator=g),
        evecs_s=torch.rand(n_s, 6, generator=g),
        mass_s=torch.rand(n_s, generator=g),
        sample_index_s=torch.randperm(n_s, generator=g)[:n],
        sample_dist_s=torch.rand(n, n, generator=g),
        sample_vertex_dist_s=torch.rand(n, n_s, generator=g),
        anchor_index_s=torch.randperm(n_s, generator=g)[:k],
        pos_t=torch.rand(n_t, 3, generator=g),
        face_t=torch.randint(0, n_t, (3, 2 * n_t), generator=g),
        evals_t=torch.rand(6, generator=g),
        evecs_t=torch.rand(n_t, 6, generator=g),
        mass_t=torch.rand(n_t, generator=g),
        sample_index_t=torch.randperm(n_t, generator=g)[:n],
        sample_dist_t=torch.rand(n, n, generator=g),
        sample_vertex_dist_t=torch.rand(n, n_t, generator=g),
        anchor_index_t=torch.randperm(n_t, generator=g)[:k],
        sym_t=torch.randperm(n_t, generator=g),
        gt_index_s=torch.arange(n_s),
        gt_index_t=torch.randint(0, n_t, (n_s,), generator=g),
        name=f"pair{seed}",
    )


def test_pyg_dataloader_increments_each_side_by_its_own_vertex_count():
    pairs = [random_pair(10, 7, seed=0), random_pair(5, 12, seed=1), random_pair(8, 8, seed=2)]
    batch = next(iter(DataLoader(pairs, batch_size=3)))
    off_s = torch.tensor([0, 10, 15])
    off_t = torch.tensor([0, 7, 19])
    for i, p in enumerate(pairs):
        for key, offset in [
            ("face_s", off_s), ("sample_index_s", off_s), ("anchor_index_s", off_s),
            ("gt_index_s", off_s), ("face_t", off_t), ("sample_index_t", off_t),
            ("anchor_index_t", off_t), ("gt_index_t", off_t), ("sym_t", off_t),
        ]:
            value = getattr(p, key)
            start = sum(getattr(q, key).shape[-1] for q in pairs[:i])
            got = batch[key][..., start : start + value.shape[-1]]
            assert torch.equal(got, value + offset[i]), key
    assert batch.pos_s.shape == (23, 3) and batch.pos_t.shape == (27, 3)
    assert batch.evals_s.shape == (3, 6)  # stacked, one row per pair
    assert batch.sample_dist_t.shape == (3, 4, 4)
    assert batch.sample_vertex_dist_s.shape == (4, 23)  # vertices along the last dim
    assert batch.num_nodes == 50
    assert batch.name == ["pair0", "pair1", "pair2"]
    # splitting the batch undoes the increments exactly
    for p, q in zip(pairs, batch.to_data_list()):
        for key in p.keys():
            if isinstance(p[key], torch.Tensor):
                assert torch.equal(p[key], q[key]), key


def test_from_meshes_and_side_round_trip():
    pair = random_pair(6, 9)
    source, target = pair.side("s"), pair.side("t")
    assert torch.equal(source.face, pair.face_s) and torch.equal(target.sym, pair.sym_t)
    assert "gt_index" not in source
    again = PairData.from_meshes(source, target, gt_index_s=pair.gt_index_s,
                                 gt_index_t=pair.gt_index_t)
    assert again.num_vertices_s == 6 and again.num_vertices_t == 9
    assert torch.equal(again.sample_index_t, pair.sample_index_t)
