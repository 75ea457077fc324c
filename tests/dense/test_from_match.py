"""Tests of :mod:`unispec_torch.dense.from_match` (the dense stage of the pipeline)."""

from __future__ import annotations

import numpy as np
import pytest

from unispec_torch.dense import (
    dense_geodesic_errors,
)
from unispec_torch.errors import ConfigError
from unispec_torch.mesh import GeodesicSolver
from unispec_torch.mesh.synthetic import synthetic_pair


def test_dense_from_match_on_the_synthetic_pair():
    """The matcher's result in, a dense map out, close to the true (identity) map."""
    from unispec_torch.dense import dense_from_match
    from unispec_torch.matching import ShapeMatcher

    source, target = synthetic_pair(0, resolution=1)
    result = ShapeMatcher(num_samples=60).match(source, target)
    dense = dense_from_match(result, final_size=40)
    assert dense.dtype == np.int64 and dense.shape == (source.num_vertices,)
    solver = GeodesicSolver(result.target_mesh, method="dijkstra")
    diameter = solver.distances([0]).max() * 1.0
    errors = dense_geodesic_errors(solver, dense, np.arange(source.num_vertices), diameter)
    assert errors["errors"].mean() < 0.03
    # its own eigenpairs: ZoomOut up to that size
    finer = dense_from_match(result, eigenpairs=60)
    errors = dense_geodesic_errors(solver, finer, np.arange(source.num_vertices), diameter)
    assert errors["errors"].mean() < 0.03
    with pytest.raises(ConfigError, match="eigenpairs"):
        dense_from_match(result, eigenpairs=0)
    with pytest.raises(ConfigError, match="unknown option|unexpected|search"):
        dense_from_match(result, search="nope")


def test_auto_bijective_keeps_the_map_closer_to_the_sample_level_map():
    import dataclasses

    from unispec_torch.dense import coarse_disagreement, coarse_from_match, dense_from_match
    from unispec_torch.matching import ShapeMatcher

    source, target = synthetic_pair(0, resolution=1)
    result = ShapeMatcher(num_samples=60).match(source, target)
    assert result.config.dense_bijective == "auto"
    # the coarse map against itself: only the nearest-sample rounding of its images
    assert coarse_disagreement(result, coarse_from_match(result)) < 1.0
    two_way = dense_from_match(result, bijective=True, final_size=40)
    one_way = dense_from_match(result, bijective=False, final_size=40)
    auto = dense_from_match(result, final_size=40)
    strayed = coarse_disagreement(result, two_way)
    strays = strayed > 0.8 and strayed > 1.1 * coarse_disagreement(result, one_way)
    np.testing.assert_array_equal(auto, one_way if strays else two_way)
    result.config = dataclasses.replace(result.config, dense_auto_ratio=100.0)
    np.testing.assert_array_equal(dense_from_match(result, final_size=40), two_way)
    with pytest.raises(ConfigError, match="bijective"):
        dense_from_match(result, bijective="sometimes")
    with pytest.raises(ConfigError, match="point_map"):
        coarse_disagreement(result, np.full(source.num_vertices, -1))


def test_auto_bijective_takes_the_one_way_map_when_the_two_way_map_strays(monkeypatch):
    import unispec_torch.dense.from_match as from_match
    from unispec_torch.matching import ShapeMatcher

    source, target = synthetic_pair(0, resolution=1)
    # no relandmarking: its second dense map would call the check again
    result = ShapeMatcher(num_samples=60, dense_reversed_below=None).match(source, target)
    one_way = from_match.dense_from_match(result, bijective=False, final_size=40)
    calls = []

    def strays(result, point_map, where=None):  # the two-way map (asked first) strays far
        calls.append(point_map)
        return 10.0 if len(calls) == 1 else 1.0

    monkeypatch.setattr(from_match, "coarse_disagreement", strays)
    chosen = from_match.dense_from_match(result, final_size=40)
    np.testing.assert_array_equal(chosen, one_way)
    assert len(calls) == 3  # the two-way map, the one-way map, the final doubt check
    np.testing.assert_array_equal(calls[-1], chosen)  # the check sees the returned map


