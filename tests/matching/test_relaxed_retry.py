"""The matcher's non-isometric retry (``relaxed_anchors_below``) and the coarse map it is
judged against, on the procedural animal against a relative with twice as long legs."""

from __future__ import annotations

import numpy as np
import pytest

from unispec_torch.dense import coarse_from_match
from unispec_torch.errors import ConfigError
from unispec_torch.matching import MatcherConfig, ShapeMatcher
from unispec_torch.mesh import GeodesicSolver
from unispec_torch.mesh.synthetic import articulated_shape, random_pose


@pytest.fixture(scope="module")
def long_legged_pair():
    """Same vertex order (identity ground truth); legs 2x as long and 1.5x as thick."""
    source = articulated_shape(random_pose(np.random.default_rng([0, 7]), 0.6), resolution=2)
    target = articulated_shape(
        random_pose(np.random.default_rng([5, 7]), 0.6),
        resolution=2,
        proportions={"leg_length": 2.0, "leg_width": 1.5},
    )
    return source, target


def _coarse_error(result, target) -> float:
    points = np.arange(0, target.num_vertices, 9)
    mapped = coarse_from_match(result)[points]
    distances = GeodesicSolver(target).distances(points)[np.arange(len(points)), mapped]
    return float(distances.mean() / np.sqrt(target.area))


@pytest.mark.slow
def test_retry_replaces_a_failed_map_when_it_is_better(long_legged_pair):
    source, target = long_legged_pair
    strict = ShapeMatcher(relaxed_anchors_below=None).match(source, target)
    retried = ShapeMatcher(relaxed_anchors_below=1.0).match(source, target)  # always retry
    assert not any("relaxed anchors" in m for m in strict.anchors.messages)
    message = retried.anchors.messages[-1]
    assert message.startswith("relaxed anchors") and "relaxed_anchors" in retried.timings
    # the strict search fails on these proportions (a turned-round map: its true extremity
    # triples disagree by up to 0.3 d_max, their HKS rank 35-74th); the relaxed one does not
    assert _coarse_error(strict, target) > 0.3
    assert "relaxed map kept" in message
    # the rule: better on both ground-truth-free signals
    assert retried.quality.orientation > strict.quality.orientation
    assert retried.quality.descriptor_agreement > strict.quality.descriptor_agreement
    assert _coarse_error(retried, target) < 0.1


def test_retry_mechanics_on_a_near_isometric_pair():
    """A good pair: no retry by default (the same matches as with it switched off); forced,
    the retry is timed, reported, counted in the totals, and the batch path agrees."""
    from unispec_torch.mesh.synthetic import synthetic_pair

    source, target = synthetic_pair(0, resolution=1)
    options = {"num_samples": 60, "num_eigenpairs": 30}
    default = ShapeMatcher(**options).match(source, target)
    off = ShapeMatcher(relaxed_anchors_below=None, **options).match(source, target)
    assert default.quality.orientation >= 0.8  # not retried
    np.testing.assert_array_equal(default.matches, off.matches)
    assert "relaxed_anchors" not in default.timings
    forced = ShapeMatcher(relaxed_anchors_below=1.0, **options)
    retried = forced.match(source, target)
    assert retried.anchors.messages[-1].startswith("relaxed anchors")
    assert retried.anchors.messages[: len(off.anchors.messages)] == off.anchors.messages
    assert 0 < retried.timings["relaxed_anchors"] <= retried.timings["total"]
    if "first map kept" in retried.anchors.messages[-1]:
        np.testing.assert_array_equal(retried.matches, off.matches)
    (batched,) = forced.match_batch([(source, target)])
    np.testing.assert_array_equal(batched.matches, retried.matches)
    # the paper preset keeps the paper's pipeline: no retry
    assert ShapeMatcher("paper").config.relaxed_anchors_below is None


def test_the_relaxed_search_started_in_a_forked_process_gives_the_same_result():
    """``speculate_relaxed``: the search runs beside stages 3-4 and is taken when the retry
    is due (forced here), cancelled when it is not; the matches are the same either way."""
    from unispec_torch.mesh.synthetic import synthetic_pair

    source, target = synthetic_pair(0, resolution=1)
    options = {"num_samples": 60, "num_eigenpairs": 30}
    for below in (1.0, None, 0.8):  # always due, never started, not due on this pair
        serial = ShapeMatcher(relaxed_anchors_below=below, **options).match(source, target)
        forked = ShapeMatcher(relaxed_anchors_below=below, speculate_relaxed=True,
                              **options).match(source, target)
        np.testing.assert_array_equal(forked.matches, serial.matches)
        np.testing.assert_array_equal(forked.anchor_vertices, serial.anchor_vertices)
        assert forked.anchors.messages == serial.anchors.messages
        assert ("relaxed_anchors" in forked.timings) == (below == 1.0)


def test_coarse_map_is_the_match_of_the_nearest_matched_sample():
    from unispec_torch.mesh.synthetic import synthetic_pair

    source, target = synthetic_pair(0, resolution=1)
    result = ShapeMatcher(num_samples=60, num_eigenpairs=30).match(source, target)
    coarse = coarse_from_match(result)
    assert coarse.dtype == np.int64 and coarse.shape == (source.num_vertices,)
    matched = result.matches >= 0
    np.testing.assert_array_equal(coarse[result.source_samples[matched]], result.matches[matched])
    assert set(np.unique(coarse)) <= set(result.matches[matched].tolist())


@pytest.mark.parametrize(
    "field, value",
    [
        ("relaxed_anchors_below", 1.5),
        ("relaxed_anchor_tolerance", 0.0),
        ("relaxed_max_triples", 0),
        ("relaxed_anchors_below", True),
    ],
)
def test_relaxed_constants_are_validated(field, value):
    with pytest.raises(ConfigError, match=field):
        MatcherConfig(**{field: value})


@pytest.mark.slow
def test_the_speculated_search_gives_the_same_map_on_a_real_pair(shared_data):
    """TOSCA_r cat0 -> cat4 with the retry forced: the search run in a forked child while
    stages 3-4 run gives the serial run's anchors, matches and messages."""
    root = shared_data / "tosca_r"
    serial = ShapeMatcher(relaxed_anchors_below=1.0).match(root / "cat0.off", root / "cat4.off")
    forked = ShapeMatcher(relaxed_anchors_below=1.0, speculate_relaxed=True).match(
        serial.source, serial.target
    )
    assert serial.anchors.messages[-1].startswith("relaxed anchors")
    np.testing.assert_array_equal(forked.matches, serial.matches)
    np.testing.assert_array_equal(forked.anchor_vertices, serial.anchor_vertices)
    assert forked.anchors.messages == serial.anchors.messages
    assert forked.timings["relaxed_anchors_cpu"] > 0  # the child's CPU time is counted
