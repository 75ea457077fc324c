"""The end-to-end matcher: two meshes in, sparse correspondences out (paper sections 3-6).

:meth:`ShapeMatcher.match` strings the pipeline's stages, each a function of its own file
whose result is a dataclass of :mod:`~unispec_torch.matching.stages` (per-stage wall times
in ``MatchResult.timings``):

1. prepare each shape (:func:`~unispec_torch.matching.prepare.prepare_shape`);
2. anchors (:func:`~unispec_torch.matching.anchoring.anchor_pair`);
3. correspond, the layers (:func:`~unispec_torch.matching.correspond.correspond`);
4. refine and outliers (:func:`~unispec_torch.matching.refinement.refine_and_reject`);
5. dense, on demand (:func:`~unispec_torch.dense.dense_from_match` of the result).
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
import warnings

import numpy as np
import torch

from unispec_torch._forked import ForkedCall
from unispec_torch._format import pair_label
from unispec_torch._threads import single_blas_thread, torch_threads
from unispec_torch.errors import ConfigError, DoubtfulMatchWarning
from unispec_torch.matching._timing import start_clock, stopwatch
from unispec_torch.matching.anchoring import anchor_pair, pair_anchors, second_opinion_due
from unispec_torch.matching.anchors import AnchorResult
from unispec_torch.matching.config import PRESETS, MatcherConfig
from unispec_torch.matching.correspond import correspond, pair_features
from unispec_torch.matching.prepare import prepare_shape, prepare_shapes
from unispec_torch.matching.refinement import refine_and_reject
from unispec_torch.matching.stages import MatchResult, PreparedShape


class ShapeMatcher:
    """Sparse shape correspondence with the unified spectral embedding.

    Args:
        preset: ``"default"`` (measured constants) or ``"paper"`` (literal constants).
        **overrides: any :class:`MatcherConfig` field.

    Example:
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> s, t = synthetic_pair(seed=0)
        >>> res = ShapeMatcher(num_samples=60, num_eigenpairs=30).match(s, t)
        >>> res.matches.shape
        (60,)
    """

    def __init__(self, preset: str = "default", **overrides):
        if preset not in PRESETS:
            raise ConfigError(f"unknown preset {preset!r}; use one of {sorted(PRESETS)}")
        known = {f.name for f in dataclasses.fields(MatcherConfig)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ConfigError(f"unknown matcher option(s) {unknown}; known: {sorted(known)}")
        self.preset = preset
        self.config = MatcherConfig(**{**PRESETS[preset], **overrides})

    def prepare(self, source) -> PreparedShape:
        """Stage 1 on one mesh (:func:`~unispec_torch.matching.prepare.prepare_shape`)."""
        return prepare_shape(source, self.config)

    def pair_features(
        self, ps: PreparedShape, pt: PreparedShape, anchors: AnchorResult
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The tensors the learning layers get for one pair
        (:func:`~unispec_torch.matching.correspond.pair_features`): ``(f_s [n, C],
        f_t [m, C], D_s [n, n], D_t [m, m])``; baselines use them to run on exactly the
        signatures of the unified method."""
        return pair_features(ps, pt, anchors, self.config)

    def _anchored(self, source, target):
        """Stages 1 and 2 (a :class:`PreparedShape` is reused as is); the clock starts here."""
        clock = start_clock()
        given = [s for s in (source, target) if not isinstance(s, PreparedShape)]
        prepared = iter(prepare_shapes(given, self.config, workers=self.config.prepare_workers))
        ps = source if isinstance(source, PreparedShape) else next(prepared)
        pt = target if isinstance(target, PreparedShape) else next(prepared)
        return anchor_pair(ps, pt, self.config, clock=clock)

    def match(self, source, target) -> MatchResult:
        """Match two shapes.

        Args:
            source, target: a path, a ``trimesh.Trimesh``, a :class:`~unispec_torch.mesh.TriMesh`,
                a ``(vertices [N, 3], faces [F, 3])`` pair of arrays or tensors, or a
                :class:`PreparedShape` from :meth:`prepare` (reused as is).

        Returns:
            :class:`MatchResult`.

        Raises:
            MeshFileError, MeshError, SamplingError, ConfigError: bad inputs.
        """
        cfg = self.config
        with torch_threads(cfg.num_threads):
            pair = self._anchored(source, target)  # stages 1 and 2
            with self._relaxed_in_background(pair) as relaxed:
                with stopwatch(pair.timings, "correspondence"):
                    (assignment,) = correspond([pair], cfg)  # stage 3
                with stopwatch(pair.timings, "refinement"):
                    refined = refine_and_reject(pair, assignment, cfg)  # stage 4
                result = MatchResult.from_stages(pair, assignment, refined, cfg)
                result = self._second_opinion(pair, result)
                return _warn_if_doubtful(self._relaxed_retry(pair, result, relaxed))

    def _relaxed_in_background(self, pair):
        """With ``speculate_relaxed``: the relaxed anchor search of :meth:`_relaxed_retry`
        started in a forked process, on the core that stages 3-4 leave idle (it depends on
        stage 2 alone); a context manager that cancels it unless the retry took it. The
        child runs torch on one thread: the same result as here when torch runs on one
        thread (``num_threads=1``, the CLI's default); :meth:`match_batch` does not
        speculate. The CPU time of a cancelled search is not counted."""
        cfg = self.config
        if not (cfg.speculate_relaxed and _retry_enabled(cfg) and str(cfg.device) == "cpu"):
            return contextlib.nullcontext()
        return ForkedCall(_relaxed_search, pair, cfg)

    def _second_opinion(self, pair, result: MatchResult) -> MatchResult:
        """When the twin test was close (margin below ``second_opinion_margin``), carry the
        runner-up twin family through stages 3-4 as well and keep the final map that better
        keeps the mean curvature: thousands of refined matches judge the map better than the
        anchors' geodesic-field map (TOSCA_r cat1 -> cat6: margin 0.09, the turned-round
        family won the anchor test; its final map's curvature agreement was 0.54)."""
        cfg, anchors = self.config, pair.anchors
        if not second_opinion_due(anchors, cfg):
            return result
        other = dataclasses.replace(pair, anchors=anchors.alternative, timings=dict(pair.timings))
        with stopwatch(other.timings, "second_opinion"):
            (assignment,) = correspond([other], cfg)
            refined = refine_and_reject(other, assignment, cfg)
        rival = MatchResult.from_stages(other, assignment, refined, cfg)
        ours, theirs = result.quality.descriptor_agreement, rival.quality.descriptor_agreement
        better, decisive = prefer_runner_up(result.quality, rival.quality, cfg)
        winner = rival if better else result
        _carry_totals(winner, rival, ("second_opinion", "second_opinion_cpu"))
        kept = "runner-up" if winner is rival else "anchor winner"
        winner.quality.second_opinion = (
            f"second opinion: curvature agreement {ours:.3f} (anchor winner) against "
            f"{theirs:.3f} (runner-up twin), {kept} kept"
        )
        winner.anchors.messages.append(winner.quality.second_opinion)
        if decisive or winner is rival:
            # the final maps disagree clearly on the descriptor (or orientation chose): the
            # close anchor test is settled, no longer a reason for doubt
            winner.quality.reasons = [r for r in winner.quality.reasons if "twin" not in r]
            winner.quality.doubtful = bool(winner.quality.reasons)
        return winner

    def _relaxed_retry(self, pair, result: MatchResult, relaxed=None) -> MatchResult:
        """When the final map keeps the orientation poorly (below ``relaxed_anchors_below``),
        search the anchors again for parts of other proportions (:func:`~unispec_torch.
        matching.anchoring.pair_anchors` ``relaxed=True``), run stages 3-4 on them and keep
        the map that keeps both the orientation and the mean curvature better; stages 3-4 run
        only when the relaxed anchor map is clearly less distorted (``relaxed_distortion_ratio``
        of the first), else they would repeat the first map at a cost. The strict
        search rejects every true anchor triple when limbs are twice as long (their
        distances differ by 0.1-0.3 ``d_max``), and a bijective induced map must send body
        samples onto the longer legs (docs/results.md, "Non-isometric pairs").

        ``relaxed``: the search already started by :meth:`_relaxed_in_background` (its
        ``relaxed_anchors`` time is then the wait for it, its CPU time the child's), or None
        to run it here."""
        cfg, quality = self.config, result.quality
        below = cfg.relaxed_anchors_below
        if (
            not _retry_enabled(cfg)
            or quality is None
            or not quality.orientation < below
            or not np.isfinite(quality.descriptor_agreement)
        ):
            return result
        timings = dict(result.timings)
        with stopwatch(timings, "relaxed_anchors"), single_blas_thread():
            anchors = relaxed.result() if relaxed is not None else _relaxed_search(pair, cfg)
        if relaxed is not None and relaxed.ran_in_child:
            timings["relaxed_anchors_cpu"] += relaxed.cpu_seconds  # the child's work
        head = (
            f"relaxed anchors (orientation {quality.orientation:.3f} < {below}): distortion "
            f"{anchors.distortion:.4f} against {pair.anchors.distortion:.4f}"
        )
        if not anchors.distortion < cfg.relaxed_distortion_ratio * pair.anchors.distortion:
            # the same kind of anchor map, no less distorted: stages 3-4 would repeat the first
            for total, part in (("total", "relaxed_anchors"), ("total_cpu", "relaxed_anchors_cpu")):
                result.timings[part] = timings[part]
                if total in result.timings:
                    result.timings[total] += timings[part]
            result.anchors.messages = [*result.anchors.messages, f"{head}; first map kept"]
            return result
        with stopwatch(timings, "relaxed_stages"):
            other = dataclasses.replace(pair, anchors=anchors, timings=timings)
            (assignment,) = correspond([other], cfg)
            refined = refine_and_reject(other, assignment, cfg)
        rival = MatchResult.from_stages(other, assignment, refined, cfg)
        better = (
            rival.quality.orientation > quality.orientation
            and rival.quality.descriptor_agreement > quality.descriptor_agreement
        )
        winner = rival if better else result
        keys = ("relaxed_anchors", "relaxed_anchors_cpu", "relaxed_stages", "relaxed_stages_cpu")
        _carry_totals(winner, rival, keys)
        message = (
            f"{head}; orientation {rival.quality.orientation:.3f}, curvature agreement "
            f"{rival.quality.descriptor_agreement:.3f} against {quality.orientation:.3f}, "
            f"{quality.descriptor_agreement:.3f}; {'relaxed' if better else 'first'} map kept"
        )
        # one history: the first search's messages (twins, second opinion), then the retry's
        kept = list(rival.anchors.messages) if better else []
        winner.anchors.messages = [*result.anchors.messages, *kept, message]
        return winner

    def match_batch(self, pairs) -> list[MatchResult]:
        """Match a list of ``(source, target)`` pairs, running the layers on one padded batch.

        The results equal those of :meth:`match` one pair at a time (padding never changes a
        result); the per-pair ``correspondence`` timing is the batch time divided by the
        batch size.
        """
        pairs = list(pairs)
        if not pairs:
            raise ConfigError("match_batch needs at least one (source, target) pair")
        cfg = self.config
        with torch_threads(cfg.num_threads):
            anchored = [self._anchored(s, t) for s, t in pairs]
            t0 = time.perf_counter()
            assignments = correspond(anchored, cfg)
            per_pair = (time.perf_counter() - t0) / len(pairs)
            results = []
            for pair, assignment in zip(anchored, assignments):
                pair.timings["correspondence"] = per_pair
                # CPU time of one pair is not separable inside a batch
                pair.clock = (pair.clock[0], None)
                with stopwatch(pair.timings, "refinement"):
                    refined = refine_and_reject(pair, assignment, cfg)
                result = MatchResult.from_stages(pair, assignment, refined, cfg)
                result = self._second_opinion(pair, result)
                results.append(_warn_if_doubtful(self._relaxed_retry(pair, result)))
            return results


