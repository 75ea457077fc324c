"""How much to trust a match, without ground truth: the signals and the ``doubtful`` flag.

A turned-round map (left/right *and* front/back swapped: a rotation of the body, so it
keeps the surface orientation) reads like a good map to every intrinsic and orientation
test: its orientation agreement is 0.85-0.9, its geodesic distortion within a few per cent
of the truth's. What tells it apart is an extrinsic descriptor, and how clearly it did:

- ``twin_margin``: ``1 - d_best / d_second`` of the anchor stage's descriptor test between
  twin families (:func:`~unispec_torch.matching.families._choose_family`); NaN when the
  anchors formed a single family (nothing to confuse) or no test ran;
- ``descriptor_agreement``: ``1 - disagreement`` of the diffused mean curvature through
  the *final* vertex matches (:class:`~unispec_torch.matching.families.CurvatureDisagreement`,
  the rank correlation, 1 = the map keeps the descriptor's order, about 0 for a random map);
- ``orientation`` (agreement of sample triples, 0.8-0.9 correct, 0.1-0.2 mirrored) and
  ``matched_fraction``.

Two weak signals together also make a match doubtful: an orientation agreement and a
curvature agreement each a little below every good map's (``doubt_joint_*``) are what a map
of parts onto parts of other proportions reads (a long-legged relative matched with the
strict anchors: 0.68 and 0.71, mean error 0.74 / sqrt(area)), where either alone is not.

A match is ``doubtful`` when any signal crosses its :class:`~unispec_torch.matching.
MatcherConfig` threshold (``doubt_*``; evidence in ``docs/results.md``); ``reasons`` says
which, in words a user can act on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["MatchQuality", "assess_match"]


@dataclass
class MatchQuality:
    """Ground-truth-free quality signals of one match (module docstring).

    Attributes:
        twin_margin: float in ``[0, 1]`` or NaN; num_families: anchor families found.
        descriptor_agreement: float (1 = descriptor order kept) or NaN (no descriptor).
        orientation: float in ``[0, 1]``; matched_fraction: float in ``[0, 1]``.
        doubtful: any signal below its threshold, or orientation and curvature agreement both
            below their joint thresholds; reasons: one sentence per signal.
        second_opinion: what the runner-up twin's final map scored, when it was run
            (:meth:`ShapeMatcher._second_opinion <unispec_torch.matching.ShapeMatcher>`).
    """

    twin_margin: float
    num_families: int
    descriptor_agreement: float
    orientation: float
    matched_fraction: float
    doubtful: bool = False
    reasons: list[str] = field(default_factory=list)
    second_opinion: str = ""

    def summary(self) -> str:
        parts = []
        if math.isfinite(self.twin_margin):
            parts.append(f"twin margin {self.twin_margin:.2f}")
        if math.isfinite(self.descriptor_agreement):
            parts.append(f"curvature agreement {self.descriptor_agreement:.2f}")
        text = ", ".join(parts) or "no twin test"
        return f"DOUBTFUL ({'; '.join(self.reasons)}; {text})" if self.doubtful else text


def assess_match(pair, matches: np.ndarray, orientation: float, config) -> MatchQuality:
    """The :class:`MatchQuality` of stage-4 matches.

    Args:
        pair: the :class:`~unispec_torch.matching.stages.AnchoredPair` (anchors, descriptor).
        matches: int64 ``[n]`` target vertex per source sample (-1 = dropped).
        orientation: orientation agreement of the final assignment.
        config: the :class:`~unispec_torch.matching.MatcherConfig` (``doubt_*``).
    """
    anchors = pair.anchors
    matched = float(np.mean(matches >= 0)) if len(matches) else 0.0
    agreement = math.nan
    if pair.descriptor is not None and int((matches >= 0).sum()) >= 3:
        agreement = 1.0 - float(pair.descriptor.of_vertices(pair.source.samples, matches))
    quality = MatchQuality(
        twin_margin=float(anchors.twin_margin),
        num_families=int(anchors.num_families),
        descriptor_agreement=agreement,
        orientation=float(orientation),
        matched_fraction=matched,
    )
    cfg = config
    if quality.twin_margin < cfg.doubt_twin_margin:  # NaN compares False: nothing to doubt
        quality.reasons.append(
            f"the chosen anchor family beat a twin (e.g. the body turned round) by only "
            f"{100 * quality.twin_margin:.0f}% of the curvature test"
        )
    if agreement < cfg.doubt_descriptor_agreement:
        quality.reasons.append(
            f"the final map keeps the mean curvature's order poorly (rank correlation "
            f"{agreement:.2f})"
        )
    if orientation < cfg.doubt_orientation:
        quality.reasons.append(f"orientation agreement {orientation:.2f} (a mirrored map?)")
    elif (  # a curvature agreement below its own threshold has given its reason already
        orientation < cfg.doubt_joint_orientation
        and cfg.doubt_descriptor_agreement <= agreement < cfg.doubt_joint_descriptor_agreement
    ):
        quality.reasons.append(
            f"orientation agreement {orientation:.2f} and curvature rank correlation "
            f"{agreement:.2f} are both weak (parts matched to parts of other proportions?)"
        )
    quality.doubtful = bool(quality.reasons)
    return quality
