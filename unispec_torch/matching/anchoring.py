"""Stage 2 of the pipeline: anchor correspondences between the samples of two shapes.

:func:`anchor_pair` block-normalises both shapes' HKS over the pair and runs the
orientation-consistent heat-kernel anchor search
(:func:`~unispec_torch.matching.anchors.find_anchors`) on the samples' normalised geodesic
distances and orientation frames; when the grown anchor sets form several families of maps,
the diffused mean curvature decides between twins
(:func:`~unispec_torch.matching.families.curvature_disagreement`); then the chosen anchors'
targets are polished by a local search on their induced map's orientation and distortion
(:func:`~unispec_torch.matching.anchor_polish.polish_anchors`, ``anchor_polish_*``).
"""

from __future__ import annotations

import numpy as np

from unispec_torch._threads import single_blas_thread
from unispec_torch.matching._timing import start_clock, stopwatch
from unispec_torch.matching.anchor_polish import polish_anchors
from unispec_torch.matching.anchors import AnchorResult, find_anchors
from unispec_torch.matching.config import MatcherConfig
from unispec_torch.matching.families import curvature_disagreement
from unispec_torch.matching.stages import AnchoredPair, PreparedShape


def pair_anchors(
    ps: PreparedShape,
    pt: PreparedShape,
    config: MatcherConfig,
    descriptor=None,
    *,
    relaxed: bool = False,
) -> AnchorResult:
    """The anchors alone: :func:`~unispec_torch.matching.anchors.find_anchors` with the
    configured constants (``anchor_*``, ``max_anchors``, ``use_orientation``, families);
    ``descriptor``: the twin-family test (default: the pair's
    :func:`~unispec_torch.matching.families.curvature_disagreement`). ``relaxed``: the search
    for shapes whose parts differ in proportion (``relaxed_*`` constants: wide distance
    tolerances, more candidates, many-to-one induced maps)."""
    cfg = config
    if descriptor is None:
        descriptor = curvature_disagreement(ps, pt, cfg)
    search = (
        relaxed_search(cfg)
        if relaxed
        else {"num_candidates": cfg.anchor_candidates, "tolerance": cfg.anchor_tolerance}
    )
    both = np.concatenate([ps.hks, pt.hks])
    mean, std = both.mean(0), both.std(0)
    std = np.where(std > 0, std, 1.0)
    anchors = find_anchors(
        ps.normalized_pairwise,
        pt.normalized_pairwise,
        (ps.hks - mean) / std,
        (pt.hks - mean) / std,
        ps.frames,
        pt.frames,
        num_features=cfg.anchor_features,
        max_anchors=cfg.max_anchors,
        num_grow=cfg.anchor_grow,
        use_orientation=cfg.use_orientation,
        orientation_weight=cfg.anchor_orientation_weight,
        family_disagreement=descriptor,
        **search,
    )
    if not cfg.use_orientation or cfg.anchor_polish_rounds == 0:
        return anchors

    def polish(result):
        return polish_anchors(
            ps.normalized_pairwise,
            pt.normalized_pairwise,
            ps.frames,
            pt.frames,
            result,
            orientation_weight=cfg.anchor_orientation_weight,
            distortion_weight=cfg.anchor_polish_distortion,
            max_rounds=cfg.anchor_polish_rounds,
            one_to_one=not relaxed,
            threads=cfg.anchor_threads,
        )

    polished = polish(anchors)
    # only a second opinion uses the runner-up twin; the relaxed retry runs none
    if not relaxed and second_opinion_due(anchors, cfg):
        polished.alternative = polish(anchors.alternative)
    return polished


def second_opinion_due(anchors: AnchorResult, config: MatcherConfig) -> bool:
    """Does the runner-up twin family get a second opinion: there is one and the twin test
    was close (margin below ``second_opinion_margin``; a NaN margin, no test, is not)."""
    return anchors.alternative is not None and anchors.twin_margin < config.second_opinion_margin


def relaxed_search(config: MatcherConfig) -> dict:
    """The :func:`~unispec_torch.matching.anchors.find_anchors` options of the relaxed
    (non-isometric) search."""
    return {
        "num_candidates": config.relaxed_anchor_candidates,
        "extremity_candidates": config.relaxed_extremity_candidates,
        "tolerance": config.relaxed_anchor_tolerance,
        "grow_tolerance": config.relaxed_grow_tolerance,
        "max_triples": config.relaxed_max_triples,
        "one_to_one": False,
    }


def anchor_pair(
    ps: PreparedShape,
    pt: PreparedShape,
    config: MatcherConfig,
    *,
    clock: tuple | None = None,
) -> AnchoredPair:
    """Stage 2: anchors between two prepared shapes (:func:`pair_anchors`), timed.

    Args:
        ps, pt: stage-1 results (:func:`~unispec_torch.matching.prepare.prepare_shape`).
        config: the :class:`~unispec_torch.matching.MatcherConfig`.
        clock: ``(wall, CPU)`` start of the whole match (default: now), for the totals.

    Returns:
        :class:`~unispec_torch.matching.stages.AnchoredPair`.
    """
    clock = start_clock() if clock is None else clock
    timings = {k: ps.timings.get(k, 0.0) + pt.timings.get(k, 0.0) for k in ps.timings}
    # many small BLAS calls: a second (spinning) BLAS thread only costs on 2 busy cores
    descriptor = curvature_disagreement(ps, pt, config)
    with stopwatch(timings, "anchors"), single_blas_thread():
        anchors = pair_anchors(ps, pt, config, descriptor)
    return AnchoredPair(
        source=ps, target=pt, anchors=anchors, timings=timings, clock=clock, descriptor=descriptor
    )
