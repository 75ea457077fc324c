"""Tests of :mod:`unispec_torch.matching.vertex_refinement` and :mod:`~.matching.outliers`."""

from __future__ import annotations

import numpy as np
import pytest

from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.matching import (
    drop_disagreements,
    refine_matches,
    reject_outliers,
)

N_SAMPLES = 80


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


def test_coarse_to_fine_windows_find_the_exhaustive_vertex(monkeypatch):
    """Large windows (here: every window, threshold lowered) are searched on a coarse subset
    and then by descent along the edges; on a sphere with its own distance fields (the exact
    answer is the sample itself) it lands where the exhaustive search does."""
    import trimesh

    import unispec_torch.matching.vertex_refinement as refinement
    from unispec_torch.mesh import GeodesicSolver, farthest_point_sampling, load_mesh
    from unispec_torch.mesh.geodesics import edge_graph

    sphere = load_mesh(trimesh.creation.icosphere(subdivisions=4))
    samples, dist = farthest_point_sampling(sphere, 40, solver=GeodesicSolver(sphere), start=0)
    dist = dist / dist.max()
    sample_map = np.arange(len(samples))
    sample_map[[3, 9]] = [9, 3]  # a wrong pair: the windows must move the matches
    kwargs = dict(
        radius_s=0.3, radius_t=0.3, scale=0.3, source_samples=samples, follow=True, passes=3
    )
    exhaustive, cost_e, _ = refine_matches(dist, dist, sample_map, samples, **kwargs)
    monkeypatch.setattr(refinement, "COARSE_TO_FINE_ABOVE", 50)
    monkeypatch.setattr(refinement, "COARSE_CANDIDATES", 40)
    graph = edge_graph(sphere)
    fine, cost_f, _ = refine_matches(
        dist, dist, sample_map, samples, neighbors=(graph, graph), **kwargs
    )
    assert np.mean(fine == exhaustive) >= 0.9
    np.testing.assert_allclose(cost_f, cost_e, atol=0.01)
