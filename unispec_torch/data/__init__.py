"""torch-geometric data plumbing: pairs of meshes, padded batches, datasets, preprocessing."""

from unispec_torch.data.collate import MeshBatch, PairBatch, PairCollater, collate_pairs
from unispec_torch.data.pair import PairData

__all__ = ["PairData", "MeshBatch", "PairBatch", "PairCollater", "collate_pairs"]
