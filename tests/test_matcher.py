"""Tests of unispec_torch.matcher: presets, inputs, accuracy on a shuffled pair, batch path."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from unispec_torch.errors import ConfigError, SamplingError, TensorError
from unispec_torch.matcher import (
    PRESETS,
    MatcherConfig,
    ShapeMatcher,
    drop_disagreements,
    refine_matches,
    reject_outliers,
)
from unispec_torch.mesh.synthetic import symmetry_map, synthetic_pair
from unispec_torch.pairs import evaluate_match, shuffle_vertices

N_SAMPLES = 80


@pytest.fixture(scope="module")
def shuffled_pair():
    source, target = synthetic_pair(0)
    shuffled, new_index = shuffle_vertices(target, seed=5)
    sym = symmetry_map()
    # mirror on the shuffled target: new j -> old perm[j] -> mirror -> new
    old = np.empty_like(new_index)
    old[new_index] = np.arange(len(new_index))
    return source, shuffled, new_index, new_index[sym[old]]


@pytest.fixture(scope="module")
def matcher():
    return ShapeMatcher(num_samples=N_SAMPLES, num_eigenpairs=40)


@pytest.fixture(scope="module")
def result(matcher, shuffled_pair):
    source, target, _, _ = shuffled_pair
    return matcher.match(source, target)


def test_presets_and_config_validation():
    paper = ShapeMatcher("paper").config
    assert (paper.spatial_weight, paper.sigma, paper.signature_weight) == (0.005, 0.005, 1.0)
    assert ShapeMatcher().config == MatcherConfig(**PRESETS["default"])
    assert ShapeMatcher(dim=7).config.dim == 7
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper.dim = 3
    with pytest.raises(ConfigError, match="unknown preset"):
        ShapeMatcher("fast")
    with pytest.raises(ConfigError, match="unknown matcher option"):
        ShapeMatcher(num_sample=10)
    with pytest.raises(ConfigError, match="assignment"):
        ShapeMatcher(assignment="greedy")
    with pytest.raises(ConfigError, match="spatial_weight"):
        ShapeMatcher(spatial_weight=-1.0)
    with pytest.raises(ConfigError, match="assignment_orientation_weight"):
        ShapeMatcher(assignment_orientation_weight=float("nan"))
    with pytest.raises(ConfigError, match="family_curvature_scale"):
        ShapeMatcher(family_curvature_scale=0.0)
    assert ShapeMatcher(family_curvature_scale=None).config.family_curvature_scale is None
    for bad in (
        dict(spectral_size=0),
        dict(spectral_subset=2.5),
        dict(pre_refine_passes=-1),
        dict(family_queries=0),
    ):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            ShapeMatcher(**bad)
    with pytest.raises(ConfigError, match="consensus_tolerance"):
        ShapeMatcher(consensus_tolerance=0.0)
    assert ShapeMatcher(consensus_tolerance=None).config.consensus_tolerance is None
    assert not ShapeMatcher("paper").config.refine  # no refinement, no spectral consensus


def test_result_shapes(result):
    n = N_SAMPLES
    assert result.source_samples.shape == (n,) and result.source_samples.dtype == np.int64
    assert result.target_samples.shape == (n,)
    assert result.soft.shape == (n, n) and result.soft.dtype == np.float32
    assert result.hard.shape == (n,) and result.matches.shape == (n,)
    assert len(np.unique(result.hard[result.hard >= 0])) == np.sum(result.hard >= 0)
    assert np.all(result.matches < result.target_mesh.num_vertices)
    assert result.matched_fraction >= 0.9
    assert result.anchors.num_anchors >= 3
    assert result.anchor_vertices.shape == (result.anchors.num_anchors, 2)
    for stage in ("load", "operators", "sampling", "anchors", "correspondence", "refinement"):
        assert result.timings[stage] >= 0
    assert "anchors kept" in result.summary()
    assert all(message in result.summary() for message in result.anchors.messages)


def test_accuracy_on_a_shuffled_target(result, shuffled_pair):
    """Nothing may rely on the shared vertex order: the target is shuffled."""
    _, _, new_index, sym = shuffled_pair
    summary = evaluate_match(result, new_index, sym)
    assert summary["matched_fraction"] >= 0.9
    assert summary["D_avg"] < 0.04, summary
    assert summary["D_max"] < 0.25, summary
    assert summary["flip_rate"] < 0.1, summary


def test_accepts_tensors_and_trimesh(matcher, shuffled_pair, result):
    import trimesh

    source, target, _, _ = shuffled_pair
    as_tensors = (torch.as_tensor(source.vertices), torch.as_tensor(source.faces))
    as_trimesh = trimesh.Trimesh(target.vertices, target.faces, process=False)
    again = matcher.match(as_tensors, as_trimesh)
    np.testing.assert_array_equal(again.matches, result.matches)


def test_too_few_vertices_is_a_clear_error(shuffled_pair):
    source, target, _, _ = shuffled_pair
    with pytest.raises(SamplingError, match="fewer than num_samples"):
        ShapeMatcher(num_samples=source.num_vertices + 1).match(source, target)


def test_batch_equals_one_by_one(matcher, shuffled_pair, result):
    source, target, _, _ = shuffled_pair
    s2, t2 = synthetic_pair(1, resolution=1)
    small = ShapeMatcher(num_samples=N_SAMPLES, num_eigenpairs=40)
    ps, pt = matcher.prepare(source), matcher.prepare(target)
    # different sample counts in one batch force padding
    ps2, pt2 = small.prepare(s2), ShapeMatcher(num_samples=60, num_eigenpairs=40).prepare(t2)
    batch = matcher.match_batch([(ps, pt), (ps2, pt2)])
    single = [matcher.match(ps, pt), matcher.match(ps2, pt2)]
    for b, s in zip(batch, single):
        np.testing.assert_array_equal(b.hard, s.hard)
        np.testing.assert_array_equal(b.matches, s.matches)
        # batched LAPACK calls round differently; Sinkhorn tolerance is 1e-6 relative
        np.testing.assert_allclose(b.soft, s.soft, atol=5e-4)
    assert batch[1].soft.shape == (N_SAMPLES, 60)
    np.testing.assert_array_equal(batch[0].matches, result.matches)


def test_threads_are_restored(shuffled_pair):
    before = torch.get_num_threads()
    source, target, _, _ = shuffled_pair
    ShapeMatcher(num_samples=30, num_eigenpairs=20, num_threads=1, refine=False).match(
        source, target
    )
    assert torch.get_num_threads() == before


def _line_fields():
    """101 points on [0, 1] as one shape (target = source), 11 samples 0.1 apart:
    ``(samples [11], distance fields [11, 101])`` (exact geodesics)."""
    x = np.linspace(0, 1, 101)
    samples = np.arange(0, 101, 10)
    return samples, np.abs(x[samples][:, None] - x[None])


def test_refinement_and_outliers_on_exact_distances():
    """Points on a line: refinement moves matches onto the true vertex, outliers get fixed."""
    samples, dist = _line_fields()
    # each source sample i matched to target sample i; refinement should keep the vertex
    sample_map = np.arange(len(samples))
    matches, cost, back = refine_matches(
        dist, dist, sample_map, samples, radius_s=0.2, radius_t=0.2, scale=10.0, passes=2
    )
    np.testing.assert_array_equal(matches, samples)
    np.testing.assert_array_equal(back, samples)
    # a wrong match far away: flagged, re-assigned to the right vertex
    wrong = matches.copy()
    wrong[3] = 95
    cost = np.full(len(samples), 1e-3)
    cost[3] = 0.5
    fixed, _, flagged, reassigned, dropped = reject_outliers(
        dist, dist, wrong, cost, back, factor=3.0, scale=10.0, min_matched_fraction=0.9
    )
    assert (flagged, reassigned, dropped) == (1, 1, 0)
    assert fixed[3] == samples[3]


def test_refinement_windows_follow_the_matches():
    """A swapped pair 0.2 apart with windows of radius 0.15: pinned windows cannot reach the
    true vertices, windows that follow the matches get there in a few passes."""
    samples, dist = _line_fields()
    sample_map = np.arange(len(samples))
    sample_map[[5, 7]] = [7, 5]
    kwargs = dict(radius_s=0.15, radius_t=0.15, scale=10.0, source_samples=samples)
    pinned, _, _ = refine_matches(dist, dist, sample_map, samples, passes=4, **kwargs)
    assert pinned[5] != 50 and pinned[7] != 70
    assert abs(pinned[5] - 50) <= 15 and abs(pinned[7] - 70) <= 15  # stays in its window
    followed, cost, back = refine_matches(
        dist, dist, sample_map, samples, passes=4, follow=True, **kwargs
    )
    np.testing.assert_array_equal(followed, samples)
    np.testing.assert_array_equal(back, samples)
    assert cost.max() < 1e-6


def test_refinement_from_start_vertices():
    """Windows centred on given start vertices (the spectral transfer) instead of the
    assignment: two samples swapped 0.5 apart cannot travel back through windows of 0.12 in
    two passes, but come back when the start is near the truth."""
    samples, dist = _line_fields()
    swapped = np.arange(len(samples))
    swapped[[2, 7]] = [7, 2]
    kwargs = dict(radius_s=0.12, radius_t=0.12, scale=10.0, source_samples=samples, follow=True)
    plain, _, _ = refine_matches(dist, dist, swapped, samples, passes=2, **kwargs)
    assert plain[2] != 20 and plain[7] != 70
    start = (samples.copy(), samples.copy())
    start[0][[2, 7]] = [23, 68]  # near the truth, off the samples
    fixed, cost, back = refine_matches(
        dist, dist, swapped, samples, passes=2, start=start, **kwargs
    )
    np.testing.assert_array_equal(fixed, samples)
    np.testing.assert_array_equal(back, samples)
    assert cost.max() < 1e-6
    with pytest.raises(TensorError, match="start"):
        refine_matches(dist, dist, swapped, samples, start=(samples[:3], samples), **kwargs)


def test_drop_disagreements_hand_computed():
    """Target = points on a line, samples every 0.1: gaps are |a - b| exactly."""
    _, dist_t = _line_fields()
    matches = np.array([0, 10, 20, 30, 40, 50, 60, 70, 80, -1])
    reference = np.array([0, 13, 20, 38, 40, 50, 60, 70, 80, 90])  # gaps 0.03 and 0.08
    out, dropped = drop_disagreements(
        dist_t, matches, reference, tolerance=0.05, min_matched_fraction=0.5
    )
    assert dropped == 1 and out[3] == -1
    np.testing.assert_array_equal(np.delete(out, 3), np.delete(matches, 3))
    # the budget: 10 samples, 0.9 matched at least, one already unmatched -> none dropped
    out, dropped = drop_disagreements(
        dist_t, matches, reference, tolerance=0.02, min_matched_fraction=0.9
    )
    assert dropped == 0
    np.testing.assert_array_equal(out, matches)
    out, dropped = drop_disagreements(
        dist_t, matches, reference, tolerance=0.02, min_matched_fraction=0.8
    )
    assert dropped == 1 and out[3] == -1  # the larger of the two gaps goes first
    # a reference that was itself an outlier (cost > 3 x median) is no second opinion
    cost = np.full(10, 0.01)
    cost[3] = 0.5
    out, dropped = drop_disagreements(
        dist_t,
        matches,
        reference,
        tolerance=0.02,
        min_matched_fraction=0.5,
        reference_cost=cost,
        factor=3.0,
    )
    assert dropped == 1 and out[1] == -1 and out[3] == 30
    with pytest.raises(TensorError, match="reference"):
        drop_disagreements(dist_t, matches, reference[:5], tolerance=0.05)
    with pytest.raises(TensorError, match="reference_cost"):
        drop_disagreements(dist_t, matches, reference, tolerance=0.05, reference_cost=cost[:3])
    with pytest.raises(ConfigError, match="tolerance"):
        drop_disagreements(dist_t, matches, reference, tolerance=0.0)


def test_real_tosca_cat_meets_the_table2_target(shared_data):
    """cat0 -> cat1 (28K vertices, target vertex order shuffled), the default preset end to
    end: the issue's Table 2 target (D_avg <= 0.024, D_max <= 0.117), no mirrored samples, at
    least 90 % matched, and the spectral restart ran."""
    from unispec_torch.mesh import load_mesh
    from unispec_torch.metrics import load_symmetry_map

    tosca = shared_data / "tosca"
    source, target = load_mesh(tosca / "cat0.off"), load_mesh(tosca / "cat1.off")
    shuffled, new_index = shuffle_vertices(target, seed=11)
    sym = load_symmetry_map(tosca / "cat.sym", target.num_vertices)
    old = np.empty_like(new_index)
    old[new_index] = np.arange(len(new_index))
    result = ShapeMatcher(num_threads=1).match(source, shuffled)
    figures = evaluate_match(result, new_index, new_index[sym[old]])
    assert figures["D_avg"] <= 0.024 and figures["D_max"] <= 0.117, figures
    assert figures["flip_rate"] == 0.0
    assert result.matched_fraction >= 0.9
    assert "spectral" in result.timings


@pytest.mark.slow
def test_real_tosca_michael_reversed_onto_a_remesh_is_not_turned_round(shared_data):
    """michael2 -> michael1 remeshed to 5K vertices (seed 1): the anchor search finds a
    turned-round family (left/right and front/back swapped: same orientation, lower
    distortion) and, before the descriptor test between twin families, kept it (D_avg 0.32,
    99 % flipped). Now: the michael Table 2 target and no flips."""
    from scipy.spatial import cKDTree

    from unispec_torch.mesh import load_mesh
    from unispec_torch.metrics import load_symmetry_map
    from unispec_torch.pairs import remeshed_pair_target

    tosca = shared_data / "tosca"
    source, original = load_mesh(tosca / "michael2.off"), load_mesh(tosca / "michael1.off")
    target, gt = remeshed_pair_target(original, 5000, seed=1)
    sym = load_symmetry_map(tosca / "michael.sym", original.num_vertices)
    nearest_original = cKDTree(original.vertices).query(target.vertices)[1]
    result = ShapeMatcher(num_threads=1).match(source, target)
    assert any("descriptor" in m for m in result.anchors.messages), result.anchors.messages
    assert "descriptor" in result.summary()
    figures = evaluate_match(result, gt, gt[sym[nearest_original]])
    assert figures["D_avg"] <= 0.031 and figures["D_max"] <= 0.119, figures
    assert figures["flip_rate"] == 0.0
    assert result.matched_fraction >= 0.9
