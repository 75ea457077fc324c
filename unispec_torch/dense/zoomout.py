"""Functional maps from point maps, and spectral upsampling (ZoomOut, Melzi et al. 2019).

A functional map ``C [k, k]`` transports spectral coefficients of target functions to the
source, ``Pi Phi_t ~= Phi_s C`` for the pull-back matrix ``Pi`` of a point map ``T``:

- ``C`` from a point map: least squares ``min_C sum_i w_i ||Phi_s[i] C - Phi_t[T(i)]||^2``
  (:func:`pointwise_functional_map`; on all vertices with ``w = mass`` this is
  ``Phi_s^T M_s Pi Phi_t``);
- point map from ``C``: ``T(i) = argmin_j || Phi_s[i, :k] C - Phi_t[j, :k] ||``
  (:mod:`~unispec_torch.dense.neighbors`);
- :func:`zoomout` alternates the two from ``C_k`` up to the final size, ``step`` eigenpairs
  at a time, on area-weighted vertex subsets, optionally bidirectional, with an exact or
  Sinkhorn assignment on the first level, guided by landmarks, and optionally by per-vertex
  descriptors (learned features) that join each level's search.
"""

from __future__ import annotations

import torch
from torch import Tensor

from unispec_torch._checks import check_choice
from unispec_torch.dense._checks import (
    _check_basis,
    _check_descriptors,
    _check_indices,
    _check_size,
    _check_weights,
)
from unispec_torch.dense.landmarks import (
    _landmark_guide,
)
from unispec_torch.dense.neighbors import (
    MAX_BLOCK,
    _mutual_nearest_neighbors,
    _nearest_neighbor,
)
from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.functional._validation import (
    check_float,
    check_same_device,
)

_COARSE = (None, "lap", "sinkhorn")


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


def zoomout(
    evecs_s: Tensor,
    evecs_t: Tensor,
    functional_map: Tensor,
    *,
    final_size: int,
    step: int = 1,
    fine_step: int | None = None,
    fine_from: int | None = None,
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
    descriptors: tuple | None = None,
    descriptor_weight: float = 1.0,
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
        fine_step, fine_from: from ``fine_from`` eigenpairs on, levels grow by ``fine_step``
            instead (both None: ``step`` throughout; the fine levels cost the most).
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
        descriptors: optional per-vertex descriptors ``(D_s [N_s, C], D_t [N_t, C])``
            (float; each row divided by its norm here), appended to every level's search
            coordinates: ``[Phi_s C, s D_s]`` against ``[Phi_t, s D_t]`` with
            ``s = descriptor_weight * e / f``, ``e`` and ``f`` the median spectral and
            descriptor mismatches along the previous level's map (on the first level, and
            after a coarse assignment, the level's own spectral nearest-neighbour map): the
            levels then cannot slide away from what the descriptors tell apart. The landmark
            kernels (``landmarks``) are scaled against these joint coordinates, so with
            descriptors they weigh more than without (the shipped ``learned`` preset was
            measured so, docs/results.md, "Learned features").
        descriptor_weight: ``descriptor_weight`` above (finite, > 0).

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
    if (fine_step is None) != (fine_from is None):
        raise ConfigError("fine_step and fine_from go together (both None: step throughout)")
    if fine_step is not None:
        fine_step = _check_size(fine_step, "fine_step")
        fine_from = _check_size(fine_from, "fine_from")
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
    if descriptors is not None:
        (d_s, d_t), descriptor_weight = _check_descriptors(
            descriptors, descriptor_weight, evecs_s, evecs_t
        )
        d_s, d_t = d_s[sub_s], d_t[sub_t]
    C = functional_map
    k = k0
    first = True
    forward = None  # the previous level's source -> target map (scales the descriptors)
    while True:
        query = phi_s[:, :k] @ C
        reference = phi_t[:, :k]
        if descriptors is not None:
            if forward is None:
                forward = _nearest_neighbor(query, reference, max_block=max_block)
            query, reference = _with_descriptors(
                query, reference, forward, (d_s, d_t), descriptor_weight
            )
        fade = 0.0
        if guide is not None:  # full weight at k0, zero from k0 + release (K - k0) on
            fade = 1.0 - (k - k0) / max((final_size - k0) * landmark_release, 1e-12)
        if fade > 0:
            h_s, h_t = guide.features(k, sub_s, sub_t, reference)
            query = torch.cat([query, fade * h_s], 1)
            reference = torch.cat([reference, fade * h_t], 1)
        grow = fine_step if fine_step is not None and k >= fine_from else step
        new = min(k + grow, final_size) if k < final_size else k
        if first and coarse_assignment is not None:
            cost = torch.cdist(query, reference)[None]
            if coarse_assignment == "lap":
                from unispec_torch.functional import hard_assignment

                _, index = hard_assignment(cost)
                forward = None  # the next level scales on its own spectral map
                ok = index[0] >= 0
                src, tgt = torch.nonzero(ok).flatten(), index[0][ok]
                w = None
            else:
                from unispec_torch.functional import sinkhorn

                plan = sinkhorn(cost, temperature=sinkhorn_temperature)[0]
                forward = None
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
            forward = tgt[: phi_s.shape[0]]
        first = False
        C = _pointwise_functional_map(phi_s[:, :new], phi_t[:, :new], src, tgt, w)
        if orthogonal:
            C = _nearest_orthogonal(C)
        if k == final_size:
            return C
        k = new


def _with_descriptors(query, reference, point_map, descriptors, weight: float):
    """Search coordinates ``[N_s, K + C]``, ``[N_t, K + C]``: ``query`` / ``reference`` with
    the (checked, row-normalised) descriptors ``[N_s, C]``, ``[N_t, C]`` appended, each part
    divided by its median mismatch along ``point_map`` (long ``[N_s]``), the descriptors then
    times ``weight`` (the ZoomOut levels and the final search of ``dense_correspondence``)."""
    d_s, d_t = descriptors
    spectral = _typical_mismatch(query - reference[point_map])
    described = _typical_mismatch(d_s - d_t[point_map])
    scale = weight * spectral / described
    return (torch.cat([query, scale * d_s], 1), torch.cat([reference, scale * d_t], 1))


def _typical_mismatch(difference: Tensor) -> Tensor:
    """Scalar: the median row norm of ``difference [N, D]``; the mean where more than half
    are exact; 1 where all are."""
    mismatch = difference.norm(dim=1)
    value = mismatch.median()
    if not value > 0:
        value = mismatch.mean()
    return value if value > 0 else torch.ones_like(value)


def _nearest_orthogonal(C: Tensor) -> Tensor:
    """``U V^T`` of ``C = U S V^T``: the closest orthogonal map (area-preserving, isometric)."""
    u, _, vh = torch.linalg.svd(C)
    return u @ vh
