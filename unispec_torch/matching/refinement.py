"""Stage 4 of the pipeline: refine the assigned samples to vertices, then control outliers.

:func:`refine_and_reject` takes the linear assignment (target *samples*) to target
*vertices*:

1. vertex refinement (:func:`~unispec_torch.matching.vertex_refinement.refine_matches`):
   each match moves to the target vertex within ``refine_radius`` sample spacings of its
   current position that best agrees with the geodesic distances to the other matches, the
   window following the match;
2. with ``spectral_refine``: ``pre_refine_passes`` passes from the assignment, then a
   ``spectral_size``-eigenpair functional map of those matches carries every sample across
   (:func:`spectral_start`, timed as ``spectral``) and the ``refine_passes`` passes start
   there, so that a region whose assignment slid as a whole comes back;
3. with ``outliers``: matches that disagree with their neighbours are re-assigned by a
   global search or dropped (``-1``;
   :func:`~unispec_torch.matching.outliers.reject_outliers`);
4. with a ``consensus_tolerance``: matches farther than that from their pre-refined position
   are dropped (:func:`~unispec_torch.matching.outliers.drop_disagreements`).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from unispec_torch._threads import single_blas_thread
from unispec_torch.dense import pair_bases, spectral_transfer
from unispec_torch.matching.config import MatcherConfig
from unispec_torch.matching.outliers import drop_disagreements, reject_outliers
from unispec_torch.matching.stages import AnchoredPair, Assignment, PreparedShape, RefinedMatches
from unispec_torch.matching.vertex_refinement import refine_matches


def refine_and_reject(
    pair: AnchoredPair, assignment: Assignment, config: MatcherConfig
) -> RefinedMatches:
    """Stage 4: vertex matches of the source samples from the assignment.

    Args:
        pair: the stage-2 result (both prepared shapes; ``pair.timings`` gets ``spectral``).
        assignment: the stage-3 result (int64 ``[n]`` ``hard`` target sample per source
            sample).
        config: the :class:`~unispec_torch.matching.MatcherConfig` (``refine*``,
            ``spectral_*``, ``pre_refine_passes``, ``outlier*``, ``consensus_tolerance``,
            ``min_matched_fraction``).

    Returns:
        :class:`~unispec_torch.matching.stages.RefinedMatches` (int64 ``[n]`` target vertex
        per source sample, -1 = dropped, and the outlier counts). Without ``refine``: the
        assigned samples' vertices.
    """
    cfg = config
    ps, pt, hard = pair.source, pair.target, assignment.hard
    dist_s = ps.sample_distances / ps.d_max
    dist_t = pt.sample_distances / pt.d_max
    matches = np.where(hard >= 0, pt.samples[np.maximum(hard, 0)], -1)
    num_outliers = num_reassigned = num_dropped = 0
    # many small BLAS calls: a second (spinning) BLAS thread only costs on 2 busy cores
    with single_blas_thread():
        if cfg.refine:
            matches, cost, source_of_target, pre, pre_cost = _refine(
                ps, pt, hard, matches, dist_s, dist_t, pair.timings, cfg
            )
            if cfg.outliers:
                matches, cost, num_outliers, num_reassigned, num_dropped = reject_outliers(
                    dist_s,
                    dist_t,
                    matches,
                    cost,
                    source_of_target,
                    factor=cfg.outlier_factor,
                    scale=cfg.refine_scale,
                    min_matched_fraction=cfg.min_matched_fraction,
                )
            if pre is not None and cfg.consensus_tolerance is not None:
                matches, dropped = drop_disagreements(
                    dist_t,
                    matches,
                    pre,
                    tolerance=cfg.consensus_tolerance,
                    min_matched_fraction=cfg.min_matched_fraction,
                    reference_cost=pre_cost,
                    factor=cfg.outlier_factor,
                )
                num_outliers += dropped
                num_dropped += dropped
    return RefinedMatches(
        matches=matches.astype(np.int64),
        num_outliers=num_outliers,
        num_reassigned=num_reassigned,
        num_dropped=num_dropped,
    )


def _refine(ps, pt, hard, assigned, dist_s, dist_t, timings, cfg):
    """Vertex refinement, optionally restarted from the spectral transfer.

    ``assigned``: target vertex of each source sample's assigned sample (-1 none);
    ``dist_s``, ``dist_t``: the samples' distance fields / ``d_max``. Returns
    ``(matches, cost, source_of_target, pre, pre_cost)``: ``pre`` are the matches before
    the spectral restart (None without ``spectral_refine``), ``pre_cost`` their
    consistency costs (None without pre-passes).
    """
    common = dict(
        radius_s=cfg.refine_radius * ps.spacing,
        radius_t=cfg.refine_radius * pt.spacing,
        scale=cfg.refine_scale,
        source_samples=ps.samples,
        follow=cfg.refine_follow,
        neighbors=(_one_rings(ps.mesh), _one_rings(pt.mesh)),
    )
    # the functional-map fit needs a few matched pairs (tiny or degenerate inputs)
    if not cfg.spectral_refine or int(np.sum(hard >= 0)) < 8:
        out = refine_matches(dist_s, dist_t, hard, pt.samples, passes=cfg.refine_passes, **common)
        return (*out, None, None)
    pre, pre_cost = assigned, None
    if cfg.pre_refine_passes > 0:
        pre, pre_cost, _ = refine_matches(
            dist_s, dist_t, hard, pt.samples, passes=cfg.pre_refine_passes, **common
        )
    t0 = time.perf_counter()
    start = spectral_start(ps, pt, pre, cfg)
    timings["spectral"] = time.perf_counter() - t0
    out = refine_matches(
        dist_s, dist_t, hard, pt.samples, passes=cfg.refine_passes, start=start, **common
    )
    return (*out, pre, pre_cost)


def _one_rings(mesh):
    """The mesh's CSR edge graph (rows = one-rings) for the coarse-to-fine window search, or
    None when no window can be large enough to use it."""
    from unispec_torch.matching.vertex_refinement import COARSE_TO_FINE_ABOVE
    from unispec_torch.mesh.geodesics import edge_graph

    return edge_graph(mesh) if mesh.num_vertices > COARSE_TO_FINE_ABOVE else None


def spectral_start(
    ps: PreparedShape, pt: PreparedShape, matches: np.ndarray, config: MatcherConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Where the refinement restarts: every sample carried across by a low-frequency map.

    A ``spectral_size``-eigenpair functional map fitted to ``matches`` (int64 ``[n]`` target
    vertex per source sample, -1 ignored) on ``spectral_subset`` vertices per shape
    (:func:`~unispec_torch.dense.spectral_transfer`). Returns ``(target vertex per source
    sample [n], source vertex per target sample [m])``, int64, the ``start`` of
    :func:`~unispec_torch.matching.vertex_refinement.refine_matches`.
    """
    cfg = config
    ok = matches >= 0
    forward, backward = spectral_transfer(
        *pair_bases(ps.operators, pt.operators, torch.float32, cfg.device),
        torch.as_tensor(ps.samples[ok], device=cfg.device),
        torch.as_tensor(matches[ok], device=cfg.device),
        torch.as_tensor(ps.samples, device=cfg.device),
        torch.as_tensor(pt.samples, device=cfg.device),
        size=cfg.spectral_size,
        num_subset=cfg.spectral_subset,
        seed=cfg.seed,
    )
    return forward.cpu().numpy(), backward.cpu().numpy()