def prefer_runner_up(ours, theirs, config: MatcherConfig) -> tuple[bool, bool]:
    """``(runner-up wins, curvature decisive)`` between the final maps of the anchor winner
    (``ours``) and the runner-up twin (``theirs``), two
    :class:`~unispec_torch.matching.quality.MatchQuality`.

    The runner-up must keep the mean curvature better, and either clearly (relative gap above
    ``doubt_twin_margin``: on people both refined twins often keep it equally well, FAUST_r
    005 -> 015: 0.911 against 0.911, and the runner-up was the turned-round map) or with an
    orientation agreement higher by ``second_opinion_orientation``: a turned-round body keeps
    its orientation (FAUST_r runner-ups within +0.05), a partly mirrored map does not (TOSCA_r
    cat3 -> cat7: 0.66 against 0.86, 23 -> 3 x100; docs/results.md).
    """
    a, b = ours.descriptor_agreement, theirs.descriptor_agreement
    decisive = abs(b - a) > config.doubt_twin_margin * max(a, b)
    oriented = theirs.orientation - ours.orientation > config.second_opinion_orientation
    return bool(b > a and (decisive or oriented)), bool(decisive)


def _retry_enabled(config: MatcherConfig) -> bool:
    """Whether the relaxed retry can run at all: a threshold, and orientation agreements to
    compare it with."""
    return config.relaxed_anchors_below is not None and config.use_orientation


def _relaxed_search(pair, config: MatcherConfig) -> AnchorResult:
    """The retry's anchor search (:func:`~unispec_torch.matching.anchoring.pair_anchors`
    ``relaxed=True``) on stage 2's pair."""
    return pair_anchors(pair.source, pair.target, config, pair.descriptor, relaxed=True)


def _carry_totals(winner: MatchResult, rival: MatchResult, keys) -> None:
    """A rival's extra stage timings and the totals (which include its work) onto the kept
    result, whichever of the two it is."""
    for key in (*keys, "total", "total_cpu"):
        if key in rival.timings:
            winner.timings[key] = rival.timings[key]


def _warn_if_doubtful(result: MatchResult) -> MatchResult:
    if result.doubtful:
        warnings.warn(
            f"{pair_label(result)}: the match is doubtful: {'; '.join(result.quality.reasons)}",
            DoubtfulMatchWarning,
            stacklevel=3,
        )
    return result
