"""The matching pipeline: two meshes in, sparse correspondences out (paper sections 3-6).

The stages, in the order data passes through them (each result a dataclass of
:mod:`~unispec_torch.matching.stages`, each stage a function of its own file):

==============================  ===============================  ==========================
stage                           function                         result
==============================  ===============================  ==========================
1. prepare each shape           ``prepare.prepare_shape``        :class:`PreparedShape`
2. anchors                      ``anchoring.anchor_pair``        :class:`AnchoredPair`
3. correspond (the layers)      ``correspond.correspond``        :class:`Assignment`
4. refine and outliers          ``refinement.refine_and_reject`` :class:`RefinedMatches`
(all four)                      :class:`ShapeMatcher` ``.match`` :class:`MatchResult`
5. dense                        ``dense.dense_from_match``       int64 ``[N_s]`` point map
==============================  ===============================  ==========================

The algorithms the stages call: :mod:`~unispec_torch.matching.orientation` (triple
orientation, frames), :mod:`~unispec_torch.matching.anchors` (the anchor search),
:mod:`~unispec_torch.matching.families` (twin families of anchor maps),
:mod:`~unispec_torch.matching.anchor_polish` (:func:`polish_anchors`: anchors on the wrong
side of the body moved back),
:mod:`~unispec_torch.matching.vertex_refinement` (:func:`refine_matches`),
:mod:`~unispec_torch.matching.outliers` (:func:`reject_outliers`,
:func:`drop_disagreements`); the constants: :mod:`~unispec_torch.matching.config`
(:class:`MatcherConfig`, :data:`PRESETS`; the defaults' evidence is in ``docs/results.md``).
"""

from unispec_torch.matching.anchor_polish import polish_anchors
from unispec_torch.matching.anchoring import anchor_pair
from unispec_torch.matching.anchors import (
    AnchorResult,
    find_anchors,
    geodesic_field_assignment,
    map_distortion,
)
from unispec_torch.matching.config import PRESETS, MatcherConfig
from unispec_torch.matching.correspond import correspond, orientation_penalty, pair_features
from unispec_torch.matching.matcher import ShapeMatcher
from unispec_torch.matching.orientation import (
    OrientationFrames,
    distance_gradients,
    orientation_agreement,
    orientation_disagreement,
    triple_orientation,
)
from unispec_torch.matching.outliers import drop_disagreements, reject_outliers
from unispec_torch.matching.prepare import prepare_shape, prepare_shapes
from unispec_torch.matching.refinement import refine_and_reject, spectral_start
from unispec_torch.matching.stages import (
    AnchoredPair,
    Assignment,
    MatchResult,
    PreparedShape,
    RefinedMatches,
)
from unispec_torch.matching.vertex_refinement import refine_matches

__all__ = [
    "MatcherConfig",
    "PRESETS",
    "ShapeMatcher",
    "PreparedShape",
    "AnchoredPair",
    "Assignment",
    "RefinedMatches",
    "MatchResult",
    "prepare_shape",
    "prepare_shapes",
    "anchor_pair",
    "correspond",
    "pair_features",
    "orientation_penalty",
    "refine_and_reject",
    "spectral_start",
    "refine_matches",
    "reject_outliers",
    "drop_disagreements",
    "OrientationFrames",
    "AnchorResult",
    "distance_gradients",
    "triple_orientation",
    "orientation_agreement",
    "orientation_disagreement",
    "geodesic_field_assignment",
    "map_distortion",
    "find_anchors",
    "polish_anchors",
]
