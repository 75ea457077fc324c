"""Chunked nearest-neighbour searches between spectral embeddings.

``index[i] = argmin_j ||query[i] - reference[j]||``, never with all ``N_q x N_r`` distances
at once (at most ``max_block`` entries):

- :func:`nearest_neighbor`: exact, in row chunks (``||q||^2 - 2 q.r + ||r||^2``);
  ``_mutual_nearest_neighbors`` gives both directions in one pass;
- :func:`cell_nearest_neighbor`: approximate, through cells of the reference (an inverted
  file: each query searches the members of its ``probes`` nearest cell centroids);
- :func:`graph_nearest_neighbor`: greedy descent along the reference mesh's edges
  (:func:`vertex_neighbors`) from a start vertex, which polishes an approximate search.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from unispec_torch.dense._checks import (
    _check_indices,
    _check_query_reference,
    _check_size,
)
from unispec_torch.errors import TensorError

#: default largest block (entries) of a distance matrix held at once by the NN searches
MAX_BLOCK = 1 << 22


def nearest_neighbor(
    query: Tensor,
    reference: Tensor,
    *,
    chunk_size: int | None = None,
    max_block: int = MAX_BLOCK,
    return_distance: bool = False,
):
    """Exact Euclidean nearest neighbour of every query row among the reference rows.

    ``index[i] = argmin_j ||query[i] - reference[j]||``, computed in row chunks of at most
    ``chunk_size`` queries (default: ``max_block // N_r``), so at most ``chunk_size x N_r``
    distances exist at a time; the result does not depend on the chunking.

    Args:
        query: float ``[N_q, k]``; reference: float ``[N_r, k]`` (same dtype and device).
        chunk_size: queries per chunk (``None``: from ``max_block``).
        max_block: largest number of distance entries held at once.
        return_distance: also return the squared distances ``[N_q]``.

    Returns:
        long ``[N_q]`` (and float ``[N_q]`` with ``return_distance``).

    Example:
        >>> ref = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
        >>> nearest_neighbor(torch.tensor([[0.9, 0.1], [0.1, 1.5]]), ref)
        tensor([1, 2])
    """
    _check_query_reference(query, reference)
    n_r = reference.shape[0]
    if chunk_size is None:
        chunk_size = max(1, int(max_block) // n_r)
    chunk_size = _check_size(chunk_size, "chunk_size")
    return _nearest_neighbor(query, reference, chunk_size, return_distance)


def _nearest_neighbor(
    query: Tensor,
    reference: Tensor,
    chunk_size: int | None = None,
    return_distance: bool = False,
    max_block: int = MAX_BLOCK,
):
    """Unchecked :func:`nearest_neighbor` (inner loops validate once, outside)."""
    n_q, n_r = query.shape[0], reference.shape[0]
    if chunk_size is None:
        chunk_size = max(1, int(max_block) // n_r)
    ref_sq = (reference * reference).sum(1)
    ref_t = reference.T.contiguous()
    index = torch.empty(n_q, dtype=torch.long, device=query.device)
    best = torch.empty(n_q, dtype=query.dtype, device=query.device) if return_distance else None
    for start in range(0, n_q, chunk_size):
        q = query[start : start + chunk_size]
        # ||q - r||^2 = ||q||^2 - 2 q.r + ||r||^2; ||q||^2 does not change the argmin
        block = torch.addmm(ref_sq, q, ref_t, alpha=-2.0)
        arg = _row_argmin(block)
        index[start : start + chunk_size] = arg
        if return_distance:
            value = block.gather(1, arg[:, None])[:, 0]
            best[start : start + chunk_size] = value + (q * q).sum(1)
    if return_distance:
        return index, best.clamp_min(0.0)
    return index


def _row_argmin(block: Tensor) -> Tensor:
    """``block.argmin(1)``; on the CPU through NumPy, whose row argmin is about 5x faster than
    torch's (11 against 2 ms on a 1048 x 4000 float32 block, one thread)."""
    if block.device.type != "cpu":
        return block.argmin(dim=1)
    return torch.from_numpy(block.detach().numpy().argmin(axis=1))


#: rows per group of :func:`_column_min`'s first pass (16 was the fastest of 8 / 16 / 32)
_COLUMN_GROUP = 16


def _column_min(block: Tensor) -> tuple[Tensor, Tensor]:
    """``block.min(dim=0)`` (values, first row of each column's minimum); on the CPU in two
    NumPy passes, about 4.6x faster than torch's column reduction (7 against 34 ms on a
    1048 x 4000 float32 block, one thread): the minimum over groups of contiguous rows (an
    elementwise pass), the first group that holds it, then the first row inside that group.
    Same values and indices as torch, ties included, for blocks without NaN (the searches'
    blocks are finite; a NaN in the rows after the last whole group is skipped here)."""
    if block.device.type != "cpu" or block.dtype not in (torch.float32, torch.float64):
        return block.min(dim=0)
    b = block.detach().numpy()
    rows, cols = b.shape
    columns = np.arange(cols)
    full = rows // _COLUMN_GROUP * _COLUMN_GROUP
    index = np.zeros(cols, dtype=np.int64)
    value = np.full(cols, np.inf, dtype=b.dtype)
    if full:
        groups = b[:full].reshape(-1, _COLUMN_GROUP, cols)
        group = groups.min(axis=1).argmin(axis=0)
        index = group * _COLUMN_GROUP + groups[group, :, columns].argmin(axis=1)
        value = b[index, columns]
    if full < rows:  # the rows after the last whole group; a tie keeps the earlier row
        tail = b[full:].argmin(axis=0)
        tail_value = b[full + tail, columns]
        better = tail_value < value
        index = np.where(better, full + tail, index)
        value = np.where(better, tail_value, value)
    return torch.from_numpy(value), torch.from_numpy(index)


def _mutual_nearest_neighbors(query: Tensor, reference: Tensor, max_block: int = MAX_BLOCK):
    """Nearest reference of every query and nearest query of every reference, one pass."""
    n_q, n_r = query.shape[0], reference.shape[0]
    chunk_size = max(1, int(max_block) // n_r)
    ref_sq = (reference * reference).sum(1)
    ref_t = reference.T.contiguous()
    forward = torch.empty(n_q, dtype=torch.long, device=query.device)
    back_value = torch.full((n_r,), float("inf"), dtype=query.dtype, device=query.device)
    back = torch.zeros(n_r, dtype=torch.long, device=query.device)
    for start in range(0, n_q, chunk_size):
        q = query[start : start + chunk_size]
        block = torch.addmm(ref_sq, q, ref_t, alpha=-2.0)
        forward[start : start + chunk_size] = _row_argmin(block)
        # the row term ||q||^2 matters for the column-wise minimum
        block.add_((q * q).sum(1, keepdim=True))
        value, arg = _column_min(block)
        better = value < back_value
        back_value = torch.where(better, value, back_value)
        back = torch.where(better, arg + start, back)
    return forward, back


def vertex_neighbors(faces, num_vertices: int, *, device=None) -> Tensor:
    """Padded one-ring of every vertex: long ``[N, D]``, ``-1`` padding, ``D`` = max degree.

    Args:
        faces: int ``[F, 3]`` (numpy or torch); num_vertices: ``N``.

    Example:
        >>> vertex_neighbors(torch.tensor([[0, 1, 2]]), 3)
        tensor([[1, 2],
                [0, 2],
                [0, 1]])
    """
    f = _faces_numpy(faces, num_vertices)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    edges = np.concatenate([edges, edges[:, ::-1]])
    edges = np.unique(edges, axis=0)
    return _padded_rows(edges[:, 0], edges[:, 1], num_vertices, device)


def _faces_numpy(faces, num_vertices: int) -> np.ndarray:
    f = faces.detach().cpu().numpy() if isinstance(faces, Tensor) else np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise TensorError(f"faces must be an integer [F, 3] array, got {f.dtype} {f.shape}")
    if len(f) == 0:
        raise TensorError("faces is empty")
    if f.min() < 0 or f.max() >= num_vertices:
        raise TensorError(f"faces index outside [0, {num_vertices}) (range {f.min()}..{f.max()})")
    return f.astype(np.int64)


def _padded_rows(rows: np.ndarray, values: np.ndarray, n: int, device) -> Tensor:
    """Group ``values`` by ``rows`` (sorted by row) into a ``-1``-padded ``[n, D]`` tensor."""
    order = np.argsort(rows, kind="stable")
    rows, values = rows[order], values[order]
    counts = np.bincount(rows, minlength=n)
    width = max(1, int(counts.max()))
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    position = np.arange(len(rows)) - offsets[rows]
    out = np.full((n, width), -1, dtype=np.int64)
    out[rows, position] = values
    return torch.from_numpy(out).to(device)


def cell_nearest_neighbor(
    query: Tensor,
    reference: Tensor,
    *,
    num_cells: int | None = None,
    probes: int = 16,
    seed: int = 0,
    max_block: int = MAX_BLOCK,
) -> Tensor:
    """Approximate nearest neighbours through cells of the reference (an inverted file).

    ``num_cells`` reference rows are drawn as centroids and every reference row joins the
    cell of its nearest centroid. A query is first assigned to its nearest centroid ``c``;
    its candidates are the members of the ``probes`` cells whose centroids are nearest to
    ``c``, and the nearest candidate is returned. Queries sharing ``c`` share the candidate
    block, so the work is dense matrix products of about ``N_q x (probes N_r / num_cells)``
    entries instead of ``N_q x N_r``; with a smooth embedding (spectral coordinates) it agrees
    with :func:`nearest_neighbor` nearly everywhere.

    Args:
        query: float ``[N_q, k]``; reference: float ``[N_r, k]``.
        num_cells: centroids (default ``N_r / 64``, at least 1); probes: cells searched.
        seed: seed of the centroid draw.

    Returns:
        long ``[N_q]``.
    """
    _check_query_reference(query, reference)
    n_r = reference.shape[0]
    num_cells = max(1, n_r // 64) if num_cells is None else _check_size(num_cells, "num_cells")
    probes = _check_size(probes, "probes")
    generator = torch.Generator().manual_seed(int(seed))
    centroids = torch.randperm(n_r, generator=generator)[: min(num_cells, n_r)]
    return _cell_nearest_neighbor(query, reference, centroids.to(query.device), probes, max_block)


def _cell_nearest_neighbor(query, reference, centroids, probes=16, max_block=MAX_BLOCK):
    """Unchecked :func:`cell_nearest_neighbor` with given centroid rows."""
    n_r, device = reference.shape[0], query.device
    cent = reference[centroids]
    n_c = cent.shape[0]
    probes = min(probes, n_c)
    owner = _nearest_neighbor(reference, cent, max_block=max_block)
    members = _padded_rows(owner.cpu().numpy(), np.arange(n_r), n_c, device)  # [n_c, W]
    sizes = (members >= 0).sum(1)
    near = _nearest_k(cent, cent, probes, max_block)  # [n_c, probes], itself first
    home = _nearest_neighbor(query, cent, max_block=max_block)
    order = torch.argsort(home)
    counts = torch.bincount(home, minlength=n_c).cpu().tolist()
    result = torch.empty(query.shape[0], dtype=torch.long, device=device)
    sizes_host = sizes.cpu()
    near_host = near.cpu()
    members_host = members.cpu()
    offset = 0
    for cell, count in enumerate(counts):
        if count == 0:
            continue
        rows = order[offset : offset + count]
        offset += count
        cells = near_host[cell]
        cand = torch.cat([members_host[c, : sizes_host[c]] for c in cells.tolist()]).to(device)
        result[rows] = cand[_nearest_neighbor(query[rows], reference[cand], max_block=max_block)]
    return result


def _nearest_k(query, reference, k, max_block=MAX_BLOCK):
    """Indices ``[N_q, k]`` of the ``k`` nearest reference rows (ascending)."""
    ref_sq = (reference * reference).sum(1)
    chunk = max(1, int(max_block) // reference.shape[0])
    out = []
    for start in range(0, query.shape[0], chunk):
        block = torch.addmm(ref_sq, query[start : start + chunk], reference.T, alpha=-2.0)
        out.append(block.topk(k, dim=1, largest=False).indices)
    return torch.cat(out)


def graph_nearest_neighbor(
    query: Tensor,
    reference: Tensor,
    neighbors: Tensor,
    start: Tensor,
    *,
    max_steps: int = 200,
    max_block: int = MAX_BLOCK,
) -> Tensor:
    """Nearest neighbour by greedy descent along the reference mesh's edges.

    From ``start[i]``, repeatedly move to the one-ring neighbour closest to ``query[i]``
    until no neighbour is closer (a local minimum of ``||query[i] - reference[j]||`` on the
    mesh graph). For a smooth embedding (spectral coordinates) started near the answer this
    is the exact nearest neighbour almost everywhere, at ``O(N_q D k)`` per step instead of
    ``O(N_q N_r k)``.

    Args:
        query: float ``[N_q, k]``; reference: float ``[N_r, k]``.
        neighbors: long ``[N_r, D]`` one-rings, ``-1`` padding (:func:`vertex_neighbors`).
        start: long ``[N_q]`` starting reference vertex of each query.
        max_steps: at most this many moves per query.

    Returns:
        long ``[N_q]``.
    """
    _check_query_reference(query, reference, allow_empty=True)
    n_r = reference.shape[0]
    if not isinstance(neighbors, Tensor) or neighbors.dim() != 2 or neighbors.shape[0] != n_r:
        raise TensorError(f"neighbors must be a long [{n_r}, D] tensor")
    neighbors = neighbors.to(query.device)
    current = _check_indices(start, "start", n_r, query.device)
    if current.shape[0] != query.shape[0]:
        raise TensorError(f"start has {current.shape[0]} entries for {query.shape[0]} queries")
    return _graph_nearest_neighbor(query, reference, neighbors, current, max_steps, max_block)


def _graph_nearest_neighbor(query, reference, neighbors, start, max_steps=200, max_block=MAX_BLOCK):
    """Unchecked :func:`graph_nearest_neighbor`."""
    n_r = reference.shape[0]
    current = start.clone()
    width, k = neighbors.shape[1], query.shape[1]
    padded = torch.cat(
        [
            reference,
            torch.full((1, k), float("inf"), dtype=reference.dtype, device=reference.device),
        ]
    )
    safe = torch.where(neighbors < 0, n_r, neighbors)
    current_d = ((query - reference[current]) ** 2).sum(1)
    active = torch.arange(query.shape[0], device=query.device)
    chunk = max(1, int(max_block) // max(1, width * k))
    for _ in range(int(max_steps)):
        if active.numel() == 0:
            break
        moved = []
        for s in range(0, active.numel(), chunk):
            idx = active[s : s + chunk]
            cand = safe[current[idx]]  # [c, D]
            d = ((padded[cand] - query[idx, None, :]) ** 2).sum(-1)
            d = torch.nan_to_num(d, nan=float("inf"))
            value, arg = d.min(1)
            better = value < current_d[idx]
            take = idx[better]
            current[take] = cand[better, arg[better]]
            current_d[take] = value[better]
            moved.append(take)
        active = torch.cat(moved)
    return current
