"""Dense correspondence: matched samples to a map for every source vertex.

Notation (single pair, torch, any device): ``Phi_s [N_s, K]`` and ``Phi_t [N_t, K]`` are the
Laplace-Beltrami eigenvectors (mass-orthonormal), ``Lambda_s``, ``Lambda_t`` their eigenvalues.

Pipeline of :func:`dense_correspondence`:

1. both bases are rescaled to unit surface area (so the shapes' scales need not agree,
   :func:`~unispec_torch.dense.bases.normalize_eigenbasis`);
2. **initialisation** (:func:`~unispec_torch.dense.landmarks.landmark_functional_map`): the
   matched samples are landmarks of a heat-kernel functional-map fit;
3. **ZoomOut** (:func:`~unispec_torch.dense.zoomout.zoomout`): point map from ``C_k``, then
   ``C_{k+step}`` from the point map, up to the final size, on a random area-weighted subset
   of vertices of each shape (a few thousand: the functional map is a low-dimensional
   object), optionally bidirectional (``bijective=True``) and with an exact linear assignment
   or a Sinkhorn plan on the first level (``coarse_assignment``). The coarse levels are
   *guided* by the matches (``landmark_weight``), fading out linearly until the last level;
4. the final point map of **every** source vertex: exact chunked nearest neighbours
   (``search="exact"``), or on large meshes an inverted-file search over cells of the
   target embedding (``search="cells"``, the default above ``exact_limit`` pairs) polished by
   a greedy descent along the target's edges: this keeps michael (53K vertices) in seconds;
   with ``descriptors`` (learned features) the search runs once more on the spectral
   coordinates and the descriptors together;
5. optionally a *precise* map (:func:`~unispec_torch.dense.precise.precise_map`).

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

import time
from dataclasses import dataclass, field

import torch
from torch import Tensor

from unispec_torch._checks import check_choice
from unispec_torch.dense._checks import (
    _check_descriptors,
    _check_indices,
    _check_nonnegative,
    _check_size,
)
from unispec_torch.dense.bases import _area_subset, _bases_and_matches
from unispec_torch.dense.landmarks import (
    _LandmarkGuide,
    landmark_functional_map,
)
from unispec_torch.dense.neighbors import (
    MAX_BLOCK,
    _cell_nearest_neighbor,
    _graph_nearest_neighbor,
    _nearest_neighbor,
    vertex_neighbors,
)
from unispec_torch.dense.precise import precise_map
from unispec_torch.dense.zoomout import _pointwise_functional_map, _with_descriptors, zoomout
from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.functional._validation import (
    check_float,
)

_SEARCHES = ("auto", "exact", "cells")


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


def dense_correspondence(
    evals_s: Tensor, evecs_s: Tensor, mass_s: Tensor,  # the source basis
    evals_t: Tensor, evecs_t: Tensor, mass_t: Tensor,  # the target basis
    source_indices: Tensor, target_indices: Tensor,  # the matched vertices
    *,
    weights: Tensor | None = None,
    faces_t=None,
    initial_size: int = 20,
    final_size: int = 100,
    step: int = 4,
    fine_step: int | None = None,
    fine_from: int | None = None,
    num_subset: int = 3000,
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
    descriptors: tuple[Tensor, Tensor] | None = None,
    descriptor_weight: float = 1.0,
    descriptor_levels: bool = False,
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
        step: ZoomOut size increment per level (4 instead of 2: half the levels, the same
            accuracy on FAUST_r, ``docs/results.md``, "Speed").
        fine_step, fine_from: from ``fine_from`` eigenpairs on, the levels grow by
            ``fine_step`` (:func:`zoomout`; None, None: ``step`` throughout, the default:
            8 from 100 on saved a further 1.3 s per 5K pair but lost about 1% on TOSCA_r
            check pairs, docs/results.md, "A cheaper dense step").
        num_subset: vertices per shape used by the ZoomOut iterations (3000 instead of 4000:
            the dense step on a 5K pair at 200 eigenpairs about 8 -> 4.8 s, the check
            pairs' means within 0.5%, docs/results.md, "A cheaper dense step").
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
        descriptors: optional per-vertex descriptors ``(D_s [N_s, C], D_t [N_t, C])``, float32
            or float64 (cast to the bases' dtype and device), the same ``C`` on both sides (e.g.
            learned features), that join the final search: row-normalised, both terms scaled
            by their median mismatch on the spectral map (so the weight is unit-free), the
            search metric is ``||q_i - r_j||^2 / e^2 + w^2 ||d_i - d_j||^2 / f^2``. The
            spectral basis keeps the map smooth, the descriptors pull it where 100 eigenpairs
            cannot reach (docs/results.md, "Learned features").
        descriptor_weight: ``w`` above (finite, > 0).
        descriptor_levels: the descriptors also join every ZoomOut level's search
            (:func:`zoomout`), not only the final one; the refits on all vertices after the
            levels (``refine_iterations``) stay spectral.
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
    if descriptors is not None:  # before the expensive work
        descriptors, descriptor_weight = _check_descriptors(
            descriptors, descriptor_weight, phi_s, phi_t
        )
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
        fine_step=fine_step,
        fine_from=fine_from,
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
        descriptors=descriptors if descriptor_levels else None,
        descriptor_weight=descriptor_weight,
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
    if descriptors is not None:
        query, reference = _with_descriptors(
            query, reference, point_map, descriptors, descriptor_weight
        )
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
