"""The matcher's constants (:class:`MatcherConfig`) and its presets (:data:`PRESETS`).

Presets:

- ``paper``: the paper's constants literally: ``w_S = 0.005``, ``sigma = 0.005``,
  ``lambda = 1``, no degree balancing, no vertex refinement, no outlier control.
- ``default``: constants chosen by measurement on the shared TOSCA pairs (cat0->cat1,
  michael1->michael2, both also against a decimated, vertex-shuffled target); every
  default's measured justification is in ``docs/results.md``, section "Why the defaults".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from unispec_torch._checks import (
    check_choice,
    check_device,
    check_field_types,
    check_nonnegative_int,
    check_positive_int,
)
from unispec_torch.errors import ConfigError


@dataclass(frozen=True)
class MatcherConfig:
    """Every constant of the pipeline (frozen; build variants with ``dataclasses.replace``).

    Signatures: ``features`` (``"hks"``: scaled log-HKS, the paper; ``"learned"``: the
    per-vertex features of a trained :class:`~unispec_torch.learning.LearnedCorrespondence`,
    ``weights`` a checkpoint path, None = the shipped FAUST_r DiffusionNet), used by the
    anchors and the layers alike. The dense step's searches take the same network's features
    of every vertex whatever ``features`` says (``dense_descriptors``, below). The ``learned``
    preset also sets ``dense_descriptor_weight = 1``; ``features="learned"`` alone keeps the
    default 0.5.

    Sampling / operators: ``num_samples`` (n per shape), ``num_eigenpairs``,
    ``hks_num_times``, ``sampling`` (``"fps"`` or ``"importance"``), ``seed``, ``geodesics``
    (``"sequential"``: one potpourri3d heat solve per FPS step, the fields and the choice
    alike; ``"batched"``: FPS picks the samples on pruned edge-graph Dijkstra and their
    heat-method distance fields come in one batched solve, the ``"scipy"`` backend of
    :class:`~unispec_torch.mesh.GeodesicSolver`: 2.5x faster sampling, as good on FAUST_r,
    worse on michael1 -> michael2, so not the default; docs/results.md, "Speed").

    Layers: ``spatial_weight`` (``w_S``: ``sigma_S = w_S d_max``), ``sigma`` (signature kernel
    width; None = median nearest-neighbour heuristic), ``signature_weight`` (``lambda`` of
    eq. 6, applied after block normalisation when ``normalize_signatures``), ``dim``
    (embedding dimension), ``orthogonalize`` (SLH), ``balance`` (degree balancing of R
    against P and Q), ``temperature`` (Sinkhorn), ``sinkhorn_iterations`` (its iteration cap:
    at 200 the soft matrix of TOSCA_r cat5 -> cat9 kept marginals 1.8% off and warned;
    docs/results.md, "Why the defaults"), ``assignment`` (``"embedding"`` = the paper;
    ``"signatures"`` = assignment on the combined signature distance; ``"slh"`` = on the
    SLH affinity only: ablations).

    Anchors: ``anchor_features``, ``anchor_candidates``, ``anchor_tolerance``,
    ``max_anchors``, ``anchor_grow`` (triples grown to full sets), ``use_orientation``,
    ``anchor_orientation_weight`` (orientation term of the anchors' induced maps, units of
    ``d_max``), ``family_curvature_scale`` (when the grown anchor sets form
    several families of maps, each family's map is carried to ``family_queries``
    area-sampled source vertices and the family that best keeps the mean curvature,
    diffused over this length in units of ``d_max``, wins,
    :func:`~unispec_torch.dense.descriptor_disagreement`; None = lowest distortion wins),
    ``assignment_orientation_weight``
    (orientation disagreement with the anchors added to the final assignment cost, which is
    divided by its mean first; 0 = off), ``anchor_polish_rounds`` (after the family choice,
    at most this many moves of single anchor targets or exchanges of two that raise the
    induced map's orientation agreement minus ``anchor_polish_distortion`` times its
    distortion, :func:`~unispec_torch.matching.anchor_polish.polish_anchors`; 0 = off).

    Refinement / outliers: ``refine`` (vertex-level), ``refine_passes``, ``refine_radius`` (in
    sample spacings), ``refine_follow`` (windows centred on the previous pass's vertices
    rather than the assigned samples), ``refine_scale`` (locality of the reference weights, units of
    ``d_max``), ``outliers`` (detect / re-assign / drop), ``outlier_factor`` (a match is an
    outlier when its consistency cost exceeds ``outlier_factor`` times the median cost),
    ``min_matched_fraction`` (never drop more).

    Spectral consensus (with ``refine``): ``spectral_refine`` (after ``pre_refine_passes``
    refinement passes from the assignment, a functional map of ``spectral_size``
    eigenpairs, fitted on ``spectral_subset`` vertices per shape, carries every sample to
    the other shape, :func:`~unispec_torch.dense.spectral_transfer`; the ``refine_passes``
    passes then start there, so a region whose assignment slid as a whole comes back),
    ``consensus_tolerance`` (a final match farther than this from the pre-refined one, in
    units of ``d_max``, is dropped, largest disagreement first, within
    ``min_matched_fraction``, unless the pre-refined match was itself an outlier by the
    ``outlier_factor`` rule; None = keep all).

    Quality (:mod:`~unispec_torch.matching.quality`): a match is ``doubtful`` when the
    anchor family beat its twin by less than ``doubt_twin_margin`` of the curvature test, when
    the final map's curvature rank correlation is below ``doubt_descriptor_agreement``, or
    its orientation agreement below ``doubt_orientation``, or when both are weak at once:
    orientation below ``doubt_joint_orientation`` *and* curvature agreement below
    ``doubt_joint_descriptor_agreement`` (a map of parts onto parts of other proportions;
    ``doubt_joint_orientation = 0`` = never);
    the dense map is doubtful when it strays more than ``doubt_dense_stray`` target sample
    spacings from the sample-level map (:func:`~unispec_torch.dense.dense_map_doubts`). A
    twin margin below
    ``second_opinion_margin`` carries the runner-up twin family through stages 3-4 too, and
    the runner-up's final map wins when its curvature agreement is clearly higher, or higher
    and its orientation agreement above the winner's by ``second_opinion_orientation``
    (0 = never).

    Non-isometric retry (:meth:`~unispec_torch.matching.ShapeMatcher.match`): when the final
    map's orientation agreement is below ``relaxed_anchors_below`` (None = never), the anchors
    are searched again for parts of other proportions (triples consistent within
    ``relaxed_anchor_tolerance``, ``relaxed_anchor_candidates`` HKS candidates per feature and
    the target's first ``relaxed_extremity_candidates`` samples whatever their HKS, at most
    ``relaxed_max_triples`` scored, growth within ``relaxed_grow_tolerance``, many-to-one
    induced maps); when that anchor map's distortion is below ``relaxed_distortion_ratio`` of
    the first one's, stages 3-4 run again and that map is kept when it keeps both the
    orientation and the mean curvature better.

    Dense step (:func:`~unispec_torch.dense.dense_from_match`): ``dense_eigenpairs``
    eigenpairs per mesh for ZoomOut (None = the matcher's ``num_eigenpairs``; more are
    computed on demand), ``dense_bijective`` (ZoomOut's two-way point maps: True, False or
    ``"auto"``: when the two-way map strays from the sample-level map by more than
    ``dense_auto_above`` target sample spacings, the one-way map too, kept when the two-way
    map strays ``dense_auto_ratio`` times as far; when the two-way map strays and the dense
    step's basis (``dense_eigenpairs`` unless the call gives another) exceeds
    ``dense_fallback_eigenpairs``, that choice is made on the smaller basis instead: a map
    that leaves the sample-level map is one the finer basis does not fit, as on parts of
    other proportions), ``dense_descriptors`` (``"learned"``: the learned per-vertex features
    of ``weights`` join the dense step's searches, whichever ``features`` the sample-level
    stages use; with ``features="hks"`` they are computed for the dense step, once per
    prepared shape; None = spectral coordinates only), ``dense_descriptor_weight`` (their
    weight in those searches, :func:`~unispec_torch.dense.dense_correspondence`; None =
    spectral only), ``dense_descriptor_levels`` (the features also join every ZoomOut level,
    not only the final search), ``dense_reversed_below`` (samples around which the dense map keeps
    fewer than this share of the faces' orientation lose their matches and the dense map is
    computed again, kept when more than ``dense_reversed_share`` of them moved farther than
    ``dense_reversed_moved`` target sample spacings and the map keeps the samples' distances
    better;
    :func:`~unispec_torch.dense.reversed_regions.relandmark_reversed`, neighbourhoods of
    ``dense_reversed_radius`` sample spacings; None = never), ``dense_reversed_screen_eigenpairs``
    (100) and ``dense_reversed_screen_subset`` (1000 vertices): the recomputation is first made
    on this basis and ZoomOut subset, and made in full only when more than half of
    ``dense_reversed_share`` of the released samples moved farther than
    ``dense_reversed_moved`` there; no screen when its basis is not smaller than the dense
    step's, None = never screen), ``prepare_dense`` (compute the
    ``dense_eigenpairs`` basis, and the learned features of ``dense_descriptors``, in stage 1,
    inside the ``prepare_workers`` processes, instead of on demand in the dense step: the
    CLI's ``match --dense``; the same basis and features either way).

    Execution: ``device``, ``dtype`` (``"float64"`` or ``"float32"``), ``num_threads``
    (torch intra-op threads; None = leave as is), ``prepare_workers`` (2: the two meshes of a
    match are prepared in forked processes at once, :func:`~unispec_torch.matching.prepare.
    prepare_shapes`; 1 = here, one after the other; keep 1 inside worker processes that
    already fill the cores, e.g. ``benchmark --workers``), ``anchor_threads`` (Python threads
    that score the anchor polish's moves at once, the same anchors for any count; 1 for the
    same reason), ``speculate_relaxed`` (start the relaxed anchor search of the retry in a
    forked process right after stage 2, while stages 3-4 run, and keep it only when the retry
    is due: the same result, sooner on a machine with an idle core; False for the same
    reason).

    Why each default: ``docs/results.md``, section "Why the defaults: every constant of
    ``MatcherConfig``" (one row per field, with the measurement that chose it or "not swept").
    """

    num_samples: int = 200
    features: str = "hks"
    weights: str | None = None
    num_eigenpairs: int = 50
    hks_num_times: int = 16
    sampling: str = "fps"
    seed: int = 0
    geodesics: str = "sequential"
    spatial_weight: float = 0.05
    sigma: float | None = None
    signature_weight: float = 1.0
    normalize_signatures: bool = True
    dim: int = 20
    orthogonalize: bool = True
    balance: bool = True
    temperature: float = 0.05
    sinkhorn_iterations: int = 1000
    assignment: str = "embedding"
    anchor_features: int = 12
    anchor_candidates: int = 6
    anchor_tolerance: float = 0.08
    max_anchors: int = 16
    anchor_grow: int = 24
    use_orientation: bool = True
    anchor_orientation_weight: float = 0.15
    assignment_orientation_weight: float = 0.75
    anchor_polish_rounds: int = 8
    anchor_polish_distortion: float = 5.0
    family_curvature_scale: float | None = 0.015
    family_queries: int = 2000
    refine: bool = True
    refine_passes: int = 6
    refine_radius: float = 2.0
    refine_scale: float = 0.07
    refine_follow: bool = True
    spectral_refine: bool = True
    spectral_size: int = 50
    spectral_subset: int = 1000
    pre_refine_passes: int = 3
    consensus_tolerance: float | None = 0.05
    outliers: bool = True
    outlier_factor: float = 3.0
    min_matched_fraction: float = 0.9
    doubt_twin_margin: float = 0.15
    doubt_descriptor_agreement: float = 0.6
    doubt_orientation: float = 0.6
    doubt_joint_orientation: float = 0.8
    doubt_joint_descriptor_agreement: float = 0.75
    doubt_dense_stray: float | None = 1.0
    second_opinion_margin: float = 0.25
    second_opinion_orientation: float = 0.1
    relaxed_anchors_below: float | None = 0.8
    relaxed_anchor_tolerance: float = 0.35
    relaxed_anchor_candidates: int = 6
    relaxed_extremity_candidates: int = 24
    relaxed_grow_tolerance: float = 0.15
    relaxed_max_triples: int = 20000
    relaxed_distortion_ratio: float = 0.5
    dense_eigenpairs: int | None = 200
    dense_bijective: bool | str = "auto"
    dense_auto_ratio: float = 1.1
    dense_auto_above: float = 0.8
    dense_fallback_eigenpairs: int | None = 100
    dense_descriptors: str | None = "learned"
    dense_descriptor_weight: float | None = 0.5
    dense_descriptor_levels: bool = True
    dense_reversed_below: float | None = 0.6
    dense_reversed_radius: float = 1.5
    dense_reversed_moved: float = 3.0
    dense_reversed_share: float = 0.05
    dense_reversed_screen_eigenpairs: int | None = 100
    dense_reversed_screen_subset: int = 1000
    prepare_dense: bool = False
    device: str = "cpu"
    dtype: str = "float64"
    num_threads: int | None = None
    prepare_workers: int = 1
    anchor_threads: int = 1
    speculate_relaxed: bool = False

    def __post_init__(self):
        check_field_types(self)  # first: num_samples="60" must not reach the comparisons
        check_device(self.device)
        if self.num_threads is not None:
            check_positive_int(self.num_threads, "num_threads")
        check_positive_int(self.prepare_workers, "prepare_workers")
        check_positive_int(self.anchor_threads, "anchor_threads")
        if self.num_samples < 3:
            raise ConfigError(f"num_samples must be >= 3, got {self.num_samples}")
        if self.num_eigenpairs < 2:
            raise ConfigError(f"num_eigenpairs must be >= 2, got {self.num_eigenpairs}")
        check_choice(self.sampling, "sampling", ("fps", "importance"))
        check_choice(self.geodesics, "geodesics", ("batched", "sequential"))
        check_choice(self.features, "features", ("hks", "learned"))
        check_choice(self.assignment, "assignment", ("embedding", "signatures", "slh"))
        check_choice(self.dtype, "dtype", ("float32", "float64"))
        if not 0.0 <= self.min_matched_fraction <= 1.0:
            raise ConfigError(
                f"min_matched_fraction must be in [0, 1], got {self.min_matched_fraction}"
            )
        for name in (
            "spatial_weight",
            "signature_weight",
            "temperature",
            "refine_radius",
            "refine_scale",
            "outlier_factor",
            "anchor_tolerance",
            "relaxed_anchor_tolerance",
            "relaxed_grow_tolerance",
            "dense_auto_above",
            "relaxed_distortion_ratio",
            "dense_reversed_radius",
            "dense_reversed_moved",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a positive number, got {value!r}")
        for name in (
            "spectral_size",
            "spectral_subset",
            "sinkhorn_iterations",
            "family_queries",
            "relaxed_anchor_candidates",
            "relaxed_max_triples",
        ):
            check_positive_int(getattr(self, name), name)
        for name in ("pre_refine_passes", "relaxed_extremity_candidates", "anchor_polish_rounds"):
            check_nonnegative_int(getattr(self, name), name)
        for name in (
            "anchor_orientation_weight",
            "assignment_orientation_weight",
            "anchor_polish_distortion",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be a number >= 0, got {value!r}")
        for name in (
            "doubt_twin_margin",
            "doubt_descriptor_agreement",
            "doubt_orientation",
            "doubt_joint_orientation",
            "doubt_joint_descriptor_agreement",
            "second_opinion_margin",
            "second_opinion_orientation",
            "relaxed_anchors_below",
            "dense_reversed_below",
            "dense_reversed_share",
        ):
            value = getattr(self, name)
            # None: never retry / never release reversed landmarks
            optional = name in ("relaxed_anchors_below", "dense_reversed_below")
            if value is None and optional:
                continue
            if isinstance(value, bool) or not (
                isinstance(value, (int, float)) and np.isfinite(value) and 0 <= value <= 1
            ):
                what = "None or a number" if optional else "a number"
                raise ConfigError(f"{name} must be {what} in [0, 1], got {value!r}")
        check_positive_int(self.dense_reversed_screen_subset, "dense_reversed_screen_subset")
        for name in ("dense_eigenpairs", "dense_fallback_eigenpairs",
                     "dense_reversed_screen_eigenpairs"):
            if getattr(self, name) is not None:
                check_positive_int(getattr(self, name), name)
        check_choice(self.dense_bijective, "dense_bijective", (True, False, "auto"))
        check_choice(self.dense_descriptors, "dense_descriptors", (None, "learned"))
        check_choice(self.dense_descriptor_levels, "dense_descriptor_levels", (True, False))
        if not (np.isfinite(self.dense_auto_ratio) and self.dense_auto_ratio >= 1):
            raise ConfigError(f"dense_auto_ratio must be >= 1, got {self.dense_auto_ratio!r}")
        for name in (
            "consensus_tolerance",
            "dense_descriptor_weight",
            "doubt_dense_stray",
            "family_curvature_scale",
            "sigma",
        ):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be None or > 0, got {value!r}")


PRESETS: dict[str, dict] = {
    # the paper's constants, literally (section 6): w_S = 0.005, sigma = 0.005, lambda = 1
    "paper": dict(
        spatial_weight=0.005,
        sigma=0.005,
        signature_weight=1.0,
        balance=False,
        refine=False,
        outliers=False,
        assignment_orientation_weight=0.0,
        anchor_polish_rounds=0,
        relaxed_anchors_below=None,
        dense_bijective=True,
        dense_reversed_below=None,
        dense_descriptors=None,
    ),
    # chosen by measurement (docs/results.md, "Why the defaults"; notes/issue-4.md)
    "default": dict(),
    # the default pipeline on learned features (docs/results.md, "Learned features")
    "learned": dict(features="learned", dense_descriptor_weight=1.0),
}
