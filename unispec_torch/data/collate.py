"""Collate pairs of meshes into the padded, batch-first form the layers take.

The layers in :mod:`unispec_torch.functional` / :mod:`unispec_torch.nn` work on per-vertex
``[B, N, C]`` and per-sample ``[B, n, C]`` tensors with boolean masks; :func:`collate_pairs`
builds them from a list of :class:`~unispec_torch.data.PairData` (or a torch-geometric
``Batch`` of them) of any mix of vertex, sample and anchor counts. Padding is zero, padded
vertices get mass 0, padded index entries are 0 and masked out, so padding never changes a
result.

Example:
    >>> import torch
    >>> from unispec_torch.data import PairData, collate_pairs
    >>> def pair(n_s, n_t):
    ...     return PairData(pos_s=torch.rand(n_s, 3), sample_index_s=torch.arange(2),
    ...                     pos_t=torch.rand(n_t, 3), sample_index_t=torch.arange(3),
    ...                     gt_index_s=torch.arange(n_s), gt_index_t=torch.arange(n_s))
    >>> batch = collate_pairs([pair(4, 6), pair(5, 5)])
    >>> batch.source.pos.shape, batch.target.sample_mask.tolist()
    (torch.Size([2, 5, 3]), [[True, True, True], [True, True, True]])
    >>> batch.sample_gt.tolist()  # ground-truth target vertex of each source sample
    [[0, 1], [0, 1]]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import torch
from torch import Tensor
from torch_geometric.data import Batch

from unispec_torch.data.pair import PairData
from unispec_torch.errors import TensorError

__all__ = ["MeshBatch", "PairBatch", "collate_pairs", "PairCollater", "pad_sequence_2d"]


@dataclass
class MeshBatch:
    """One side (source or target) of a padded batch of pairs.

    ``N = max vertex count``, ``n = max sample count``, ``k = max anchor count``. Fields
    whose attribute is missing from the pairs are ``None``.

    Attributes:
        num_vertices: int64 ``[B]``.
        vertex_mask: bool ``[B, N]``.
        pos: float32 ``[B, N, 3]``.
        evals: float32 ``[B, K]`` (``K`` the largest count; padded with 0).
        eval_mask: bool ``[B, K]``, False for padded eigenpairs.
        evecs: float32 ``[B, N, K]``, zero on padding (rows and columns).
        mass: float32 ``[B, N]``, zero on padding.
        hks: float32 ``[B, N, T]``.
        sample_index: int64 ``[B, n]``, local vertex indices, 0 on padding.
        sample_mask: bool ``[B, n]``.
        sample_dist: float32 ``[B, n, n]`` geodesics among the samples.
        sample_vertex_dist: float32 ``[B, n, N]`` geodesics from the samples to every vertex.
        anchor_index: int64 ``[B, k]``; anchor_mask: bool ``[B, k]``.
        sym: int64 ``[B, N]`` mirror vertex of each vertex (-1 on padding).
    """

    num_vertices: Tensor
    vertex_mask: Tensor
    pos: Tensor | None = None
    evals: Tensor | None = None
    eval_mask: Tensor | None = None
    evecs: Tensor | None = None
    mass: Tensor | None = None
    hks: Tensor | None = None
    sample_index: Tensor | None = None
    sample_mask: Tensor | None = None
    sample_dist: Tensor | None = None
    sample_vertex_dist: Tensor | None = None
    anchor_index: Tensor | None = None
    anchor_mask: Tensor | None = None
    sym: Tensor | None = None

    def to(self, device=None, dtype: torch.dtype | None = None) -> MeshBatch:
        """Move every tensor to ``device``; floating tensors also cast to ``dtype``."""
        moved = {f.name: _move(getattr(self, f.name), device, dtype) for f in fields(self)}
        return MeshBatch(**moved)

    def gather_samples(self, per_vertex: Tensor) -> Tensor:
        """Per-vertex ``[B, N, C]`` -> per-sample ``[B, n, C]`` (zero on padded samples)."""
        if self.sample_index is None:
            raise TensorError("this batch has no sample_index: apply a sampling transform first")
        if per_vertex.dim() != 3 or per_vertex.shape[:2] != self.vertex_mask.shape:
            raise TensorError(
                f"per_vertex must be [B, N, C] with [B, N] = {list(self.vertex_mask.shape)}, "
                f"got {list(per_vertex.shape)}"
            )
        index = self.sample_index.unsqueeze(-1).expand(-1, -1, per_vertex.shape[-1])
        out = torch.gather(per_vertex, 1, index)
        return out * self.sample_mask.unsqueeze(-1).to(out.dtype)


def _move(value, device, dtype):
    if not isinstance(value, Tensor):
        return value
    if value.is_floating_point() and dtype is not None:
        return value.to(device=device, dtype=dtype)
    return value.to(device) if device is not None else value


@dataclass
class PairBatch:
    """A padded batch of pairs: ``source`` and ``target`` :class:`MeshBatch` plus ground truth.

    Attributes:
        source, target: the two sides.
        sample_gt: int64 ``[B, n_s]``: ground-truth target vertex of each source sample
            (-1 where unknown or padded), or ``None`` without ground truth.
        sample_gt_sym: int64 ``[B, n_s]``: the mirror of that vertex (-1 when unknown), when
            the target has a ``sym`` map.
        names: list of the pairs' ``name`` attributes (``None`` where absent).
    """

    source: MeshBatch
    target: MeshBatch
    sample_gt: Tensor | None = None
    sample_gt_sym: Tensor | None = None
    names: list | None = None

    @property
    def batch_size(self) -> int:
        return int(self.source.num_vertices.numel())

    def ground_truth_distances(self, *, mirrored: bool = False) -> tuple[Tensor, Tensor]:
        """Target geodesics from each source sample's true image to every target sample.

        Gathered from ``target.sample_vertex_dist`` (``[B, m, N_t]``, geodesics from the
        target samples), so no ``N x N`` matrix is ever formed.

        Args:
            mirrored: use the mirror image of the true vertex (``sample_gt_sym``) instead,
                for the symmetric-flip rate.

        Returns:
            (distances float32 ``[B, n, m]`` (0 where masked), mask bool ``[B, n]``: source
            samples with a known (mirrored) ground truth).
        """
        gt = self.sample_gt_sym if mirrored else self.sample_gt
        table = self.target.sample_vertex_dist
        if gt is None or table is None:
            raise TensorError(
                "ground_truth_distances needs ground truth"
                + (" with a target sym map" if mirrored else "")
                + " and target.sample_vertex_dist (SampleGeodesics(to='vertices'))"
            )
        m = table.shape[1]
        index = gt.clamp(min=0).unsqueeze(1).expand(-1, m, -1)  # [B, m, n]
        dist = torch.gather(table, 2, index).transpose(1, 2)  # [B, n, m]
        mask = gt >= 0
        keep = mask.unsqueeze(-1) & self.target.sample_mask.unsqueeze(1)
        return dist * keep.to(dist.dtype), mask

    def target_diameter(self) -> Tensor:
        """``[B]`` geodesic diameter estimate of each target: the largest finite distance
        from its samples (farthest-point samples include the extremities)."""
        table = self.target.sample_vertex_dist
        if table is None:
            raise TensorError("target_diameter needs target.sample_vertex_dist")
        finite = torch.isfinite(table) & self.target.sample_mask.unsqueeze(-1)
        return torch.where(finite, table, torch.zeros_like(table)).flatten(1).amax(-1)

    def to(self, device=None, dtype: torch.dtype | None = None) -> PairBatch:
        """Move both sides and the ground truth to ``device`` (floats cast to ``dtype``)."""
        return PairBatch(
            source=self.source.to(device, dtype),
            target=self.target.to(device, dtype),
            sample_gt=_move(self.sample_gt, device, dtype),
            sample_gt_sym=_move(self.sample_gt_sym, device, dtype),
            names=self.names,
        )


def pad_sequence_2d(values: Sequence[Tensor], fill: float = 0.0) -> Tensor:
    """Pad a list of ``[a_i, b_i, ...]`` tensors to ``[B, max a, max b, ...]`` with ``fill``."""
    if len(values) == 0:
        raise TensorError("cannot pad an empty list of tensors")
    dims = values[0].dim()
    if any(v.dim() != dims for v in values):
        raise TensorError(f"tensors to pad differ in rank: {[v.dim() for v in values]}")
    shape = [max(v.shape[d] for v in values) for d in range(dims)]
    out = values[0].new_full([len(values), *shape], fill)
    for i, v in enumerate(values):
        out[(i, *[slice(0, s) for s in v.shape])] = v
    return out


def _side_batch(pairs: Sequence[PairData], side: str) -> MeshBatch:
    def get(name):
        values = [getattr(p, f"{name}_{side}", None) for p in pairs]
        present = [v is not None for v in values]
        if not any(present):
            return None
        if not all(present):
            raise TensorError(
                f"attribute '{name}_{side}' is present in {sum(present)} of {len(pairs)} pairs"
            )
        return values

    counts = torch.tensor([p._side_count(side) for p in pairs], dtype=torch.long)
    max_n = int(counts.max())
    vertex_mask = torch.arange(max_n).unsqueeze(0) < counts.unsqueeze(1)
    out = MeshBatch(num_vertices=counts, vertex_mask=vertex_mask)
    for name in ("pos", "mass", "hks", "sample_dist", "sample_vertex_dist"):
        values = get(name)
        if values is not None:
            setattr(out, name, pad_sequence_2d([v.float() for v in values]))
    if out.mass is not None and out.mass.shape[1] != max_n:
        raise TensorError(f"mass_{side} has {out.mass.shape[1]} entries for {max_n} vertices")
    evals, evecs = get("evals"), get("evecs")
    if evals is not None:
        # different eigenpair counts: zero padding (a zero eigenvector column adds nothing to
        # a spectral sum) plus eval_mask for the ops that look at eigenvalues themselves
        out.evals = pad_sequence_2d([v.reshape(-1).float() for v in evals])
        lengths = torch.tensor([v.numel() for v in evals])
        out.eval_mask = torch.arange(out.evals.shape[1]).unsqueeze(0) < lengths.unsqueeze(1)
        if evecs is not None:
            out.evecs = pad_sequence_2d([v.float() for v in evecs])
            if out.evecs.shape[2] != out.evals.shape[1]:
                raise TensorError(f"evecs_{side} and evals_{side} disagree on the count K")
    for name in ("sample_index", "anchor_index"):
        values = get(name)
        if values is None:
            continue
        index = pad_sequence_2d([v.long().reshape(-1) for v in values], fill=0)
        lengths = torch.tensor([v.numel() for v in values])
        mask = torch.arange(index.shape[1]).unsqueeze(0) < lengths.unsqueeze(1)
        bad = (index >= counts.unsqueeze(1)) | (index < 0)
        if bool((bad & mask).any()):
            raise TensorError(f"{name}_{side} holds vertex indices outside [0, N)")
        setattr(out, name, index)
        setattr(out, name.replace("_index", "_mask"), mask)
    sym = get("sym")
    if sym is not None:
        out.sym = pad_sequence_2d([v.long() for v in sym], fill=-1)
    return out


def _sample_ground_truth(pairs: Sequence[PairData], source: MeshBatch, target: MeshBatch):
    if source.sample_index is None or any(
        getattr(p, "gt_index_s", None) is None for p in pairs
    ):
        return None, None
    gt = torch.full_like(source.sample_index, -1)
    for b, p in enumerate(pairs):
        lookup = torch.full((p._side_count("s"),), -1, dtype=torch.long)
        lookup[p.gt_index_s.long()] = p.gt_index_t.long()
        gt[b] = lookup[source.sample_index[b]]
    gt = torch.where(source.sample_mask, gt, torch.full_like(gt, -1))
    gt_sym = None
    if target.sym is not None:
        safe = gt.clamp(min=0)
        gt_sym = torch.gather(target.sym, 1, safe)
        gt_sym = torch.where(gt >= 0, gt_sym, torch.full_like(gt_sym, -1))
    return gt, gt_sym


def collate_pairs(pairs: Sequence[PairData] | Batch) -> PairBatch:
    """Pad a list (or torch-geometric ``Batch``) of pairs into a :class:`PairBatch`.

    Args:
        pairs: :class:`PairData` of any sizes; a ``Batch`` from torch-geometric's
            ``DataLoader`` is split back with ``to_data_list`` (which undoes the index
            increments through :meth:`PairData.__inc__`).

    Returns:
        :class:`PairBatch` with ``[B, ...]`` padded tensors and masks on both sides.

    Raises:
        TensorError: empty input, an attribute present in only some pairs, index attributes
            outside their mesh.
    """
    if isinstance(pairs, Batch):
        pairs = pairs.to_data_list()
    pairs = list(pairs)
    if len(pairs) == 0:
        raise TensorError("collate_pairs needs at least one pair, got 0")
    source = _side_batch(pairs, "s")
    target = _side_batch(pairs, "t")
    sample_gt, sample_gt_sym = _sample_ground_truth(pairs, source, target)
    names = [getattr(p, "name", None) for p in pairs]
    return PairBatch(source, target, sample_gt, sample_gt_sym, names)


class PairCollater:
    """``collate_fn`` for ``torch.utils.data.DataLoader`` giving a :class:`PairBatch`.

    Picklable, so it works with ``num_workers > 0``.

    Example:
        >>> from torch.utils.data import DataLoader
        >>> loader = DataLoader([], batch_size=8, collate_fn=PairCollater())
    """

    def __call__(self, pairs: Sequence[PairData]) -> PairBatch:
        return collate_pairs(pairs)
