"""Dense correspondence: from ~200 matched samples to a map for every source vertex.

The sparse matcher (:mod:`unispec_torch.matcher`) assigns about 200 samples; its error has a
floor set by the sample spacing. This module turns those matches into a vertex-to-vertex map
``T: S -> T`` (``point_map[i]`` = target vertex of source vertex ``i``) through functional
maps, and refines it below the sampling floor with spectral upsampling (ZoomOut, Melzi et al.
2019).

Notation (single pair, torch, any device): ``Phi_s [N_s, K]`` and ``Phi_t [N_t, K]`` are the
Laplace-Beltrami eigenvectors (mass-orthonormal), ``Lambda_s``, ``Lambda_t`` their eigenvalues.
A *functional map* ``C [k, k]`` transports spectral coefficients of target functions to the
source, ``Pi Phi_t ~= Phi_s C`` for the pull-back matrix ``Pi`` of the point map, so

- point map from ``C``: ``T(i) = argmin_j || Phi_s[i, :k] C - Phi_t[j, :k] ||`` (a nearest
  neighbour search in ``R^k``, :func:`nearest_neighbor`, chunked: never ``N_s x N_t`` at once);
- ``C`` from a point map: least squares ``min_C sum_i w_i ||Phi_s[i] C - Phi_t[T(i)]||^2``
  (:func:`pointwise_functional_map`; on all vertices with ``w = mass`` this is
  ``Phi_s^T M_s Pi Phi_t``).

Pipeline of :func:`dense_correspondence`:

1. both bases are rescaled to unit surface area (so the shapes' scales need not agree);
2. **initialisation** (:func:`landmark_functional_map`): the matched samples are landmarks;
   the heat kernels centred at each landmark pair at a few diffusion times are corresponding
   functions, with spectral coefficients ``a = exp(-Lambda_s t) Phi_s[s]`` and
   ``b = exp(-Lambda_t t) Phi_t[m]``. ``C`` minimises
   ``sum w ||C b - a||^2 + alpha ||C Lambda_t - Lambda_s C||^2`` (Laplacian commutativity),
   reweighted a few times so that wrong matches lose their weight;
3. **ZoomOut**: point map from ``C_k``, then ``C_{k+step}`` from the point map, up to the
   final size. The iterations run on a random area-weighted subset of vertices of each
   shape (a few thousand: the functional map is a low-dimensional object), optionally
   bidirectional (``bijective=True``: source->target and target->source point maps both enter
   the fit) and with an exact linear assignment or a Sinkhorn plan on the first level
   (``coarse_assignment``), which makes the coarse map a bijection of the subsets. The
   coarse levels are *guided* by the matches (``landmark_weight``): the heat kernels of the
   landmarks (:func:`landmark_heat_kernels`) are appended to both embeddings of the
   nearest-neighbour step, fading out linearly until the last level, so that the
   descent cannot drift to a map that shifts whole limbs;
4. the final point map of **every** source vertex: exact chunked nearest neighbours
   (``search="exact"``), or on large meshes an inverted-file search over cells of the
   target embedding (``search="cells"``, :func:`cell_nearest_neighbor`, the default above
   ``exact_limit`` pairs) polished by a greedy descent along the target's edges
   (:func:`graph_nearest_neighbor`): this keeps michael (53K vertices) in seconds;
5. optionally a *precise* map (Ezuz and Ben-Chen 2017 style): each source vertex's embedded
   point is projected onto the triangles around its nearest target vertex, giving a target
   face and barycentric coordinates.

Evaluation only: :func:`dense_geodesic_errors` computes the errors (and symmetric flips with
a ``.sym`` map) of a dense map without an ``N x N`` geodesic matrix, from distances of the
ground-truth vertices in chunks, optionally on a random subset of source vertices.

Example:
    >>> import torch
    >>> from unispec_torch.mesh.synthetic import synthetic_pair
    >>> from unispec_torch.mesh import compute_operators
    >>> mesh_s, _ = synthetic_pair(0, resolution=1)
    >>> ops = compute_operators(mesh_s, k=30).to_torch(torch.float64)
    >>> perm = torch.randperm(mesh_s.num_vertices, generator=torch.Generator().manual_seed(0))
    >>> landmarks = torch.arange(0, mesh_s.num_vertices, 7)
    >>> res = dense_correspondence(
    ...     ops["evals"], ops["evecs"], ops["mass"],
    ...     ops["evals"], ops["evecs"][perm], ops["mass"][perm],
    ...     landmarks, torch.argsort(perm)[landmarks], final_size=30)
    >>> bool((perm[res.point_map] == torch.arange(mesh_s.num_vertices)).float().mean() > 0.99)
    True
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor, nn

from unispec_torch._checks import check_choice, check_positive_int
from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.functional._validation import (
    check_float,
    check_positive,
    check_same_device,
    check_shape,
)

__all__ = [
    "DenseMap",
    "DenseCorrespondence",
    "normalize_eigenbasis",
    "nearest_neighbor",
    "vertex_neighbors",
    "graph_nearest_neighbor",
    "cell_nearest_neighbor",
    "landmark_functional_map",
    "landmark_heat_kernels",
    "pointwise_functional_map",
    "zoomout",
    "precise_map",
    "dense_correspondence",
    "dense_from_match",
    "soft_to_landmarks",
    "spectral_transfer",
    "descriptor_disagreement",
    "pair_bases",
    "dense_geodesic_errors",
]

#: default largest block (entries) of a distance matrix held at once by the NN searches
MAX_BLOCK = 1 << 22
#: the landmark heat kernels of the ZoomOut guidance are reduced to this many principal
#: directions (their nearest-neighbour steps then cost about what the plain ones do)
GUIDE_DIMS = 64
_SEARCHES = ("auto", "exact", "cells")
_COARSE = (None, "lap", "sinkhorn")


# ----------------------------------------------------------------------------- validation
def _check_basis(evecs, name: str, *, ndim: int = 2) -> Tensor:
    check_float(evecs, name, ndim=ndim)
    if evecs.shape[-2] < 1 or evecs.shape[-1] < 1:
        raise TensorError(f"{name} must be non-empty, got shape {tuple(evecs.shape)}")
    return evecs


def _check_indices(x, name: str, upper: int, device, *, allow_unmatched: bool = False) -> Tensor:
    if not isinstance(x, Tensor):
        try:
            x = torch.as_tensor(np.asarray(x))
        except (TypeError, ValueError) as exc:
            raise TensorError(f"{name} must be an integer tensor, got {type(x).__name__}") from exc
    if x.dtype.is_floating_point or x.dtype == torch.bool or x.is_complex():
        raise TensorError(f"{name} must be an integer tensor, got {x.dtype}")
    if x.dim() != 1:
        raise TensorError(f"{name} must be 1-d, got shape {tuple(x.shape)}")
    x = x.to(device=device, dtype=torch.long)
    low = -1 if allow_unmatched else 0
    bad = (x < low) | (x >= upper)
    if bool(bad.any()):
        raise TensorError(
            f"{name}: {int(bad.sum())} of {x.numel()} indices outside [{low}, {upper}) "
            f"(first: {int(x[bad][0])})"
        )
    return x


def _check_size(value, name: str, upper: int | None = None) -> int:
    value = check_positive_int(value, name)
    if upper is not None and value > upper:
        raise ConfigError(f"{name} = {value} exceeds the {upper} available")
    return int(value)


# ----------------------------------------------------------------------------- basics
def normalize_eigenbasis(
    evals: Tensor, evecs: Tensor, mass: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """Rescale an eigenbasis to unit surface area: ``A = sum(mass)``.

    ``evals * A``, ``evecs * sqrt(A)``, ``mass / A``: the rescaled basis is still
    mass-orthonormal, and two isometric shapes of different scale get equal bases.

    Args:
        evals: float ``[K]``; evecs: float ``[N, K]``; mass: float ``[N]`` > 0.

    Returns:
        ``(evals [K], evecs [N, K], mass [N])``, same dtype and device.
    """
    check_float(evals, "evals", ndim=1)
    _check_basis(evecs, "evecs")
    check_float(mass, "mass", ndim=1)
    check_same_device(("evals", evals), ("evecs", evecs), ("mass", mass))
    check_shape(evecs, "evecs", (mass.shape[0], evals.shape[0]))
    check_positive(mass, "mass")
    area = mass.sum()
    return evals * area, evecs * area.sqrt(), mass / area


def _check_query_reference(query, reference) -> None:
    """Shared validation of the nearest-neighbour searches: ``[N_q, C]`` vs ``[N_r, C]``."""
    check_float(query, "query", ndim=2)
    check_float(reference, "reference", ndim=2)
    check_same_device(("query", query), ("reference", reference))
    if query.shape[1] != reference.shape[1]:
        raise TensorError(
            f"query has {query.shape[1]} columns but reference has {reference.shape[1]}"
        )
    if reference.shape[0] == 0:
        raise TensorError("reference is empty: no neighbour to find")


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
        value, arg = block.min(dim=1)
        index[start : start + chunk_size] = arg
        if return_distance:
            best[start : start + chunk_size] = value + (q * q).sum(1)
    if return_distance:
        return index, best.clamp_min(0.0)
    return index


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
        forward[start : start + chunk_size] = block.argmin(dim=1)
        # the row term ||q||^2 matters for the column-wise minimum
        block.add_((q * q).sum(1, keepdim=True))
        value, arg = block.min(dim=0)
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
    check_float(query, "query", ndim=2)
    check_float(reference, "reference", ndim=2)
    check_same_device(("query", query), ("reference", reference))
    if query.shape[1] != reference.shape[1]:
        raise TensorError(
            f"query has {query.shape[1]} columns but reference has {reference.shape[1]}"
        )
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


# ----------------------------------------------------------------------------- functional maps
def _heat_times(evals_s: Tensor, size: int, num_times: int) -> Tensor:
    """Diffusion times ``[0, 1, 4, 16, ...] / lambda_s[size-1]`` (first is the point itself)."""
    top = evals_s[size - 1].clamp_min(torch.finfo(evals_s.dtype).tiny)
    factors = [0.0] + [4.0**i for i in range(num_times - 1)]
    return torch.tensor(factors, dtype=evals_s.dtype, device=evals_s.device) / top


def landmark_heat_kernels(
    evals: Tensor,
    evecs: Tensor,
    landmarks: Tensor,
    time: float,
    *,
    size: int | None = None,
    rows: Tensor | None = None,
    weights: Tensor | None = None,
) -> Tensor:
    """Heat kernels centred at landmark vertices, as per-vertex coordinates.

    ``H[v, p] = w_p sum_{k < size} exp(-lambda_k t) phi_k(v) phi_k(l_p)``: the heat
    diffused for time ``t`` from landmark ``l_p`` to vertex ``v`` (truncated to ``size``
    eigenpairs). For two shapes whose landmarks correspond, the rows of ``H`` are
    corresponding descriptors that do not depend on a functional map: they tie a vertex to
    *where it is relative to the matched samples*, which the spectral coordinates
    ``Phi_s C`` alone lose when ``C`` drifts.

    Args:
        evals: float ``[K]``; evecs: float ``[N, K]`` (unit-area normalised).
        landmarks: long ``[P]`` vertex indices; time: ``t > 0`` (unit-area units).
        size: eigenpairs used (default all ``K``).
        rows: long ``[R]`` vertices to evaluate (default all ``N``).
        weights: float ``[P]`` >= 0 per-landmark factors (a match confidence).

    Returns:
        float ``[R, P]``.

    Example:
        >>> evals = torch.tensor([0.0, 1.0]); evecs = torch.tensor([[1.0, 1.0], [1.0, -1.0]])
        >>> landmark_heat_kernels(evals, evecs, torch.tensor([0]), 1.0).shape
        torch.Size([2, 1])
    """
    check_float(evals, "evals", ndim=1)
    _check_basis(evecs, "evecs")
    check_same_device(("evals", evals), ("evecs", evecs))
    size = evecs.shape[1] if size is None else _check_size(size, "size", evecs.shape[1])
    if evals.shape[0] < size:
        raise TensorError(f"need {size} eigenvalues, got {evals.shape[0]}")
    if not (isinstance(time, (int, float)) and math.isfinite(time) and time > 0):
        raise ConfigError(f"time must be a positive number, got {time!r}")
    lm = _check_indices(landmarks, "landmarks", evecs.shape[0], evecs.device)
    r = None if rows is None else _check_indices(rows, "rows", evecs.shape[0], evecs.device)
    w = None if weights is None else _check_weights(weights, lm.numel(), evecs)
    return _landmark_heat_kernels(evals, evecs, lm, time, size, r, w)


def _landmark_heat_kernels(evals, evecs, landmarks, time, size, rows=None, weights=None):
    """Unchecked :func:`landmark_heat_kernels`."""
    basis = evecs[:, :size] if rows is None else evecs[rows, :size]
    centres = evecs[landmarks, :size] * torch.exp(-evals[:size] * time)
    if weights is not None:
        centres = centres * weights[:, None]
    return basis @ centres.T


class _LandmarkGuide:
    """Landmark heat kernels appended to the spectral coordinates of a nearest-neighbour step.

    At size ``k`` both shapes get the heat kernels of the landmarks (source) and of their
    matches (target), ``H_s`` and ``H_t``, at ``t = time / lambda_t[k-1]`` (the scale the
    level resolves; ``fixed_size``: at that one size and time for every level, computed
    once), scaled so that their mean row norm on the target is ``weight`` times that of
    ``Phi_t[:, :k]``.
    """

    def __init__(
        self,
        evals_s,
        evecs_s,
        evals_t,
        evecs_t,
        src,
        tgt,
        w,
        weight,
        time,
        fixed_size=None,
        dims=GUIDE_DIMS,
    ):
        self.args = (evals_s, evecs_s, evals_t, evecs_t, src, tgt, w)
        self.weight, self.time, self.fixed_size = float(weight), float(time), fixed_size
        self.dims = dims
        self._cache = {}

    def features(self, k: int, rows_s, rows_t, spectral_t: Tensor) -> tuple[Tensor, Tensor]:
        ev_s, phi_s, ev_t, phi_t, src, tgt, w = self.args
        size = k if self.fixed_size is None else self.fixed_size
        key = (size, id(rows_s), id(rows_t))
        if key not in self._cache:
            t = self.time / float(ev_t[size - 1].clamp_min(torch.finfo(ev_t.dtype).tiny))
            h_s = _landmark_heat_kernels(ev_s, phi_s, src, t, size, rows_s, w)
            h_t = _landmark_heat_kernels(ev_t, phi_t, tgt, t, size, rows_t, w)
            if self.dims is not None and self.dims < h_t.shape[1]:
                # principal directions of the target kernels: the distances barely change
                # and the nearest-neighbour steps stay near their plain cost
                centre = h_t.mean(0)
                _, _, vh = torch.linalg.svd(h_t - centre, full_matrices=False)
                basis = vh[: self.dims].T
                h_s, h_t = (h_s - centre) @ basis, (h_t - centre) @ basis
            norm = h_t.norm(dim=1).mean().clamp_min(torch.finfo(h_t.dtype).tiny)
            self._cache = {key: (h_s / norm, h_t / norm)}
        h_s, h_t = self._cache[key]
        scale = self.weight * spectral_t.norm(dim=1).mean()
        return h_s * scale, h_t * scale


def landmark_functional_map(
    evals_s: Tensor,
    evecs_s: Tensor,
    evals_t: Tensor,
    evecs_t: Tensor,
    source_indices: Tensor,
    target_indices: Tensor,
    *,
    weights: Tensor | None = None,
    size: int = 20,
    num_times: int = 4,
    commutativity: float = 0.1,
    robust_iterations: int = 3,
) -> tuple[Tensor, Tensor]:
    """Functional map ``C [size, size]`` fitted to landmark pairs (the sparse matches).

    For each pair ``(s_p, m_p)`` and time ``t`` the heat kernels centred at ``s_p`` and
    ``m_p`` correspond; their coefficients are ``a_pt = exp(-Lambda_s t) Phi_s[s_p]`` and
    ``b_pt = exp(-Lambda_t t) Phi_t[m_p]`` (``t = 0``: the point itself). Each row ``r`` of
    ``C`` solves the ridge problem

    ``min sum_p w_p sum_t (C_r . b_pt - a_pt,r)^2 + alpha sum_j (mu_s,r - mu_t,j)^2 C_rj^2``

    with ``mu = Lambda / lambda_s[size-1]`` and ``alpha = commutativity * trace(G) / size``,
    ``G = sum w b b^T``. Then ``robust_iterations`` reweightings ``w_p <- w0_p / (1 + (r_p /
    2 median r)^2)`` (Cauchy) by each pair's relative residual ``r_p``, so a minority of wrong
    matches (flipped limbs, outliers) loses its weight.

    Args:
        evals_s, evals_t: float ``[K]``; evecs_s: float ``[N_s, K]``; evecs_t: float ``[N_t, K]``
            (ideally unit-area normalised, :func:`normalize_eigenbasis`).
        source_indices, target_indices: long ``[P]`` landmark vertices (``P >= 1``).
        weights: float ``[P]`` >= 0 confidences (default 1).
        size: ``k``, the map's size (<= K).
        num_times, commutativity, robust_iterations: see above.

    Returns:
        ``(C [size, size], weights [P])`` (the final landmark weights, a confidence).
    """
    for name, x in (("evals_s", evals_s), ("evals_t", evals_t)):
        check_float(x, name, ndim=1)
    _check_basis(evecs_s, "evecs_s")
    _check_basis(evecs_t, "evecs_t")
    check_same_device(
        ("evecs_s", evecs_s), ("evecs_t", evecs_t), ("evals_s", evals_s), ("evals_t", evals_t)
    )
    size = _check_size(size, "size", min(evecs_s.shape[1], evecs_t.shape[1]))
    num_times = _check_size(num_times, "num_times")
    if evals_s.shape[0] < size or evals_t.shape[0] < size:
        raise TensorError(f"need {size} eigenvalues, got {evals_s.shape[0]} / {evals_t.shape[0]}")
    device = evecs_s.device
    src = _check_indices(source_indices, "source_indices", evecs_s.shape[0], device)
    tgt = _check_indices(target_indices, "target_indices", evecs_t.shape[0], device)
    if src.numel() != tgt.numel() or src.numel() == 0:
        raise TensorError(
            f"source_indices ({src.numel()}) and target_indices ({tgt.numel()}) must have the "
            f"same non-zero length"
        )
    w0 = _check_weights(weights, src.numel(), evecs_s)
    if not (math.isfinite(commutativity) and commutativity >= 0):
        raise ConfigError(f"commutativity must be >= 0, got {commutativity!r}")
    lam_s, lam_t = evals_s[:size], evals_t[:size]
    times = _heat_times(lam_s, size, num_times)  # [T]
    # coefficient vectors [P, T, k]
    a = torch.exp(-times[:, None] * lam_s[None])[None] * evecs_s[src, None, :size]
    b = torch.exp(-times[:, None] * lam_t[None])[None] * evecs_t[tgt, None, :size]
    top = lam_s[size - 1].clamp_min(torch.finfo(lam_s.dtype).tiny)
    penalty = ((lam_s[:, None] - lam_t[None, :]) / top) ** 2  # [k (row), k (col)]
    eye = torch.eye(size, dtype=evecs_s.dtype, device=device)
    w = w0.clone()
    for it in range(int(robust_iterations) + 1):
        bw = b * w[:, None, None]
        gram = torch.einsum("ptj,ptl->jl", bw, b)  # [k, k]
        rhs = torch.einsum("ptj,ptr->rj", bw, a)  # [k rows, k]
        alpha = commutativity * gram.diagonal().sum() / size
        systems = (
            gram[None] + alpha * torch.diag_embed(penalty) + 1e-9 * gram.diagonal().mean() * eye
        )
        C = torch.linalg.solve(systems, rhs.unsqueeze(-1)).squeeze(-1)  # [k, k]
        if it == robust_iterations:
            break
        residual = ((torch.einsum("rj,ptj->ptr", C, b) - a) ** 2).sum((1, 2))
        residual = residual / (a * a).sum((1, 2)).clamp_min(torch.finfo(a.dtype).tiny)
        scale = 2.0 * residual[w0 > 0].median().clamp_min(torch.finfo(a.dtype).tiny)
        w = w0 / (1.0 + (residual / scale) ** 2)
    return C, w


def _check_weights(weights, n: int, like: Tensor) -> Tensor:
    if weights is None:
        return torch.ones(n, dtype=like.dtype, device=like.device)
    check_float(weights, "weights", ndim=1)
    if weights.shape[0] != n:
        raise TensorError(f"weights has {weights.shape[0]} entries for {n} pairs")
    weights = weights.to(dtype=like.dtype, device=like.device)
    if bool((weights < 0).any()) or not bool((weights > 0).any()):
        raise TensorError("weights must be >= 0 with at least one > 0")
    return weights


def pointwise_functional_map(
    evecs_s: Tensor,
    evecs_t: Tensor,
    source_indices: Tensor,
    target_indices: Tensor,
    *,
    weights: Tensor | None = None,
    ridge: float = 1e-8,
) -> Tensor:
    """Least-squares functional map of a (partial) point map.

    ``C = argmin sum_p w_p ||Phi_s[s_p] C - Phi_t[m_p]||^2`` (pairs ``p``: a point map
    restricted to a vertex subset, both directions of a bidirectional map, or the support of
    a soft plan with its masses as weights). With every source vertex and ``w = mass`` this
    is the usual ``Phi_s^T M_s Pi Phi_t``.

    Args:
        evecs_s: float ``[N_s, k_s]``; evecs_t: float ``[N_t, k_t]``.
        source_indices, target_indices: long ``[P]``; weights: float ``[P]`` >= 0.
        ridge: relative Tikhonov term (keeps a degenerate subset solvable).

    Returns:
        float ``[k_s, k_t]``.
    """
    _check_basis(evecs_s, "evecs_s")
    _check_basis(evecs_t, "evecs_t")
    check_same_device(("evecs_s", evecs_s), ("evecs_t", evecs_t))
    src = _check_indices(source_indices, "source_indices", evecs_s.shape[0], evecs_s.device)
    tgt = _check_indices(target_indices, "target_indices", evecs_t.shape[0], evecs_s.device)
    if src.numel() != tgt.numel() or src.numel() == 0:
        raise TensorError(
            f"source_indices ({src.numel()}) and target_indices ({tgt.numel()}) must have the "
            f"same non-zero length"
        )
    w = _check_weights(weights, src.numel(), evecs_s)
    return _pointwise_functional_map(evecs_s, evecs_t, src, tgt, w, ridge)


def _pointwise_functional_map(evecs_s, evecs_t, src, tgt, w=None, ridge: float = 1e-8):
    """Unchecked :func:`pointwise_functional_map` (``w=None``: unit weights)."""
    x = evecs_s[src]
    xw = x if w is None else x * w[:, None]
    gram = xw.T @ x
    gram = gram + ridge * gram.diagonal().mean() * torch.eye(
        gram.shape[0], dtype=gram.dtype, device=gram.device
    )
    return torch.linalg.solve(gram, xw.T @ evecs_t[tgt])


def _area_subset(mass: Tensor, count: int, generator: torch.Generator) -> Tensor:
    """``count`` distinct vertices drawn with probability ~ area (all when ``count >= N``)."""
    n = mass.shape[0]
    if count >= n:
        return torch.arange(n, device=mass.device)
    draw = torch.multinomial(
        mass.detach().double().cpu(), count, replacement=False, generator=generator
    )
    return draw.sort().values.to(mass.device)


def zoomout(
    evecs_s: Tensor,
    evecs_t: Tensor,
    functional_map: Tensor,
    *,
    final_size: int,
    step: int = 1,
    source_subset: Tensor | None = None,
    target_subset: Tensor | None = None,
    bijective: bool = False,
    coarse_assignment: str | None = None,
    sinkhorn_temperature: float = 0.05,
    orthogonal: bool = False,
    evals_s: Tensor | None = None,
    evals_t: Tensor | None = None,
    landmarks: tuple | None = None,
    landmark_weights: Tensor | None = None,
    landmark_weight: float = 0.5,
    landmark_time: float = 1.0,
    landmark_release: float = 1.0,
    max_block: int = MAX_BLOCK,
) -> Tensor:
    """Spectral upsampling (ZoomOut): ``C_k -> point map -> C_{k+step}`` up to ``final_size``.

    Each level: ``T(i) = argmin_j ||Phi_s[i, :k] C_k - Phi_t[j, :k]||`` for the source subset
    (among the target subset), then ``C_{k'} = `` :func:`pointwise_functional_map` of ``T``
    with ``k' = min(k + step, final_size)``. ``bijective=True`` adds the target->source map
    ``T'(j) = argmin_i`` of the same distances to the fit. ``coarse_assignment="lap"`` (exact
    linear assignment, :func:`~unispec_torch.functional.hard_assignment`) or ``"sinkhorn"``
    (soft plan, :func:`~unispec_torch.functional.sinkhorn`) replaces the nearest neighbours
    on the first level by a one-to-one matching of the subsets (they should hold a few
    thousand vertices at most: that step builds the ``n_s x n_t`` cost).

    Args:
        evecs_s: float ``[N_s, K]``; evecs_t: float ``[N_t, K]`` (unit-area normalised).
        functional_map: float ``[k0, k0]`` initial map.
        final_size: ``K_final`` (``k0 <= K_final <= K``); step: size increment per level.
        source_subset, target_subset: long vertex subsets for the iterations (default all).
        bijective, coarse_assignment, sinkhorn_temperature: see above.
        orthogonal: replace each level's ``C`` by its nearest orthogonal matrix (for
            near-isometric pairs of equal area).
        evals_s, evals_t: float ``[K]`` eigenvalues, needed with ``landmarks``.
        landmarks: optional ``(source_indices [P], target_indices [P])`` matched vertices
            (the sparse matches). Each level's nearest-neighbour step then also compares the
            heat kernels of the landmarks (:func:`landmark_heat_kernels`, time
            ``landmark_time / lambda_t[k-1]``, weighted by ``landmark_weights``), scaled to
            ``landmark_weight`` times the spectral coordinates' norm. Plain ZoomOut is a
            local descent: from a landmark map that is off by a few percent it can converge
            to a map that shifts whole limbs (michael1 -> remeshed michael2 from exact
            landmarks: 0.034 mean error / diameter plain, 0.007 guided); the landmark
            kernels keep every level near the matches.
        landmark_release: the guidance fades linearly from full weight at ``k0`` to zero at
            ``k0 + landmark_release (final_size - k0)`` (the fine levels are plain ZoomOut:
            noisy matches would otherwise pull the fine map towards their errors).

    Returns:
        float ``[final_size, final_size]``.
    """
    _check_basis(evecs_s, "evecs_s")
    _check_basis(evecs_t, "evecs_t")
    check_float(functional_map, "functional_map", ndim=2)
    check_same_device(
        ("evecs_s", evecs_s), ("evecs_t", evecs_t), ("functional_map", functional_map)
    )
    k0 = functional_map.shape[0]
    if functional_map.shape[1] != k0:
        raise TensorError(f"functional_map must be square, got {tuple(functional_map.shape)}")
    final_size = _check_size(final_size, "final_size", min(evecs_s.shape[1], evecs_t.shape[1]))
    if final_size < k0:
        raise ConfigError(f"final_size ({final_size}) is smaller than the initial map ({k0})")
    step = _check_size(step, "step")
    check_choice(coarse_assignment, "coarse_assignment", _COARSE)
    device = evecs_s.device
    sub_s = (
        torch.arange(evecs_s.shape[0], device=device)
        if source_subset is None
        else _check_indices(source_subset, "source_subset", evecs_s.shape[0], device)
    )
    sub_t = (
        torch.arange(evecs_t.shape[0], device=device)
        if target_subset is None
        else _check_indices(target_subset, "target_subset", evecs_t.shape[0], device)
    )
    guide = None
    if landmarks is not None:
        guide = _landmark_guide(
            evals_s,
            evecs_s,
            evals_t,
            evecs_t,
            landmarks,
            landmark_weights,
            landmark_weight,
            landmark_time,
            landmark_release,
            final_size,
        )
    phi_s, phi_t = evecs_s[sub_s], evecs_t[sub_t]
    C = functional_map
    k = k0
    first = True
    while True:
        query = phi_s[:, :k] @ C
        reference = phi_t[:, :k]
        fade = 0.0
        if guide is not None:  # full weight at k0, zero from k0 + release (K - k0) on
            fade = 1.0 - (k - k0) / max((final_size - k0) * landmark_release, 1e-12)
        if fade > 0:
            h_s, h_t = guide.features(k, sub_s, sub_t, reference)
            query = torch.cat([query, fade * h_s], 1)
            reference = torch.cat([reference, fade * h_t], 1)
        new = min(k + step, final_size) if k < final_size else k
        if first and coarse_assignment is not None:
            cost = torch.cdist(query, reference)[None]
            if coarse_assignment == "lap":
                from unispec_torch.functional import hard_assignment

                _, index = hard_assignment(cost)
                ok = index[0] >= 0
                src, tgt = torch.nonzero(ok).flatten(), index[0][ok]
                w = None
            else:
                from unispec_torch.functional import sinkhorn

                plan = sinkhorn(cost, temperature=sinkhorn_temperature)[0]
                # keep the plan's support above 1% of each row's mass: a weighted fit
                keep = plan > 0.01 * plan.amax(1, keepdim=True)
                src, tgt = keep.nonzero(as_tuple=True)
                w = plan[src, tgt]
        else:
            src = torch.arange(phi_s.shape[0], device=device)
            w = None
            if bijective:
                tgt, back = _mutual_nearest_neighbors(query, reference, max_block)
                src = torch.cat([src, back])
                tgt = torch.cat([tgt, torch.arange(phi_t.shape[0], device=device)])
            else:
                tgt = _nearest_neighbor(query, reference, max_block=max_block)
        first = False
        C = _pointwise_functional_map(phi_s[:, :new], phi_t[:, :new], src, tgt, w)
        if orthogonal:
            C = _nearest_orthogonal(C)
        if k == final_size:
            return C
        k = new


def _landmark_guide(
    evals_s, evecs_s, evals_t, evecs_t, landmarks, weights, weight, time, release, final_size
):
    """Validated :class:`_LandmarkGuide` of :func:`zoomout`'s ``landmarks`` option."""
    if evals_s is None or evals_t is None:
        raise ConfigError("landmarks need evals_s and evals_t")
    check_float(evals_s, "evals_s", ndim=1)
    check_float(evals_t, "evals_t", ndim=1)
    if evals_s.shape[0] < evecs_s.shape[1] or evals_t.shape[0] < evecs_t.shape[1]:
        raise TensorError(
            f"need {evecs_s.shape[1]} / {evecs_t.shape[1]} eigenvalues, got "
            f"{evals_s.shape[0]} / {evals_t.shape[0]}"
        )
    if not (isinstance(landmarks, (tuple, list)) and len(landmarks) == 2):
        raise ConfigError("landmarks must be a pair (source_indices, target_indices)")
    device = evecs_s.device
    src = _check_indices(landmarks[0], "landmarks[0]", evecs_s.shape[0], device)
    tgt = _check_indices(landmarks[1], "landmarks[1]", evecs_t.shape[0], device)
    if src.numel() != tgt.numel() or src.numel() == 0:
        raise TensorError(
            f"landmarks: {src.numel()} source and {tgt.numel()} target indices (need equal, > 0)"
        )
    w = None if weights is None else _check_weights(weights, src.numel(), evecs_s)
    for name, value in (
        ("landmark_weight", weight),
        ("landmark_time", time),
        ("landmark_release", release),
    ):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ConfigError(f"{name} must be a positive number, got {value!r}")
    return _LandmarkGuide(
        evals_s, evecs_s, evals_t, evecs_t, src, tgt, w, weight, time, fixed_size=final_size
    )


