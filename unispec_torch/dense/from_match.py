"""Matcher glue: the dense stage of the pipeline, from a ``MatchResult`` to a point map."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import torch

from unispec_torch._format import pair_label
from unispec_torch.dense._checks import (
    _check_size,
)
from unispec_torch.dense.bases import pair_bases
from unispec_torch.dense.correspondence import dense_correspondence
from unispec_torch.dense.reversed_regions import (
    Relandmarking,
    nearest_sample_rows,
    relandmark_reversed,
)
from unispec_torch.errors import ConfigError, DoubtfulMatchWarning


@dataclass
class DenseMatch:
    """The dense stage's output (:func:`dense_match`).

    Attributes:
        point_map: int64 ``[N_s]`` target vertex per source vertex.
        stray: how far ``point_map`` strays from the sample-level map, in target sample
            spacings (:func:`coarse_disagreement`, against the landmarks it was computed
            from, outside the cells of released matches; NaN when the result keeps no sample
            distances).
        reasons: why to doubt the map (:func:`dense_map_doubts`); empty when nothing is
            doubted.
        relandmarking: :class:`~unispec_torch.dense.reversed_regions.Relandmarking`, or None
            when the config's ``dense_reversed_below`` is None (or there is no config) or the
            result keeps no sample distances. The result is copied with
            :func:`dataclasses.replace` for the recomputation (a
            :class:`~unispec_torch.matching.MatchResult`, or another dataclass like it).
    """

    point_map: np.ndarray
    stray: float = math.nan
    reasons: list = field(default_factory=list)
    relandmarking: Relandmarking | None = None

    @property
    def relandmarked(self) -> int:
        """Samples whose matches were released for the kept map (0 when none were)."""
        done = self.relandmarking
        return done.num_released if done is not None and done.accepted else 0


def dense_from_match(
    result, *, dtype=torch.float32, device=None, eigenpairs: int | None = None, **options
) -> np.ndarray:
    """Dense map (int64 ``[N_s]``) from a :class:`~unispec_torch.matching.MatchResult`.

    Uses the result's eigenpairs (``source_operators`` / ``target_operators``), the target
    mesh's faces and the refined sparse matches (``matches``, ``-1`` ignored) as landmarks.
    ``dtype`` / ``device``: where the dense step runs (default float32, the matcher's
    device); ``eigenpairs``: the basis size of the dense step (ZoomOut up to that size unless
    ``final_size`` is given; default the config's ``dense_eigenpairs``, 200). When the
    matcher kept fewer, that many are computed once per shape and kept on its
    :class:`~unispec_torch.matching.stages.PreparedShape` (a benchmark reuses them across
    pairs). More eigenpairs keep more detail: 100 instead of the matcher's 50 took FAUST_r
    pairs from about 0.021 to 0.014 mean error / sqrt(area) (docs/results.md, "Benchmark
    collections"); on cat0 -> cat1, 200 instead of 100 went from 0.0156 to 0.0075 / diameter
    for about 2 x 10 CPU-s of eigensolves on 28K vertices. Other options are those of
    :func:`dense_correspondence`; ``bijective`` (ZoomOut's two-way point maps) may also be
    ``"auto"`` (the default where the result carries a config whose ``dense_bijective`` says
    so): when the two-way map strays from the sample-level map (:func:`coarse_from_match`) by
    more than ``dense_auto_above`` sample spacings (:func:`coarse_disagreement`), the one-way
    map is computed too and kept when the two-way map strays more than ``dense_auto_ratio``
    times as far; on a basis larger than the config's ``dense_fallback_eigenpairs`` (100) a
    straying two-way map sends that whole choice to the smaller basis (a neck twice as long:
    9.30 on 200 eigenpairs, 4.85 on 100, x100). A two-way map must cover the target evenly:
    when a part is twice as long on the target (a neck), it pulls the source's neighbourhood
    into it (docs/results.md, "Non-isometric pairs"). With
    ``dense_descriptors="learned"`` (the default) the learned per-vertex features of the
    config's ``weights`` (the prepared shapes' own with ``features="learned"``, else computed
    here once per shape) join the ZoomOut levels (``dense_descriptor_levels``) and the final
    search at the config's ``dense_descriptor_weight`` (``descriptors`` of
    :func:`dense_correspondence`). Where the
    map reverses the surface's orientation around some samples (a leg on the wrong side),
    their matches are released and the map computed again
    (:func:`~unispec_torch.dense.reversed_regions.relandmark_reversed`, the config's
    ``dense_reversed_*``). A map that strays far from the sample-level one
    (:func:`dense_map_doubts`) raises a :class:`~unispec_torch.errors.DoubtfulMatchWarning`
    (not checked when the result keeps no sample distances). :func:`dense_match` returns the
    same map with what was measured on the way.

    Example:
        >>> from unispec_torch.matching import ShapeMatcher
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> result = ShapeMatcher(num_samples=60).match(*synthetic_pair(0, resolution=1))
        >>> dense_from_match(result).shape == (result.source_mesh.num_vertices,)
        True
    """
    outcome = dense_match(result, dtype=dtype, device=device, eigenpairs=eigenpairs, **options)
    _warn_doubtful(result, outcome.reasons)  # here, so that it points at the caller's line
    return outcome.point_map


def dense_match(
    result,
    *,
    dtype=torch.float32,
    device=None,
    eigenpairs: int | None = None,
    warn: bool = False,
    **options,
) -> DenseMatch:
    """:func:`dense_from_match` with what it measured: a :class:`DenseMatch`.

    ``warn``: raise the :class:`~unispec_torch.errors.DoubtfulMatchWarning` of a doubtful
    map (as :func:`dense_from_match` does); by default the reasons are only returned.

    Example:
        >>> from unispec_torch.matching import ShapeMatcher
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> result = ShapeMatcher(num_samples=60).match(*synthetic_pair(0, resolution=1))
        >>> outcome = dense_match(result)
        >>> outcome.stray < 1.0 and outcome.reasons == [] and outcome.relandmarked == 0
        True
    """
    def compute(of):
        return _dense_map(of, dtype=dtype, device=device, eigenpairs=eigenpairs, **options)

    point_map = compute(result)
    config = getattr(result, "config", None)
    below = getattr(config, "dense_reversed_below", None)
    relandmarking, landmarks, compared = None, result, None
    distances = [getattr(getattr(result, side, None), "sample_distances", None)
                 for side in ("source", "target")]
    if below is not None and all(rows is not None for rows in distances):
        screen = _reversed_region_screen(result, config, eigenpairs, options, dtype, device)
        relandmarking = relandmark_reversed(
            result,
            point_map,
            compute,
            below=below,
            radius=config.dense_reversed_radius,
            moved=config.dense_reversed_moved,
            share=config.dense_reversed_share,
            screen=screen,
        )
        point_map = relandmarking.point_map
        if relandmarking.accepted:  # the released matches no longer count as landmarks
            landmarks = dataclasses.replace(result, matches=relandmarking.matches)
            cells = nearest_sample_rows(result.source, np.arange(result.source_mesh.num_vertices))
            compared = ~relandmarking.released[cells]
    outcome = DenseMatch(point_map, relandmarking=relandmarking)
    with contextlib.suppress(ConfigError):  # the result keeps no sample distances: no check
        outcome.stray, outcome.reasons = dense_map_doubts(landmarks, point_map, compared)
    if warn:
        _warn_doubtful(result, outcome.reasons)
    return outcome


def _warn_doubtful(result, reasons: list[str]) -> None:
    """The :class:`~unispec_torch.errors.DoubtfulMatchWarning` of a doubtful dense map, pointed
    at the line that called this module's public function."""
    if reasons:
        warnings.warn(f"{pair_label(result)}: {'; '.join(reasons)}", DoubtfulMatchWarning,
                      stacklevel=3)


def _reversed_region_screen(result, config, eigenpairs, options, dtype, device):
    """The cheap recomputation of :func:`relandmark_reversed` (``screen``), or None.

    It runs on ``dense_reversed_screen_eigenpairs`` and ``dense_reversed_screen_subset`` (no
    more vertices than the caller's ``num_subset``), and only when that basis is smaller
    than the one the full map uses (its ``eigenpairs`` or the config's ``dense_eigenpairs``,
    else the result's own basis; ``final_size`` when smaller; both clipped to the meshes).
    """
    size = getattr(config, "dense_reversed_screen_eigenpairs", None)
    if size is None:
        return None
    basis = (eigenpairs or getattr(config, "dense_eigenpairs", None)
             or len(result.source_operators.evals))
    full = min(options.get("final_size") or basis, basis)
    most = min(result.source_mesh.num_vertices, result.target_mesh.num_vertices) - 1
    if min(size, most) >= min(full, most):
        return None  # no cheaper than the full map: no screen
    subset = getattr(config, "dense_reversed_screen_subset", 1000)
    if options.get("num_subset") is not None:
        subset = min(subset, options["num_subset"])
    screened = {**options, "eigenpairs": size, "final_size": size, "num_subset": subset}

    def screen(of):
        return _dense_map(of, dtype=dtype, device=device, **screened)

    return screen


def _dense_map(
    result, *, dtype=torch.float32, device=None, eigenpairs: int | None = None, **options
) -> np.ndarray:
    """:func:`dense_from_match` without the final check (its ``"auto"`` choice recurses here)."""
    config = getattr(result, "config", None)
    bijective = options.pop("bijective", getattr(config, "dense_bijective", True))
    if bijective == "auto":
        two_way = _dense_map(
            result, dtype=dtype, device=device, eigenpairs=eigenpairs, bijective=True, **options
        )
        strayed = coarse_disagreement(result, two_way)
        if strayed <= getattr(config, "dense_auto_above", 0.8):
            return two_way  # close to the sample-level map: no second ZoomOut
        fallback = getattr(config, "dense_fallback_eigenpairs", None)
        size = options.get("final_size") or eigenpairs or getattr(config, "dense_eigenpairs", None)
        if fallback is not None and size is not None:
            most = min(result.source_mesh.num_vertices, result.target_mesh.num_vertices) - 1
            if min(size, most) > min(fallback, most):
                # the finer basis does not fit this pair (parts of other proportions): choose
                # on the basis where the choice was measured (docs/results.md, "Dense step on
                # 200 eigenpairs"); final_size too, or the recursion would keep the finer one
                return _dense_map(
                    result, dtype=dtype, device=device, eigenpairs=fallback, bijective="auto",
                    **{**options, "final_size": fallback},
                )
        one_way = _dense_map(
            result, dtype=dtype, device=device, eigenpairs=eigenpairs, bijective=False, **options
        )
        ratio = getattr(config, "dense_auto_ratio", 1.1)
        return one_way if strayed > ratio * coarse_disagreement(result, one_way) else two_way
    if isinstance(bijective, np.bool_):
        bijective = bool(bijective)
    if not isinstance(bijective, bool):
        raise ConfigError(f"bijective must be True, False or 'auto', got {bijective!r}")
    options["bijective"] = bijective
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
    if eigenpairs is None:
        eigenpairs = getattr(config, "dense_eigenpairs", None)
    if eigenpairs is not None:
        eigenpairs = _check_size(eigenpairs, "eigenpairs")
        ops = [
            _operators_of_size(
                op, getattr(result, side, None), getattr(result, f"{side}_mesh"), eigenpairs
            )
            for op, side in zip(ops, ("source", "target"))
        ]
        options.setdefault("final_size", eigenpairs)
    if device is None:
        device = getattr(config, "device", None) or "cpu"
    if "descriptors" not in options:  # learned features join the searches
        weight = getattr(config, "dense_descriptor_weight", None)
        if getattr(config, "dense_descriptors", None) == "learned" and weight is not None:
            options["descriptors"] = tuple(
                torch.as_tensor(_vertex_features(result, side, op))
                for side, op in zip(("source", "target"), ops)
            )
            options.setdefault("descriptor_weight", weight)
            options.setdefault("descriptor_levels",
                               getattr(config, "dense_descriptor_levels", False))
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


def coarse_from_match(result) -> np.ndarray:
    """The sample-level map as a vertex map: int64 ``[N_s]``, no spectral step.

    Every source vertex takes the refined match of its geodesically nearest *matched* source
    sample (``argmin_s d(s, v)`` over the result's ``sample_distances``): a piecewise-constant
    map on the samples' Voronoi cells. It is what the dense step must not make worse (the
    benchmark scores both, and :func:`dense_from_match` callers can compare), and the
    fallback where the spectral map fails.

    Raises:
        ConfigError: the result keeps no source distances, or no sample is matched.

    Example:
        >>> from unispec_torch.matching import ShapeMatcher
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> result = ShapeMatcher(num_samples=60).match(*synthetic_pair(0, resolution=1))
        >>> coarse_from_match(result).shape == (result.source_mesh.num_vertices,)
        True
    """
    distances = getattr(getattr(result, "source", None), "sample_distances", None)
    if distances is None:
        raise ConfigError("the match result keeps no source sample distances (result.source)")
    matches = np.asarray(result.matches, dtype=np.int64)
    matched = np.nonzero(matches >= 0)[0]
    if len(matched) == 0:
        raise ConfigError("no source sample is matched: there is no coarse map")
    nearest = matched[np.argmin(np.asarray(distances)[matched], axis=0)]
    return matches[nearest]


def coarse_disagreement(result, point_map, where=None) -> float:
    """How far a vertex map strays from the sample-level map, in target sample spacings.

    ``mean_v d_T(point_map[v], c(v)) / (spacing_T d_max_T)`` with ``c`` the
    :func:`coarse_from_match` image, taken at its nearest target sample (the target's
    ``sample_distances`` rows: no new geodesic solve). A good dense map stays within about
    one spacing of the coarse one (FAUST_r: 0.6-0.7).

    Args:
        result: a :class:`~unispec_torch.matching.MatchResult` (with ``source`` and
            ``target`` prepared shapes). point_map: int ``[N_s]`` target vertex per source
            vertex. where: optional bool ``[N_s]``: the vertices to average over (default
            all; the dense stage leaves out the cells of released matches, where there is no
            sample-level map to compare with).

    Returns:
        python float (>= 0).
    """
    target = getattr(result, "target", None)
    if target is None or getattr(target, "sample_distances", None) is None:
        raise ConfigError("the match result keeps no target sample distances (result.target)")
    point_map = np.asarray(point_map, dtype=np.int64)
    coarse = coarse_from_match(result)
    if point_map.shape != coarse.shape or (point_map < 0).any():
        raise ConfigError(
            f"point_map must hold a target vertex for each of the {len(coarse)} source "
            f"vertices, got shape {point_map.shape}"
            + (" with -1 entries" if point_map.shape == coarse.shape else "")
        )
    distances = np.asarray(target.sample_distances)[nearest_sample_rows(target, coarse), point_map]
    if where is not None:
        distances = distances[np.asarray(where, dtype=bool)]
    return float(distances.mean() / (target.spacing * target.d_max))


def dense_map_doubts(result, point_map, where=None) -> tuple[float, list[str]]:
    """Why to doubt a dense map, without ground truth: ``(stray, reasons)``.

    ``stray`` is :func:`coarse_disagreement` (target sample spacings between the dense map
    and the sample-level map); a reason is given when it exceeds the config's
    ``doubt_dense_stray`` (None = never). The dense map is fitted to the samples' matches, so
    a good one stays within about one spacing of them (FAUST_r 0.61-0.68); where it strays
    farther it has moved whole regions, which the samples did not ask for (docs/results.md,
    "Non-isometric pairs"). :func:`coarse_from_match` is the map to compare with.

    Args:
        result: a :class:`~unispec_torch.matching.MatchResult`; point_map: int ``[N_s]``;
        where: optional bool ``[N_s]`` (:func:`coarse_disagreement`).

    Returns:
        ``(stray: float, reasons: list[str])``; ``reasons`` empty when nothing is doubted.

    Raises:
        ConfigError: the result keeps no sample distances or matches (as
        :func:`coarse_disagreement`), or ``point_map`` has the wrong shape.

    Example:
        >>> from unispec_torch.matching import ShapeMatcher
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> result = ShapeMatcher(num_samples=60).match(*synthetic_pair(0, resolution=1))
        >>> stray, reasons = dense_map_doubts(result, dense_from_match(result))
        >>> stray < 1.0 and reasons == []
        True
    """
    stray = coarse_disagreement(result, point_map, where)
    threshold = getattr(getattr(result, "config", None), "doubt_dense_stray", None)
    reasons = []
    if threshold is not None and stray > threshold:
        reasons.append(
            f"the dense map strays {stray:.2f} target sample spacings from the sample-level "
            f"map (above {threshold:g}): compare it with coarse_from_match(result)"
        )
    return stray, reasons


def _vertex_features(result, side: str, operators=None) -> np.ndarray:
    """float32 ``[N, C]`` learned features of the result's ``side`` mesh for the result's
    ``config.weights``: the prepared shape's when they came from those weights
    (``features="learned"`` or ``prepare_dense`` computed them in stage 1), else computed once
    and kept on the prepared shape (or, when it has other ones or there is none, on the
    result) for the next call; ``operators`` (the dense step's basis) spare the network its
    own eigensolve when they hold enough eigenpairs."""
    from unispec_torch.matching.prepare import _learned_features

    weights = getattr(result.config, "weights", None)
    shape = getattr(result, side, None)
    kept = getattr(shape, "vertex_features", None)
    if kept is not None and getattr(shape, "features_weights", weights) == weights:
        return kept
    cache = getattr(result, "_dense_features", None)
    if cache is None:
        cache = {}
        with contextlib.suppress(AttributeError):  # a result that takes no new attribute
            result._dense_features = cache
    if (side, weights) not in cache:
        features = _learned_features(getattr(result, f"{side}_mesh"), result.config, operators)
        if shape is not None and kept is None:
            shape.vertex_features, shape.features_weights = features, weights
            return features
        cache[(side, weights)] = features
    return cache[(side, weights)]


def _operators_of_size(operators, shape, mesh, k: int):
    """``operators`` when they hold ``k`` eigenpairs (or the mesh has no more), else ``k``
    eigenpairs computed once and kept on the prepared ``shape`` (when given)."""
    from unispec_torch.mesh import compute_operators

    k = min(k, len(operators.mass) - 1)
    if len(operators.evals) >= k:
        return operators
    kept = getattr(shape, "dense_operators", None)
    if kept is not None and len(kept.evals) >= k:
        return kept
    computed = compute_operators(mesh, k=k)
    if shape is not None:
        shape.dense_operators = computed
    return computed
