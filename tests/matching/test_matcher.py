"""Tests of :mod:`unispec_torch.matching.matcher`: presets, inputs, accuracy, the batch path."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from unispec_torch.errors import SamplingError
from unispec_torch.matching import (
    ShapeMatcher,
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


def test_meshes_prepared_in_parallel_give_the_same_match(shuffled_pair, result):
    """prepare_workers=2 forks one process per mesh; the match is the serial one exactly."""
    source, target, _, _ = shuffled_pair
    parallel = ShapeMatcher(num_samples=N_SAMPLES, num_eigenpairs=40, prepare_workers=2)
    other = parallel.match(source, target)
    np.testing.assert_array_equal(other.matches, result.matches)
    np.testing.assert_array_equal(other.source_samples, result.source_samples)


def test_parallel_prepare_raises_the_childrens_errors_and_warnings(shuffled_pair):
    import warnings

    import trimesh

    from unispec_torch.matching import prepare_shapes
    from unispec_torch.matching.config import MatcherConfig
    from unispec_torch.mesh import MeshRepairWarning

    source, _, _, _ = shuffled_pair
    config = MatcherConfig(num_samples=N_SAMPLES, num_eigenpairs=20)
    with pytest.raises(SamplingError, match="fewer than num_samples"):
        prepare_shapes([source, trimesh.creation.box()], config, workers=2)
    sphere = trimesh.creation.icosphere(subdivisions=3)
    soup = trimesh.Trimesh(  # every triangle its own vertices: welded, with a warning
        sphere.vertices[sphere.faces].reshape(-1, 3),
        np.arange(3 * len(sphere.faces)).reshape(-1, 3),
        process=False,
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        shapes = prepare_shapes([soup, source], config, workers=2)
    assert [s.mesh.num_vertices for s in shapes] == [642, source.num_vertices]
    assert any(issubclass(w.category, MeshRepairWarning) for w in caught)