def _nearest_orthogonal(C: Tensor) -> Tensor:
    """``U V^T`` of ``C = U S V^T``: the closest orthogonal map (area-preserving, isometric)."""
    u, _, vh = torch.linalg.svd(C)
    return u @ vh


def _incident_faces(faces: np.ndarray, num_vertices: int, device) -> Tensor:
    rows = faces.reshape(-1)
    values = np.repeat(np.arange(len(faces)), 3)
    return _padded_rows(rows, values, num_vertices, device)


def precise_map(
    query: Tensor,
    reference: Tensor,
    faces_t,
    point_map: Tensor,
    *,
    max_block: int = MAX_BLOCK,
) -> tuple[Tensor, Tensor]:
    """Vertex-to-point map: project each embedded source vertex onto the target surface.

    For query ``q_i`` (source vertex ``i`` in the target's spectral coordinates,
    ``Phi_s[i] C``) and its nearest target vertex ``point_map[i]``, every face incident to
    that vertex is embedded as a triangle ``(r_a, r_b, r_c)`` in ``R^k``; ``q_i`` is projected
    onto each (closest point with barycentric coordinates ``>= 0``) and the closest
    projection is kept.

    Args:
        query: float ``[N_s, k]``; reference: float ``[N_t, k]`` (target spectral coordinates).
        faces_t: int ``[F, 3]`` target faces; point_map: long ``[N_s]`` target vertices.

    Returns:
        ``(face [N_s] long, barycentric [N_s, 3])``: the point is
        ``sum_c barycentric[i, c] * vertex[faces_t[face[i], c]]``.
    """
    check_float(query, "query", ndim=2)
    check_float(reference, "reference", ndim=2)
    check_same_device(("query", query), ("reference", reference))
    faces_np = _faces_numpy(faces_t, reference.shape[0])
    pm = _check_indices(point_map, "point_map", reference.shape[0], query.device)
    if pm.shape[0] != query.shape[0]:
        raise TensorError(f"point_map has {pm.shape[0]} entries for {query.shape[0]} queries")
    faces = torch.from_numpy(faces_np).to(query.device)
    incident = _incident_faces(faces_np, reference.shape[0], query.device)  # [N_t, D]
    width, k = incident.shape[1], query.shape[1]
    out_face = torch.empty_like(pm)
    out_bary = torch.empty(pm.shape[0], 3, dtype=query.dtype, device=query.device)
    chunk = max(1, int(max_block) // max(1, 3 * width * k))
    for s in range(0, pm.shape[0], chunk):
        q = query[s : s + chunk]
        cand = incident[pm[s : s + chunk]]  # [c, D]
        valid = cand >= 0
        tri = reference[faces[cand.clamp_min(0)]]  # [c, D, 3, k]
        dist, bary = _project_triangles(q[:, None, :], tri)
        dist = dist.masked_fill(~valid, float("inf"))
        best = dist.argmin(1)
        rows = torch.arange(q.shape[0], device=q.device)
        out_face[s : s + chunk] = cand[rows, best]
        out_bary[s : s + chunk] = bary[rows, best]
    return out_face, out_bary


def _project_triangles(q: Tensor, tri: Tensor) -> tuple[Tensor, Tensor]:
    """Closest point of triangles ``tri [..., 3, k]`` to ``q [..., k]``: (squared distance,
    barycentric ``[..., 3]``)."""
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    e1, e2, d = b - a, c - a, q - a
    g11, g12, g22 = (e1 * e1).sum(-1), (e1 * e2).sum(-1), (e2 * e2).sum(-1)
    r1, r2 = (d * e1).sum(-1), (d * e2).sum(-1)
    det = (g11 * g22 - g12 * g12).clamp_min(torch.finfo(q.dtype).tiny)
    u = (g22 * r1 - g12 * r2) / det
    v = (g11 * r2 - g12 * r1) / det
    candidates = [torch.stack([1 - u - v, u, v], -1)]
    # closest points on the three edges (used when the interior solution is outside)
    for p0, p1, i0, i1 in ((a, b, 0, 1), (b, c, 1, 2), (c, a, 2, 0)):
        e = p1 - p0
        t = ((q - p0) * e).sum(-1) / (e * e).sum(-1).clamp_min(torch.finfo(q.dtype).tiny)
        t = t.clamp(0.0, 1.0)
        w = torch.zeros(*t.shape, 3, dtype=q.dtype, device=q.device)
        w[..., i0] = 1 - t
        w[..., i1] = t
        candidates.append(w)
    bary = torch.stack(candidates, -2)  # [..., 4, 3]
    inside = (bary[..., 0, :] >= 0).all(-1)
    point = torch.einsum("...mc,...ck->...mk", bary, tri)
    dist = ((point - q.unsqueeze(-2)) ** 2).sum(-1)  # [..., 4]
    dist[..., 0] = torch.where(inside, dist[..., 0], torch.full_like(dist[..., 0], float("inf")))
    best = dist.argmin(-1)
    take = best[..., None, None].expand(*best.shape, 1, 3)
    return dist.gather(-1, best[..., None])[..., 0], bary.gather(-2, take)[..., 0, :]


# ----------------------------------------------------------------------------- pipeline
@dataclass
class DenseMap:
    """Result of :func:`dense_correspondence`.

    Attributes:
        point_map: long ``[N_s]``, target vertex of every source vertex.
        functional_map: float ``[k, k]``, ``Phi_s C ~= Pi Phi_t`` (unit-area bases).
        initial_map: float ``[k0, k0]``, the landmark fit before ZoomOut.
        landmark_weights: float ``[P]``, the robust weights the landmark fit ended with
            (near 0: a sparse match that disagrees with the rest).
        face, barycentric: long ``[N_s]`` and float ``[N_s, 3]`` when ``precise=True``.
        inverse_map: long ``[N_t]``, source vertex of every target vertex, when
            ``inverse=True`` (the same metric searched the other way; for pull-backs such as
            texture transfer, where every target vertex needs a value).
        timings: seconds per stage.
    """

    point_map: Tensor
    functional_map: Tensor
    initial_map: Tensor
    landmark_weights: Tensor
    face: Tensor | None = None
    barycentric: Tensor | None = None
    inverse_map: Tensor | None = None
    timings: dict = field(default_factory=dict)


def _check_nonnegative(value, name: str) -> float:
    if isinstance(value, bool) or not (
        isinstance(value, (int, float)) and math.isfinite(value) and value >= 0
    ):
        raise ConfigError(f"{name} must be a number >= 0, got {value!r}")
    return float(value)


def _bases_and_matches(
    evals_s, evecs_s, mass_s, evals_t, evecs_t, mass_t, source_indices, target_indices, weights
):
    """Both unit-area bases and the usable matched pairs (shared input checks).

    Pairs with an unmatched target (``-1``) or zero weight are removed; at least 3 must
    remain. Returns ``(ev_s, phi_s, m_s, ev_t, phi_t, m_t, src, tgt, w)``, ``w`` None when
    ``weights`` is None.
    """
    ev_s, phi_s, m_s = normalize_eigenbasis(evals_s, evecs_s, mass_s)
    ev_t, phi_t, m_t = normalize_eigenbasis(evals_t, evecs_t, mass_t)
    check_same_device(("evecs_s", evecs_s), ("evecs_t", evecs_t))
    device = phi_s.device
    src = _check_indices(source_indices, "source_indices", phi_s.shape[0], device)
    tgt = _check_indices(
        target_indices, "target_indices", phi_t.shape[0], device, allow_unmatched=True
    )
    if src.numel() != tgt.numel():
        raise TensorError(
            f"source_indices has {src.numel()} entries but target_indices {tgt.numel()}"
        )
    w = _check_weights(weights, src.numel(), phi_s) if weights is not None else None
    keep = tgt >= 0
    if w is not None:
        keep &= w > 0
    if int(keep.sum()) < 3:
        raise TensorError(f"need at least 3 matched pairs, got {int(keep.sum())}")
    w = w[keep] if w is not None else None
    return ev_s, phi_s, m_s, ev_t, phi_t, m_t, src[keep], tgt[keep], w


def dense_correspondence(
    evals_s: Tensor,
    evecs_s: Tensor,
    mass_s: Tensor,
    evals_t: Tensor,
    evecs_t: Tensor,
    mass_t: Tensor,
    source_indices: Tensor,
    target_indices: Tensor,
    *,
    weights: Tensor | None = None,
    faces_t=None,
    initial_size: int = 20,
    final_size: int = 100,
    step: int = 2,
    num_subset: int = 4000,
    commutativity: float = 0.1,
    num_times: int = 4,
    robust_iterations: int = 3,
    bijective: bool = True,
    coarse_assignment: str | None = None,
    orthogonal: bool = False,
    refine_iterations: int = 2,
    spectral_damping: float = 3.0,
    landmark_weight: float = 0.5,
    landmark_time: float = 1.0,
    final_landmark_weight: float = 0.0,
    landmark_release: float = 1.0,
    refine_landmarks: bool = False,
    search: str = "auto",
    probes: int = 16,
    exact_limit: int = 50_000_000,
    precise: bool = False,
    inverse: bool = False,
    seed: int = 0,
    max_block: int = MAX_BLOCK,
) -> DenseMap:
    """Dense map from sparse matches: landmark functional map, ZoomOut, point map.

    See the module docstring for the math. Runs on the device of the inputs; nothing of size
    ``N_s x N_t`` is built.

    Args:
        evals_s: float ``[K_s]``; evecs_s: float ``[N_s, K_s]`` M-orthonormal; mass_s: ``[N_s]``.
        evals_t, evecs_t, mass_t: the same for the target.
        source_indices: long ``[P]`` source vertices of the sparse matches.
        target_indices: long ``[P]`` their target vertices (``-1``: unmatched, ignored).
        weights: float ``[P]`` >= 0 match confidences (default 1).
        faces_t: int ``[F_t, 3]`` target faces: needed by ``precise``; with ``search="cells"``
            they polish the result by a descent along the target's edges.
        initial_size: ``k0`` of the landmark fit (clipped to about a quarter of the matches).
        final_size: ``K`` of the last ZoomOut level (clipped to the eigenpairs given).
        step: ZoomOut size increment per level.
        num_subset: vertices per shape used by the ZoomOut iterations.
        commutativity, num_times, robust_iterations: :func:`landmark_functional_map`.
        bijective, coarse_assignment, orthogonal: :func:`zoomout`.
        refine_iterations: refits of the final map from the subsets mapped to every vertex of
            the other shape (the ZoomOut levels only reach the other subset).
        spectral_damping: ``s``; the final search weighs spectral coordinate ``k`` by
            ``exp(-s lambda_k / (2 lambda_K))`` (heat-kernel metric at ``t = s / lambda_K``):
            the high frequencies, which differ most between two meshes of a shape, count
            less. ``0``: the plain ZoomOut metric. Measured on cat0 -> remeshed cat1: 0.0194
            (0), 0.0185 (3), mean error / diameter.
        landmark_weight, landmark_time, landmark_release: the landmark guidance of the
            ZoomOut levels (:func:`zoomout`; ``landmark_weight=0``: plain ZoomOut). Measured
            on michael1 -> remeshed michael2 (mean error / diameter): from the matcher's
            matches (0.022) 0.042 plain, 0.013 guided (0.041 with ``landmark_release=0.5``:
            the drift happens on the fine levels too); from simulated matches (0.027)
            0.037 plain, 0.0074 guided. cat0 -> remeshed cat1 from the matcher's matches:
            0.0167 plain, 0.0178 guided (cat sits at the spectral floor either way).
        refine_landmarks: also append the landmark kernels in the refits on all vertices.
        final_landmark_weight: weight of the landmark kernels in the final search (0: none).
        search: ``"exact"`` (chunked brute force), ``"cells"`` (:func:`cell_nearest_neighbor`
            with ``probes`` cells, then the edge descent when ``faces_t`` is given) or
            ``"auto"`` (exact up to ``exact_limit`` vertex pairs ``N_s N_t``, cells above).
        precise: also compute face + barycentric coordinates (needs ``faces_t``).
        inverse: also the target -> source map (``DenseMap.inverse_map``).
        seed: seed of the random subsets.
        max_block: largest distance block held at once.

    Returns:
        :class:`DenseMap`.

    Raises:
        TensorError: bad shapes, dtypes, devices, NaN, out-of-range indices, no valid match.
        ConfigError: bad option values.
    """
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    check_choice(search, "search", _SEARCHES)
    for name, value in (
        ("landmark_weight", landmark_weight),
        ("final_landmark_weight", final_landmark_weight),
        ("spectral_damping", spectral_damping),
    ):
        _check_nonnegative(value, name)
    ev_s, phi_s, m_s, ev_t, phi_t, m_t, src, tgt, w = _bases_and_matches(
        evals_s, evecs_s, mass_s, evals_t, evecs_t, mass_t, source_indices, target_indices, weights
    )
    device = phi_s.device
    available = min(phi_s.shape[1], phi_t.shape[1])
    n_t = phi_t.shape[0]
    probes = _check_size(probes, "probes")
    final_size = min(_check_size(final_size, "final_size"), available)
    k0 = min(
        _check_size(initial_size, "initial_size"),
        final_size,
        max(2, int(torch.unique(src).numel()) // 4),
    )
    num_subset = _check_size(num_subset, "num_subset")
    use_cells = search == "cells" or (
        search == "auto" and phi_s.shape[0] * phi_t.shape[0] > exact_limit
    )
    if precise and faces_t is None:
        raise ConfigError("precise=True needs faces_t")
    neighbors = (
        None
        if faces_t is None or not use_cells
        else vertex_neighbors(faces_t, phi_t.shape[0], device=device)
    )

    C0, landmark_w = landmark_functional_map(
        ev_s,
        phi_s,
        ev_t,
        phi_t,
        src,
        tgt,
        weights=w,
        size=k0,
        num_times=num_times,
        commutativity=commutativity,
        robust_iterations=robust_iterations,
    )
    timings["init"] = time.perf_counter() - clock
    clock = time.perf_counter()
    generator = torch.Generator().manual_seed(int(seed))
    sub_s = _area_subset(m_s, num_subset, generator)
    sub_t = _area_subset(m_t, num_subset, generator)
    C = zoomout(
        phi_s,
        phi_t,
        C0,
        final_size=final_size,
        step=step,
        source_subset=sub_s,
        target_subset=sub_t,
        bijective=bijective,
        coarse_assignment=coarse_assignment,
        orthogonal=orthogonal,
        evals_s=ev_s,
        evals_t=ev_t,
        landmarks=None if landmark_weight <= 0 else (src, tgt),
        # the user's confidences, not the robust weights of the k0 fit: those are low on
        # limbs that a small basis fits badly, where the guidance is needed most
        landmark_weights=w,
        landmark_weight=max(landmark_weight, 1e-12),
        landmark_time=landmark_time,
        landmark_release=landmark_release,
        max_block=max_block,
    )
    guide = (
        None
        if landmark_weight <= 0 or not refine_landmarks
        else _LandmarkGuide(ev_s, phi_s, ev_t, phi_t, src, tgt, w, landmark_weight, landmark_time)
    )
    lm_src, lm_tgt = src, tgt
    spectral_t = phi_t[:, :final_size]
    reference = spectral_t
    n_s = phi_s.shape[0]
    # centroids of the cell searches: part of the (area-uniform) subsets
    cent_t = sub_t[torch.randperm(sub_t.numel(), generator=generator)[: max(1, n_t // 64)]]
    cent_s = sub_s[torch.randperm(sub_s.numel(), generator=generator)[: max(1, n_s // 64)]]

    def search(q: Tensor, ref: Tensor, centroids: Tensor, graph: Tensor | None) -> Tensor:
        if not use_cells:
            return _nearest_neighbor(q, ref, max_block=max_block)
        found = _cell_nearest_neighbor(q, ref, centroids.to(device), probes, max_block)
        if graph is not None:  # polish: descend along the mesh's edges
            found = _graph_nearest_neighbor(q, ref, graph, found, max_block=max_block)
        return found

    if sub_t.numel() < n_t or sub_s.numel() < n_s:
        # the last level again with the subsets mapped to *every* vertex of the other shape:
        # the levels above only reach the other subset, whose spacing would bias C
        if guide is not None:
            h_s, h_t = guide.features(final_size, None, None, spectral_t)
            reference = torch.cat([spectral_t, h_t], 1)
        for _ in range(int(refine_iterations)):
            embedded = phi_s[:, :final_size] @ C
            if guide is not None:
                embedded = torch.cat([embedded, h_s], 1)
            src = sub_s
            tgt = search(embedded[sub_s], reference, cent_t, neighbors)
            if bijective:
                back = search(reference[sub_t], embedded, cent_s, None)
                src, tgt = torch.cat([src, back]), torch.cat([tgt, sub_t])
            C = _pointwise_functional_map(phi_s[:, :final_size], spectral_t, src, tgt)
        reference = spectral_t
    timings["zoomout"] = time.perf_counter() - clock
    clock = time.perf_counter()
    query = phi_s[:, :final_size] @ C
    if spectral_damping > 0:
        # low-pass metric for the final search: high frequencies differ most between meshes
        damp = torch.exp(-0.5 * spectral_damping * ev_t[:final_size] / ev_t[final_size - 1])
        query, reference = query * damp, reference * damp
    if final_landmark_weight > 0:
        final_guide = _LandmarkGuide(
            ev_s,
            phi_s,
            ev_t,
            phi_t,
            lm_src,
            lm_tgt,
            landmark_w,
            final_landmark_weight,
            landmark_time,
        )
        h_s, h_t = final_guide.features(final_size, None, None, reference)
        query, reference = torch.cat([query, h_s], 1), torch.cat([reference, h_t], 1)
    point_map = search(query, reference, cent_t, neighbors)
    inverse_map = search(reference, query, cent_s, None) if inverse else None
    timings["point_map"] = time.perf_counter() - clock
    result = DenseMap(point_map, C, C0, landmark_w, inverse_map=inverse_map, timings=timings)
    if precise:
        clock = time.perf_counter()
        result.face, result.barycentric = precise_map(
            query, reference, faces_t, point_map, max_block=max_block
        )
        timings["precise"] = time.perf_counter() - clock
    return result


def pair_bases(source_operators, target_operators, dtype=torch.float32, device=None) -> tuple:
    """The six spectral arguments of :func:`dense_correspondence` / :func:`spectral_transfer`
    from two :class:`~unispec_torch.mesh.MeshOperators`: ``(evals_s [K], evecs_s [N_s, K],
    mass_s [N_s], evals_t, evecs_t, mass_t)`` as ``dtype`` tensors on ``device``."""
    bases = []
    for operators in (source_operators, target_operators):
        t = operators.to_torch(dtype, device)
        bases += [t["evals"], t["evecs"], t["mass"]]
    return tuple(bases)


def spectral_transfer(
    evals_s: Tensor,
    evecs_s: Tensor,
    mass_s: Tensor,
    evals_t: Tensor,
    evecs_t: Tensor,
    mass_t: Tensor,
    source_indices: Tensor,
    target_indices: Tensor,
    source_queries: Tensor,
    target_queries: Tensor,
    *,
    size: int = 50,
    initial_size: int = 20,
    step: int = 5,
    num_subset: int = 1000,
    landmark_weight: float = 0.5,
    seed: int = 0,
    forward_candidates: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Carry a few vertices across through a low-frequency map fitted to sparse matches.

    A cheap relative of :func:`dense_correspondence` for the sparse matcher: the matches
    give a landmark functional map of size ``initial_size``
    (:func:`landmark_functional_map`), bijective ZoomOut guided by the same landmarks grows
    it to ``size`` on ``num_subset`` area-sampled vertices per shape (:func:`zoomout`), and
    only the query vertices are mapped, each way, by exact nearest neighbours:
    ``forward[q] = argmin_j ||Phi_s[source_queries[q]] C - Phi_t[j]||`` over all target
    vertices and ``backward[q] = argmin_i ||Phi_s[i] C - Phi_t[target_queries[q]]||``.
    A map of 50 eigenpairs cannot slide one region against the rest of the shape, which is
    the error that local, geodesic-consistency refinements of sparse matches cannot see
    (their references slide with the region).

    Args:
        evals_s, evecs_s, mass_s: float ``[K_s]``, ``[N_s, K_s]`` (M-orthonormal), ``[N_s]``.
        evals_t, evecs_t, mass_t: the same for the target.
        source_indices, target_indices: long ``[P]`` matched vertices (``-1`` target: ignored).
        source_queries: long ``[Q_s]`` source vertices to carry to the target.
        target_queries: long ``[Q_t]`` target vertices to carry back to the source.
        size, initial_size, step, num_subset, landmark_weight, seed: see above.
        forward_candidates: optional long ``[C]`` target vertices that ``forward`` may land
            on (default all): a subset makes the forward search ``C / N_t`` as costly.

    Returns:
        ``(forward [Q_s], backward [Q_t])`` long vertex indices on the other shape.

    Raises:
        TensorError: bad shapes, dtypes, devices, NaN, out-of-range indices, fewer than 3
            matched pairs.
        ConfigError: bad option values.

    Example:
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> from unispec_torch.mesh import compute_operators
        >>> mesh, _ = synthetic_pair(0, resolution=1)
        >>> o = compute_operators(mesh, k=30).to_torch(torch.float64)
        >>> marks = torch.arange(0, mesh.num_vertices, 5)
        >>> fwd, back = spectral_transfer(o["evals"], o["evecs"], o["mass"], o["evals"],
        ...     o["evecs"], o["mass"], marks, marks, marks[:10], marks[:10], size=30)
        >>> bool((fwd == marks[:10]).all() and (back == marks[:10]).all())
        True
    """
    landmark_weight = _check_nonnegative(landmark_weight, "landmark_weight")
    ev_s, phi_s, m_s, ev_t, phi_t, m_t, src, tgt, _ = _bases_and_matches(
        evals_s, evecs_s, mass_s, evals_t, evecs_t, mass_t, source_indices, target_indices, None
    )
    device = phi_s.device
    n_s, n_t = phi_s.shape[0], phi_t.shape[0]
    q_s = _check_indices(source_queries, "source_queries", n_s, device)
    q_t = _check_indices(target_queries, "target_queries", n_t, device)
    if forward_candidates is None:
        candidates = torch.arange(n_t, device=device)
    else:
        candidates = _check_indices(forward_candidates, "forward_candidates", n_t, device)
        if candidates.numel() == 0:
            raise TensorError("forward_candidates is empty")
    size = min(_check_size(size, "size"), phi_s.shape[1], phi_t.shape[1])
    k0 = min(_check_size(initial_size, "initial_size"), size, max(2, src.numel() // 4))
    C0, _ = landmark_functional_map(ev_s, phi_s, ev_t, phi_t, src, tgt, size=k0)
    generator = torch.Generator().manual_seed(int(seed))
    C = zoomout(
        phi_s,
        phi_t,
        C0,
        final_size=size,
        step=_check_size(step, "step"),
        source_subset=_area_subset(m_s, _check_size(num_subset, "num_subset"), generator),
        target_subset=_area_subset(m_t, num_subset, generator),
        bijective=True,
        evals_s=ev_s,
        evals_t=ev_t,
        landmarks=(src, tgt) if landmark_weight > 0 else None,
        landmark_weight=max(landmark_weight, 1e-12),
    )
    embedded_s = phi_s[:, :size] @ C
    forward = candidates[_nearest_neighbor(embedded_s[q_s], phi_t[candidates, :size])]
    backward = _nearest_neighbor(phi_t[q_t, :size], embedded_s)
    return forward, backward


def descriptor_disagreement(
    evals_s: Tensor,
    evecs_s: Tensor,
    mass_s: Tensor,
    evals_t: Tensor,
    evecs_t: Tensor,
    mass_t: Tensor,
    source_indices: Tensor,
    target_indices: Tensor,
    descriptor_s: Tensor,
    descriptor_t: Tensor,
    *,
    num_queries: int = 2000,
    num_candidates: int = 8000,
    size: int = 50,
    seed: int = 0,
) -> float:
    """How badly a sparse map, carried to area-sampled vertices, breaks a scalar descriptor.

    ``Q = num_queries`` source vertices drawn by area go through :func:`spectral_transfer`
    fitted to the matches (onto ``num_candidates`` area-drawn target vertices), and

    ``disagreement = 1 - spearman(f_S(q), f_T(T q))``

    over the queries: 0 for a map that keeps the descriptor's order, about 1 for one that
    ignores it. A rank correlation does not care how the descriptor's scale and offset
    differ between two meshes (a remeshed copy has another curvature distribution), and it
    separated the competing maps measured here by a wider margin than a mean absolute
    difference (docs/results.md). Two competing sparse maps are compared on the same queries
    (same ``seed``). Thousands of vertices see detail that ~200 samples do not; the matcher
    uses it with :func:`~unispec_torch.mesh.diffused_mean_curvature` to tell a body from its
    turned-round twin (left/right *and* front/back swapped), which keeps the orientation and
    the geodesics.

    Args:
        evals_s ... mass_t: the two bases, as :func:`spectral_transfer`.
        source_indices, target_indices: long ``[P]`` matched vertices (-1 target: ignored).
        descriptor_s: float ``[N_s]``; descriptor_t: float ``[N_t]``.
        num_queries, num_candidates, size, seed: see above.

    Returns:
        The disagreement (python float in ``[0, 2]``).

    Raises:
        TensorError: bad shapes, NaN descriptors, fewer than 3 matched pairs.
        ConfigError: bad counts.

    Example:
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> from unispec_torch.mesh import compute_operators
        >>> mesh, _ = synthetic_pair(0, resolution=1)
        >>> o = compute_operators(mesh, k=30).to_torch(torch.float64)
        >>> f = torch.as_tensor(mesh.vertices[:, 0])
        >>> marks = torch.arange(0, mesh.num_vertices, 5)
        >>> bases = (o["evals"], o["evecs"], o["mass"]) * 2
        >>> same = descriptor_disagreement(*bases, marks, marks, f, f, size=30)
        >>> worse = descriptor_disagreement(*bases, marks, marks.flip(0), f, f, size=30)
        >>> same < 0.01 < worse
        True
    """
    n_s, n_t = evecs_s.shape[0], evecs_t.shape[0]
    for name, value, n in (
        ("descriptor_s", descriptor_s, n_s),
        ("descriptor_t", descriptor_t, n_t),
    ):
        if not isinstance(value, Tensor) or value.shape != (n,):
            got = getattr(value, "shape", value)
            raise TensorError(f"{name} must be a tensor [{n}], got {got!r}")
        if not bool(torch.isfinite(value).all()):
            raise TensorError(f"{name} has NaN or inf entries")
    generator = torch.Generator().manual_seed(int(seed))
    queries = _area_subset(mass_s, _check_size(num_queries, "num_queries"), generator)
    candidates = _area_subset(mass_t, _check_size(num_candidates, "num_candidates"), generator)
    forward, _ = spectral_transfer(
        evals_s,
        evecs_s,
        mass_s,
        evals_t,
        evecs_t,
        mass_t,
        source_indices,
        target_indices,
        queries,
        candidates[:1],
        size=size,
        seed=seed,
        forward_candidates=candidates,
    )
    f_s = descriptor_s.to(evecs_s.device)[queries]
    f_t = descriptor_t.to(evecs_s.device)[forward]
    return 1.0 - _spearman(f_s, f_t)


def _spearman(a: Tensor, b: Tensor) -> float:
    """Rank correlation of two ``[Q]`` tensors (0 when either is constant: its ranks would
    only be the order of the ties)."""
    if bool(a.min() == a.max()) or bool(b.min() == b.max()):
        return 0.0
    ranks = [x.double().argsort().argsort().double() for x in (a, b)]
    ranks = [r - r.mean() for r in ranks]
    norm = float(ranks[0].norm() * ranks[1].norm())
    return float((ranks[0] * ranks[1]).sum()) / norm if norm > 0 else 0.0


def soft_to_landmarks(
    soft: Tensor, source_samples: Tensor, target_samples: Tensor, *, top: int = 1
) -> tuple[Tensor, Tensor, Tensor]:
    """Landmark pairs and confidences from a soft correspondence ``[n, m]``.

    Each source sample keeps its ``top`` largest entries; the confidence of a pair is its
    share of the row's mass. Rows without mass give nothing.

    Args:
        soft: float ``[n, m]`` >= 0; source_samples: long ``[n]``; target_samples: long ``[m]``.
        top: pairs per source sample.

    Returns:
        ``(source_indices [P], target_indices [P], weights [P])``.
    """
    check_float(soft, "soft", ndim=2)
    n, m = soft.shape
    if bool((soft < 0).any()):
        raise TensorError("soft must be >= 0")
    ss = _check_indices(source_samples, "source_samples", 2**62, soft.device)
    ts = _check_indices(target_samples, "target_samples", 2**62, soft.device)
    if ss.numel() != n or ts.numel() != m:
        raise TensorError(f"soft is [{n}, {m}] but there are {ss.numel()} / {ts.numel()} samples")
    top = _check_size(top, "top", m)
    value, col = soft.topk(top, dim=1)
    row_mass = soft.sum(1, keepdim=True)
    share = value / row_mass.clamp_min(torch.finfo(soft.dtype).tiny)
    ok = (value > 0) & (row_mass > 0)
    rows = torch.arange(n, device=soft.device)[:, None].expand(n, top)
    return ss[rows[ok]], ts[col[ok]], share[ok]


class DenseCorrespondence(nn.Module):
    """Module form of :func:`dense_correspondence` (stores the hyper-parameters).

    Example:
        >>> module = DenseCorrespondence(final_size=60, bijective=True)
        >>> module.final_size
        60
    """

    def __init__(self, **options):
        super().__init__()
        unknown = set(options) - set(_DEFAULTS)
        if unknown:
            raise ConfigError(f"unknown option(s) {sorted(unknown)}; known: {sorted(_DEFAULTS)}")
        for name, value in {**_DEFAULTS, **options}.items():
            setattr(self, name, value)

    def forward(
        self,
        evals_s,
        evecs_s,
        mass_s,
        evals_t,
        evecs_t,
        mass_t,
        source_indices,
        target_indices,
        *,
        weights=None,
        faces_t=None,
    ) -> DenseMap:
        return dense_correspondence(
            evals_s,
            evecs_s,
            mass_s,
            evals_t,
            evecs_t,
            mass_t,
            source_indices,
            target_indices,
            weights=weights,
            faces_t=faces_t,
            **{k: getattr(self, k) for k in _DEFAULTS},
        )


_DEFAULTS = {
    "initial_size": 20,
    "final_size": 100,
    "step": 2,
    "num_subset": 4000,
    "commutativity": 0.1,
    "num_times": 4,
    "robust_iterations": 3,
    "bijective": True,
    "coarse_assignment": None,
    "orthogonal": False,
    "refine_iterations": 2,
    "spectral_damping": 3.0,
    "landmark_weight": 0.5,
    "landmark_time": 1.0,
    "final_landmark_weight": 0.0,
    "landmark_release": 1.0,
    "refine_landmarks": False,
    "search": "auto",
    "probes": 16,
    "exact_limit": 50_000_000,
    "precise": False,
    "inverse": False,
    "seed": 0,
    "max_block": MAX_BLOCK,
}


# ----------------------------------------------------------------------------- evaluation
def dense_geodesic_errors(
    solver,
    point_map,
    ground_truth,
    scale: float,
    *,
    symmetry=None,
    subset: int | None = None,
    seed: int = 0,
    chunk_size: int = 128,
    min_separation: float = 0.05,
) -> dict:
    """Errors of a dense map on the target, without an ``N x N`` geodesic matrix (evaluation).

    ``e(i) = d_T(point_map[i], gt[i]) / scale``: target distances are computed from the
    *distinct* ground-truth vertices, ``chunk_size`` sources at a time (a remeshed target
    shares them among many source vertices). ``subset``: evaluate a random subset of that many
    source vertices instead of all (say so when reporting). With ``symmetry`` (the target's
    mirror map, 0-based ``[N_t]``) a vertex is *flipped* when its image is closer to the
    mirror of its true point than to the true point, counted only where the two are more
    than ``min_separation * scale`` apart (:func:`unispec_torch.metrics.symmetric_flip_rate`).

    Args:
        solver: a target :class:`~unispec_torch.mesh.GeodesicSolver` (``distances(sources)``).
        point_map: int ``[N_s]`` target vertex per source vertex; ground_truth: int ``[N_s]``.
        scale: the normaliser (the target's geodesic diameter or ``sqrt(area)``).

    Returns:
        dict: ``vertices`` (int64 ``[n]``, the evaluated source vertices), ``errors``
        (float64 ``[n]``), ``flipped`` (bool ``[n]`` or None), ``eligible`` (bool or None).
    """
    pm = np.asarray(point_map.cpu() if isinstance(point_map, Tensor) else point_map)
    gt = np.asarray(ground_truth.cpu() if isinstance(ground_truth, Tensor) else ground_truth)
    if pm.shape != gt.shape or pm.ndim != 1:
        raise TensorError(f"point_map {pm.shape} and ground_truth {gt.shape} must be equal 1-d")
    if not (np.isfinite(scale) and scale > 0):
        raise TensorError(f"scale must be > 0, got {scale}")
    vertices = np.arange(len(pm))
    if subset is not None and subset < len(pm):
        vertices = np.sort(np.random.default_rng(seed).choice(len(pm), subset, replace=False))
    pm, gt = pm[vertices].astype(np.int64), gt[vertices].astype(np.int64)
    sym = None if symmetry is None else np.asarray(symmetry).astype(np.int64)
    errors = np.empty(len(vertices))
    to_mirror = np.empty(len(vertices)) if sym is not None else None
    separation = np.empty(len(vertices)) if sym is not None else None
    sources, inverse = np.unique(gt, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(len(sources) + 1))
    for start in range(0, len(sources), chunk_size):
        stop = min(start + chunk_size, len(sources))
        dist = solver.distances(sources[start:stop])  # [c, N_t]
        rows = order[bounds[start] : bounds[stop]]
        local = inverse[rows] - start
        errors[rows] = dist[local, pm[rows]] / scale
        if sym is not None:
            # the mirror of the true point: distance from the image to sym(gt), by symmetry of d
            errors_sym_rows = dist[local, sym[pm[rows]]] / scale
            to_mirror[rows] = errors_sym_rows
            separation[rows] = dist[local, sym[gt[rows]]] / scale
    out = {"vertices": vertices, "errors": errors, "flipped": None, "eligible": None}
    if sym is not None:
        eligible = separation > min_separation
        out["eligible"] = eligible
        out["flipped"] = eligible & (to_mirror < errors)
    return out


# ----------------------------------------------------------------------------- matcher glue
def dense_from_match(
    result, *, dtype=torch.float32, device=None, eigenpairs: int | None = None, **options
) -> np.ndarray:
    """Dense map (int64 ``[N_s]``) from a :class:`~unispec_torch.matcher.MatchResult`.

    Uses the result's eigenpairs (``source_operators`` / ``target_operators``), the target
    mesh's faces and the refined sparse matches (``matches``, ``-1`` ignored) as landmarks.
    ``dtype`` / ``device``: where the dense step runs (default float32, the matcher's
    device); ``eigenpairs``: compute that many eigenpairs of both meshes for the dense step
    instead (ZoomOut up to that size unless ``final_size`` is given): 200 instead of the
    matcher's 100 took cat0 -> cat1 from 0.0156 to 0.0075 mean error / diameter (simulated
    sparse input of 0.026), for about 2 x 10 CPU-s of eigensolves on 28K vertices and twice
    the ZoomOut time; other options are those of :func:`dense_correspondence`.

    Example:
        >>> from unispec_torch.matcher import ShapeMatcher
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> result = ShapeMatcher(num_samples=60).match(*synthetic_pair(0, resolution=1))
        >>> dense_from_match(result).shape == (result.source_mesh.num_vertices,)
        True
    """
    ops = []
    for side in ("source", "target"):
        op = getattr(result, f"{side}_operators", None)
        if op is None or not hasattr(op, "evecs"):
            raise ConfigError(f"the match result holds no {side} operators (evals/evecs/mass)")
        if len(op.mass) != getattr(result, f"{side}_mesh").num_vertices:
            raise ConfigError(
                f"the {side} operators cover {len(op.mass)} of "
                f"{getattr(result, f'{side}_mesh').num_vertices} vertices (largest component "
                f"only); the dense map needs operators of the whole mesh"
            )
        ops.append(op)
    if eigenpairs is not None:
        from unispec_torch.mesh import compute_operators

        eigenpairs = _check_size(eigenpairs, "eigenpairs")
        ops = [
            compute_operators(result.source_mesh, k=eigenpairs),
            compute_operators(result.target_mesh, k=eigenpairs),
        ]
        options.setdefault("final_size", eigenpairs)
    if device is None:
        device = getattr(getattr(result, "config", None), "device", None) or "cpu"
    samples = torch.as_tensor(np.asarray(result.source_samples, dtype=np.int64), device=device)
    matches = torch.as_tensor(np.asarray(result.matches, dtype=np.int64), device=device)
    dense = dense_correspondence(
        *pair_bases(ops[0], ops[1], dtype, device),
        samples,
        matches,
        faces_t=result.target_mesh.faces,
        **options,
    )
    return dense.point_map.cpu().numpy().astype(np.int64)
