"""The results the pipeline's stages hand on, one small dataclass per stage.

Data passes one way; each stage takes the previous stage's result, so a user or a test can
run, inspect or replace one stage (:meth:`~unispec_torch.matching.ShapeMatcher.match` is the
list of them):

1. prepare each shape (:func:`~unispec_torch.matching.prepare.prepare_shape`) ->
   :class:`PreparedShape`;
2. anchors (:func:`~unispec_torch.matching.anchoring.anchor_pair`) -> :class:`AnchoredPair`;
3. correspond, the layers (:func:`~unispec_torch.matching.correspond.correspond`) ->
   :class:`Assignment`;
4. refine and outliers (:func:`~unispec_torch.matching.refinement.refine_and_reject`) ->
   :class:`RefinedMatches`; the four together -> :class:`MatchResult`;
5. dense (:func:`~unispec_torch.dense.dense_from_match`) -> int64 ``[N_s]`` point map.

``n`` / ``m``: samples of the source / target; ``N``: vertices of a mesh; ``k``: anchors.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from unispec_torch._format import format_quantity
from unispec_torch.matching.anchors import AnchorResult
from unispec_torch.matching.config import MatcherConfig
from unispec_torch.matching.orientation import OrientationFrames, orientation_agreement
from unispec_torch.matching.quality import MatchQuality, assess_match


@dataclass
class PreparedShape:
    """Stage 1 (:func:`~unispec_torch.matching.prepare.prepare_shape`): everything the
    matcher computes on one mesh, independent of the other shape.

    Attributes:
        mesh: :class:`~unispec_torch.mesh.TriMesh`; operators: ``MeshOperators``.
        samples: int64 ``[n]`` vertex indices (farthest-point order).
        sample_distances: float64 ``[n, N]`` geodesic distances from each sample.
        pairwise: float64 ``[n, n]`` (symmetrised); d_max: its maximum.
        spacing: median nearest-sample distance (units of ``d_max``).
        hks: float64 ``[n, T]`` scaled log-HKS at the samples (``features="learned"``: the
            ``[n, C]`` learned features there).
        frames: :class:`~unispec_torch.matching.orientation.OrientationFrames` (``[n, n, 3]``
            gradients, ``[n, 3]`` normals).
        timings: seconds per stage.
        dense_operators: a larger eigenbasis for the dense step (``dense_eigenpairs``),
            computed in stage 1 when the config's ``prepare_dense`` says so, else on demand
            by :func:`~unispec_torch.dense.dense_from_match` (None until then).
        vertex_features: float32 ``[N, C]`` learned features of every vertex
            (``features="learned"``: their rows at ``samples`` are ``hks``; otherwise those
            of the dense step, ``dense_descriptors="learned"``, computed in stage 1 with
            ``prepare_dense`` or on demand by the dense step), or None.
        features_weights: the checkpoint ``vertex_features`` came from (None: the shipped
            one); a config with other ``weights`` computes its own.
    """

    mesh: object
    operators: object
    samples: np.ndarray
    sample_distances: np.ndarray
    pairwise: np.ndarray
    d_max: float
    spacing: float
    hks: np.ndarray
    frames: OrientationFrames
    timings: dict = field(default_factory=dict)
    dense_operators: object | None = None
    vertex_features: np.ndarray | None = None
    features_weights: str | None = None

    @property
    def normalized_pairwise(self) -> np.ndarray:
        return self.pairwise / self.d_max


@dataclass
class AnchoredPair:
    """Stage 2 (:func:`~unispec_torch.matching.anchoring.anchor_pair`): two prepared shapes
    and the anchor correspondences between their samples.

    Attributes:
        source, target: :class:`PreparedShape` with ``n`` / ``m`` samples.
        anchors: :class:`~unispec_torch.matching.anchors.AnchorResult`: int64 ``[k]`` sample
            indices ``source`` / ``target`` (rows of each shape's ``pairwise``), the induced
            int64 ``[n]`` ``sample_map`` and its scores.
        timings: seconds per stage so far (both shapes' preparation summed, ``anchors``);
            the later stages add theirs.
        clock: ``(wall, CPU)`` start of the whole match (CPU None inside a batch, where one
            pair's CPU time is not separable).
        descriptor: the pair's twin-family test
            (:class:`~unispec_torch.matching.families.CurvatureDisagreement`, or None), kept
            so that the final map's quality is judged by the same descriptor.
    """

    source: PreparedShape
    target: PreparedShape
    anchors: AnchorResult
    timings: dict
    clock: tuple
    descriptor: object | None = None


@dataclass
class Assignment:
    """Stage 3 (:func:`~unispec_torch.matching.correspond.correspond`): the layers' output.

    Attributes:
        soft: float32 ``[n, m]`` Sinkhorn correspondence of the samples.
        hard: int64 ``[n]`` target *sample* per source sample, the linear assignment of the
            cost (with the orientation term when configured; -1 = left out).
    """

    soft: np.ndarray
    hard: np.ndarray


@dataclass
class RefinedMatches:
    """Stage 4 (:func:`~unispec_torch.matching.refinement.refine_and_reject`): vertex matches.

    Attributes:
        matches: int64 ``[n]`` target *vertex* per source sample after vertex refinement,
            the spectral restart and outlier control (-1 = dropped).
        num_outliers: matches flagged (outlier control and spectral consensus);
        num_reassigned: of those, re-assigned; num_dropped: set to -1.
    """

    matches: np.ndarray
    num_outliers: int = 0
    num_reassigned: int = 0
    num_dropped: int = 0


@dataclass
class MatchResult:
    """Output of :meth:`~unispec_torch.matching.ShapeMatcher.match`: the stages' results in one.

    Built by :meth:`from_stages`; the dense stage
    (:func:`~unispec_torch.dense.dense_from_match`) takes it.

    Attributes:
        source_samples: int64 ``[n]`` source vertex indices; target_samples: int64 ``[m]``.
        soft: float32 ``[n, m]`` Sinkhorn correspondence; hard: int64 ``[n]`` target *sample*
            index per source sample (the linear assignment; -1 unmatched).
        matches: int64 ``[n]`` target *vertex* per source sample after refinement and
            outlier control (-1 = dropped).
        anchors: :class:`~unispec_torch.matching.anchors.AnchorResult` (sample indices);
            anchor_vertices: int64 ``[k, 2]`` (source vertex, target vertex).
        matched_fraction: share of source samples with a match.
        num_outliers: matches flagged (by the outlier control, and by the spectral
            consensus, :func:`~unispec_torch.matching.outliers.drop_disagreements`);
            num_reassigned: of those, re-assigned; num_dropped: set to -1.
        orientation: orientation agreement of the final matches.
        timings: seconds per stage (``load``, ``operators``, ``sampling``, ``signatures``,
            ``anchors``, ``correspondence``, ``refinement``, of which ``spectral`` is the
            spectral restart's functional map, ``total``).
        source_mesh, target_mesh, source_operators, target_operators: for the dense step
            (:func:`unispec_torch.dense.dense_from_match`) and for evaluation.
        source, target: the :class:`PreparedShape` of each side.
        config: the :class:`MatcherConfig` used.
        quality: :class:`~unispec_torch.matching.quality.MatchQuality`, how much to trust
            the match without ground truth (``quality.doubtful``, ``quality.reasons``).
    """

    source_samples: np.ndarray
    target_samples: np.ndarray
    soft: np.ndarray
    hard: np.ndarray
    matches: np.ndarray
    anchors: AnchorResult
    anchor_vertices: np.ndarray
    matched_fraction: float
    num_outliers: int
    num_reassigned: int
    num_dropped: int
    orientation: float
    timings: dict
    source_mesh: object
    target_mesh: object
    source_operators: object
    target_operators: object
    source: PreparedShape
    target: PreparedShape
    config: MatcherConfig
    quality: MatchQuality | None = None

    @property
    def doubtful(self) -> bool:
        return bool(self.quality is not None and self.quality.doubtful)

    @classmethod
    def from_stages(
        cls,
        pair: AnchoredPair,
        assignment: Assignment,
        refined: RefinedMatches,
        config: MatcherConfig,
    ) -> MatchResult:
        """Assemble the result of stages 1-4; stops the clock (``timings["total"]``)."""
        ps, pt, anchors, timings = pair.source, pair.target, pair.anchors, pair.timings
        t_start, c_start = pair.clock
        timings["total"] = time.perf_counter() - t_start
        if c_start is not None:
            timings["total_cpu"] = time.process_time() - c_start
        orientation = orientation_agreement(
            ps.frames, pt.frames, assignment.hard, ps.normalized_pairwise
        )
        return cls(
            source_samples=ps.samples,
            target_samples=pt.samples,
            soft=assignment.soft,
            hard=assignment.hard,
            matches=refined.matches,
            anchors=anchors,
            anchor_vertices=np.stack([ps.samples[anchors.source], pt.samples[anchors.target]], 1),
            matched_fraction=float(np.mean(refined.matches >= 0)),
            num_outliers=refined.num_outliers,
            num_reassigned=refined.num_reassigned,
            num_dropped=refined.num_dropped,
            orientation=orientation,
            timings=timings,
            source_mesh=ps.mesh,
            target_mesh=pt.mesh,
            source_operators=ps.operators,
            target_operators=pt.operators,
            source=ps,
            target=pt,
            config=config,
            quality=assess_match(pair, refined.matches, orientation, config),
        )

    def summary(self) -> str:
        a = self.anchors
        return (
            f"{len(self.source_samples)} -> {len(self.target_samples)} samples, "
            f"{a.num_anchors} anchors kept ({a.num_rejected} rejected), "
            f"matched {self.matched_fraction:.3f} ({self.num_dropped} dropped, "
            f"{self.num_reassigned} re-assigned), "
            f"orientation agreement {format_quantity(self.orientation, '.2f')}, "
            f"{format_quantity(self.timings.get('total'), '.2f')} s wall, "
            f"{format_quantity(self.timings.get('total_cpu'), '.2f')} s CPU"
            # e.g. which anchor family won and by how much: worth seeing on every run
            + "".join(f"; {message}" for message in a.messages)
            + (f"; {self.quality.summary()}" if self.quality is not None else "")
        )
