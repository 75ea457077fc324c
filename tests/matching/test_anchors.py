"""Tests of :mod:`unispec_torch.matching.anchors`: the anchor search and its induced maps."""

from __future__ import annotations

import numpy as np
import pytest

from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.matching import (
    find_anchors,
    geodesic_field_assignment,
    orientation_agreement,
    orientation_disagreement,
)


def test_find_anchors_rejects_the_mirror_twin(synthetic_frames):
    """Self-matching a mirror-symmetric shape: distances alone cannot choose, orientation can."""
    source, samples, dist, frames, pairwise, sym = synthetic_frames
    hks = np.sort(pairwise, 1)[:, 1:9]  # any intrinsic signature (symmetric like the HKS)
    res = find_anchors(pairwise, pairwise, hks, hks, frames, frames, max_anchors=10)
    assert res.num_anchors >= 6
    err = dist[res.source, samples[res.target]] / dist.max()
    assert err.max() < 0.05, err
    assert res.orientation > 0.9
    assert res.num_oriented < res.num_triples  # orientation removed candidate triples


def test_find_anchors_validates():
    D = np.zeros((5, 5))
    with pytest.raises(TensorError):
        find_anchors(D, np.zeros((5, 4)), np.zeros((5, 2)), np.zeros((5, 2)), None, None)
    with pytest.raises(ConfigError):
        find_anchors(D, D, np.zeros((5, 2)), np.zeros((5, 2)), None, None, num_features=2)


def test_geodesic_field_assignment_recovers_a_permutation():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(30, 3))
    D = np.linalg.norm(P[:, None] - P[None], axis=-1)
    perm = rng.permutation(30)
    Dt = D[np.ix_(perm, perm)]  # target sample j = source sample perm[j]
    inv = np.argsort(perm)
    anchors = np.array([0, 5, 9, 17])
    out = geodesic_field_assignment(D, Dt, anchors, inv[anchors])
    np.testing.assert_array_equal(out, inv)
    # many-to-one: each sample its nearest field, the same map here (fields are distinct)
    nearest = geodesic_field_assignment(D, Dt, anchors, inv[anchors], one_to_one=False)
    np.testing.assert_array_equal(nearest, inv)


def test_many_to_one_field_map_lets_two_samples_share_a_target():
    """A target with one sample fewer: the bijection must leave a source sample out, the
    many-to-one map sends it to its nearest field instead of dropping or displacing it."""
    rng = np.random.default_rng(1)
    P = rng.normal(size=(30, 3))
    D = np.linalg.norm(P[:, None] - P[None], axis=-1)
    Dt = D[:29, :29]  # sample 29 has no counterpart
    anchors = np.array([0, 5, 9, 17])
    lap = geodesic_field_assignment(D, Dt, anchors, anchors)
    nearest = geodesic_field_assignment(D, Dt, anchors, anchors, one_to_one=False)
    assert (lap == -1).sum() == 1 and (nearest >= 0).all()
    np.testing.assert_array_equal(nearest[:29], np.arange(29))


def test_max_triples_caps_the_scored_triples(synthetic_frames):
    source, samples, dist, frames, pairwise, _ = synthetic_frames
    hks = np.sort(pairwise, 1)[:, 1:9]
    wide = find_anchors(pairwise, pairwise, hks, hks, frames, frames, tolerance=0.3)
    capped = find_anchors(
        pairwise, pairwise, hks, hks, frames, frames, tolerance=0.3, max_triples=500,
        one_to_one=False,
    )
    assert wide.num_oriented > 500 and capped.num_oriented == wide.num_oriented
    assert capped.num_scored == 500 and wide.num_scored == wide.num_oriented
    err = dist[capped.source, samples[capped.target]] / dist.max()
    assert err.max() < 0.05  # the exact triples (disagreement 0) survive the cap
    with pytest.raises(ConfigError, match="max_triples"):
        find_anchors(pairwise, pairwise, hks, hks, frames, frames, max_triples=0)


def test_extremity_candidates_find_targets_the_hks_ranks_far(synthetic_frames):
    """Signatures that point every feature at the wrong target: the extremity candidates
    (the first farthest-point samples of the target) still contain the right ones."""
    source, samples, dist, frames, pairwise, _ = synthetic_frames
    rng = np.random.default_rng(3)
    hks_s, hks_t = rng.normal(size=(60, 8)), rng.normal(size=(60, 8))  # uninformative
    found = find_anchors(
        pairwise, pairwise, hks_s, hks_t, frames, frames, num_candidates=1,
        extremity_candidates=16,
    )
    err = dist[found.source, samples[found.target]] / dist.max()
    assert np.median(err) < 0.05
    with pytest.raises(ConfigError, match="extremity_candidates"):
        find_anchors(pairwise, pairwise, hks_s, hks_t, frames, frames, extremity_candidates=-1)


def test_orientation_term_tells_a_sample_from_its_mirror_twin(synthetic_frames):
    """Anchors on the symmetry plane: the field alone is symmetric, the orientation is not."""
    source, samples, dist, frames, pairwise, sym = synthetic_frames
    mirror = np.argmin(dist[:, sym[samples]], 0)
    on_plane = np.nonzero(mirror == np.arange(len(samples)))[0]
    assert len(on_plane) >= 3
    anchors = on_plane[:4]
    disagree = orientation_disagreement(frames, frames, anchors, anchors)
    off_plane = np.nonzero(pairwise[np.arange(len(samples)), mirror] > 0.1)[0]
    assert np.median(disagree[off_plane, off_plane]) < 0.1  # a sample against itself
    assert np.median(disagree[off_plane, mirror[off_plane]]) > 0.9  # against its twin
    out = geodesic_field_assignment(
        pairwise, pairwise, anchors, anchors, frames, frames, orientation_weight=0.15
    )
    assert orientation_agreement(frames, frames, out, pairwise) > 0.9
    assert np.mean(out[off_plane] == mirror[off_plane]) < 0.1


@pytest.mark.slow
def test_anchors_on_a_real_pair_with_shuffled_target(shared_data):
    """camel frame 01 against a vertex-shuffled copy of itself: every kept anchor correct."""
    from unispec_torch.matching import ShapeMatcher
    from unispec_torch.matching.anchoring import pair_anchors
    from unispec_torch.mesh import load_mesh
    from unispec_torch.pairs import shuffle_vertices

    mesh = load_mesh(shared_data / "camel_gallop" / "camel-gallop-01.off")
    target, new_index = shuffle_vertices(mesh, seed=3)
    matcher = ShapeMatcher(num_samples=120, num_eigenpairs=40)
    ps, pt = matcher.prepare(mesh), matcher.prepare(target)
    res = pair_anchors(ps, pt, matcher.config)
    assert res.num_anchors >= 8
    # the true image of each source anchor vertex, against the matched target vertex
    true = new_index[ps.samples[res.source]]
    got = pt.samples[res.target]
    err = np.linalg.norm(target.vertices[true] - target.vertices[got], axis=1)
    scale = np.sqrt(mesh.area)
    assert np.all(err < 0.1 * scale), err / scale
    assert res.orientation > 0.7