def test_a_straying_map_on_the_finer_basis_is_chosen_on_the_fallback_basis(monkeypatch):
    import dataclasses

    import unispec_torch.dense.from_match as from_match
    from unispec_torch.matching import ShapeMatcher

    source, target = synthetic_pair(0, resolution=1)
    result = ShapeMatcher(
        num_samples=60, dense_eigenpairs=60, dense_fallback_eigenpairs=30, dense_reversed_below=None
    ).match(source, target)
    coarser = from_match.dense_from_match(result, eigenpairs=30, bijective=True)
    one_way = from_match.dense_from_match(result, bijective=False)
    calls = []

    def strays_once(result, point_map, where=None):  # the 60-eigenpair two-way map strays
        calls.append(point_map)
        return 10.0 if len(calls) == 1 else 0.0

    monkeypatch.setattr(from_match, "coarse_disagreement", strays_once)
    chosen = from_match.dense_from_match(result)
    np.testing.assert_array_equal(chosen, coarser)
    assert len(calls) == 3  # the two-way maps on 60, then on 30 eigenpairs; the doubt check
    np.testing.assert_array_equal(calls[-1], chosen)
    calls.clear()  # without a fallback: the one-way map on the same basis
    result.config = dataclasses.replace(result.config, dense_fallback_eigenpairs=None)
    np.testing.assert_array_equal(from_match.dense_from_match(result), one_way)
    with pytest.raises(ConfigError, match="dense_fallback_eigenpairs"):
        ShapeMatcher(dense_fallback_eigenpairs=0)


def test_the_fallback_also_lowers_an_explicit_final_size(monkeypatch):
    import unispec_torch.dense.from_match as from_match
    from unispec_torch.matching import ShapeMatcher

    source, target = synthetic_pair(0, resolution=1)
    result = ShapeMatcher(
        num_samples=60, dense_eigenpairs=60, dense_fallback_eigenpairs=30, dense_reversed_below=None
    ).match(source, target)
    coarser = from_match.dense_from_match(result, eigenpairs=30, bijective=True)
    calls = []

    def strays_once(result, point_map, where=None):
        calls.append(point_map)
        return 10.0 if len(calls) == 1 else 0.0

    monkeypatch.setattr(from_match, "coarse_disagreement", strays_once)
    # final_size 50 > the fallback: one step down to 30 eigenpairs, not a recursion on 50
    chosen = from_match.dense_from_match(result, final_size=50)
    np.testing.assert_array_equal(chosen, coarser)
    assert len(calls) == 3  # 50 and 30 eigenpairs, then the doubt check
    np.testing.assert_array_equal(calls[-1], chosen)


def test_dense_map_doubts_names_a_straying_map():
    import dataclasses
    import warnings

    from unispec_torch.dense import (
        coarse_disagreement,
        coarse_from_match,
        dense_from_match,
        dense_map_doubts,
    )
    from unispec_torch.errors import DoubtfulMatchWarning
    from unispec_torch.matching import ShapeMatcher

    source, target = synthetic_pair(0, resolution=1)
    result = ShapeMatcher(num_samples=60).match(source, target)
    dense = dense_from_match(result, final_size=40)
    stray, reasons = dense_map_doubts(result, dense)
    assert stray == coarse_disagreement(result, dense) and reasons == []
    # a map sent backwards along the vertex order strays far: named, with its figure
    wrong = coarse_from_match(result)[::-1].copy()
    stray, reasons = dense_map_doubts(result, wrong)
    assert stray > result.config.doubt_dense_stray and f"{stray:.2f}" in reasons[0]
    result.config = dataclasses.replace(result.config, doubt_dense_stray=None)
    assert dense_map_doubts(result, wrong)[1] == []
    result.config = dataclasses.replace(result.config, doubt_dense_stray=1e-3)
    with pytest.warns(DoubtfulMatchWarning, match="sample-level map"):
        np.testing.assert_array_equal(dense_from_match(result, final_size=40), dense)
    # no sample distances kept: a two-way map comes back unchecked (the "auto" choice needs
    # them), and the doubts say why they cannot be computed
    result.source = dataclasses.replace(result.source, sample_distances=None)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DoubtfulMatchWarning)
        unchecked = dense_from_match(result, final_size=40, bijective=True)
    assert unchecked.shape == dense.shape
    with pytest.raises(ConfigError, match="sample distances"):
        dense_map_doubts(result, dense)


def test_the_doubt_warning_points_at_the_callers_line():
    import dataclasses
    import warnings

    from unispec_torch.dense import dense_from_match, dense_match
    from unispec_torch.errors import DoubtfulMatchWarning
    from unispec_torch.matching import ShapeMatcher

    result = ShapeMatcher(num_samples=60).match(*synthetic_pair(0, resolution=1))
    result = dataclasses.replace(
        result, config=dataclasses.replace(result.config, doubt_dense_stray=1e-6)
    )
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        dense_from_match(result)
        dense_match(result, warn=True)
        dense_match(result)  # reasons returned, no warning
    doubts = [w for w in seen if issubclass(w.category, DoubtfulMatchWarning)]
    assert len(doubts) == 2 and all(w.filename == __file__ for w in doubts)
    assert doubts[1].lineno == doubts[0].lineno + 1
