"""Tests of unispec_torch.anchors: orientation frames, triple orientation, anchor search."""

from __future__ import annotations

import numpy as np
import pytest

from unispec_torch.anchors import (
    _choose_family,
    _seed_triples,
    distance_gradients,
    find_anchors,
    geodesic_field_assignment,
    map_distortion,
    orientation_agreement,
    orientation_disagreement,
    triple_orientation,
)
from unispec_torch.errors import ConfigError, TensorError


def _grid(n=9):
    xs, ys = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    V = np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], 1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    F = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )
    return V, F


def test_gradients_of_euclidean_distance_on_a_plane():
    V, F = _grid()
    samples = np.array([0, 40, 80])  # corner, centre, opposite corner
    D = np.linalg.norm(V[samples][:, None] - V[None], axis=-1)
    frames = distance_gradients(V, F, samples, D)
    # at the centre the gradient of the distance to corner 0 points away from it: (1, 1)/sqrt 2
    np.testing.assert_allclose(frames.gradients[1, 0], [2**-0.5, 2**-0.5, 0], atol=0.05)
    np.testing.assert_allclose(np.abs(frames.normals[:, 2]), 1.0)


def test_triple_orientation_flips_under_a_mirror():
    V, F = _grid()
    samples = np.array([0, 8, 40, 72, 80])
    D = np.linalg.norm(V[samples][:, None] - V[None], axis=-1)
    frames = distance_gradients(V, F, samples, D)
    # mirror x -> -x; re-wind the faces so that the normal stays +z: orientation reversed
    Vm = V * np.array([-1.0, 1.0, 1.0])
    frames_m = distance_gradients(Vm, F[:, ::-1], samples, D)
    a, b, c = np.array([0, 0, 1]), np.array([1, 3, 4]), np.array([2, 2, 2])
    s = triple_orientation(frames, a, b, c)
    sm = triple_orientation(frames_m, a, b, c)
    assert np.all(np.abs(s) > 0.5)
    np.testing.assert_array_equal(np.sign(s), -np.sign(sm))


def test_distance_gradients_checks_shapes():
    V, F = _grid(4)
    with pytest.raises(TensorError, match="sample_distances"):
        distance_gradients(V, F, np.array([0, 1]), np.zeros((2, 3)))


@pytest.fixture(scope="module")
def synthetic_frames():
    from unispec_torch.mesh import GeodesicSolver, farthest_point_sampling
    from unispec_torch.mesh.synthetic import symmetry_map, synthetic_pair

    source, _ = synthetic_pair(0)
    solver = GeodesicSolver(source)
    samples, dist = farthest_point_sampling(source, 60, solver=solver)
    frames = distance_gradients(source.vertices, source.faces, samples, dist)
    pairwise = dist[:, samples]
    pairwise = 0.5 * (pairwise + pairwise.T) / pairwise.max()
    return source, samples, dist, frames, pairwise, symmetry_map()


def test_orientation_agreement_separates_identity_from_mirror(synthetic_frames):
    source, samples, dist, frames, pairwise, sym = synthetic_frames
    identity = np.arange(len(samples))
    # the mirror map on the samples: the sample nearest to each sample's mirror vertex
    mirror = np.argmin(dist[:, sym[samples]], 0)
    assert orientation_agreement(frames, frames, identity, pairwise) > 0.95
    assert orientation_agreement(frames, frames, mirror, pairwise) < 0.3
    # an isometry keeps all distances: the mirror is intrinsically perfect too
    assert map_distortion(pairwise, pairwise, mirror) < 0.05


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


def test_choose_family_lets_the_descriptor_decide_between_twins_only():
    """Two families of agreeing maps; the one with lower distortion swaps the descriptor."""
    n = 20
    dist_t = np.abs(np.arange(n)[:, None] - np.arange(n)[None]) / n
    identity, reverse = np.arange(n), np.arange(n)[::-1].copy()
    curvature = np.linspace(-1.0, 1.0, n) ** 3
    calls = []

    def disagreement(sample_map):
        calls.append(sample_map)
        return float(np.abs(curvature - curvature[sample_map]).mean())

    def sets(maps, distortion, agreement, mirrored=False):
        return [((mirrored, distortion), None, None, m, 0, 0, agreement) for m in maps]

    shifted = np.roll(identity, 1)
    # sorted by key: the reversed family (a twin: same orientation agreement) has the lower
    # distortion, and the descriptor overrules it
    grown = sets((reverse, reverse), 0.01, 0.85) + sets((identity, shifted), 0.012, 0.8)
    mask, message = _choose_family(grown, dist_t, disagreement, min_family=2)
    np.testing.assert_array_equal(mask, [False, False, True, True])
    assert "2 anchor families" in message and "descriptor" in message
    # one test per family, on its lowest-distortion set
    assert len(calls) == 2
    np.testing.assert_array_equal(calls[0], reverse)
    np.testing.assert_array_equal(calls[1], identity)
    # a family with a clearly worse orientation agreement or distortion is no twin:
    # the lowest distortion wins and nothing is tested
    for worse in (sets((identity, shifted), 0.012, 0.6), sets((identity, shifted), 0.02, 0.85)):
        calls.clear()
        mask, message = _choose_family(grown[:2] + worse, dist_t, disagreement, min_family=2)
        np.testing.assert_array_equal(mask, [True, True, False, False])
        assert not calls and "descriptor" not in message
    mask, message = _choose_family(grown[2:], dist_t, disagreement, min_family=2)
    assert mask.all() and message == "" and not calls  # one family: nothing to test
    # a lone oriented set beats a large mirrored family (camel 01->08), untested
    lone = sets((identity,), 0.03, 0.8)
    mirrored = sets((reverse, reverse, reverse), 0.01, 0.2, mirrored=True)
    mask, _ = _choose_family(lone + mirrored, dist_t, disagreement, min_family=2)
    np.testing.assert_array_equal(mask, [True, False, False, False])
    assert not calls


def test_seed_triples_reserve_places_for_a_second_family():
    """The best triples all induce one map; the second family, a little worse, still gets
    ``per_family`` of the growth seeds (the remeshed michael case), a far worse one none."""
    n = 10
    dist_t = np.abs(np.arange(n)[:, None] - np.arange(n)[None]) / n
    identity, reverse = np.arange(n), np.arange(n)[::-1].copy()
    maps = np.array([identity] * 8 + [reverse] * 4 + [np.roll(identity, 5)] * 2)
    scores = np.concatenate([np.linspace(1.0, 1.07, 8), [1.08, 1.09, 1.1, 1.11], [2.0, 2.1]])
    seeds = _seed_triples(scores, maps, dist_t, num_grow=6, per_family=2)
    np.testing.assert_array_equal(seeds, [0, 1, 2, 3, 8, 9])
    assert list(_seed_triples(scores[:8], maps[:8], dist_t, 6, 2)) == list(range(6))
    assert len(_seed_triples(np.array([]), maps[:0], dist_t, 6, 2)) == 0


@pytest.mark.slow
def test_anchors_on_a_real_pair_with_shuffled_target(shared_data):
    """camel frame 01 against a vertex-shuffled copy of itself: every kept anchor correct."""
    from unispec_torch.matcher import ShapeMatcher
    from unispec_torch.mesh import load_mesh
    from unispec_torch.pairs import shuffle_vertices

    mesh = load_mesh(shared_data / "camel_gallop" / "camel-gallop-01.off")
    target, new_index = shuffle_vertices(mesh, seed=3)
    matcher = ShapeMatcher(num_samples=120, num_eigenpairs=40)
    ps, pt = matcher.prepare(mesh), matcher.prepare(target)
    res = matcher._anchors(ps, pt)
    assert res.num_anchors >= 8
    # the true image of each source anchor vertex, against the matched target vertex
    true = new_index[ps.samples[res.source]]
    got = pt.samples[res.target]
    err = np.linalg.norm(target.vertices[true] - target.vertices[got], axis=1)
    scale = np.sqrt(mesh.area)
    assert np.all(err < 0.1 * scale), err / scale
    assert res.orientation > 0.7


def test_fast_triple_products_match_the_definitions():
    """``(n x g_a) . g_b`` (cached) equals ``n . (g_a x g_b)``; the disagreement matrix equals
    its weighted-sign definition, pair by pair."""
    from unispec_torch.anchors import OrientationFrames

    rng = np.random.default_rng(3)
    n = 12
    g = rng.normal(size=(n, n, 3))
    g /= np.linalg.norm(g, axis=-1, keepdims=True)
    nrm = rng.normal(size=(n, 3))
    frames = OrientationFrames(g, nrm / np.linalg.norm(nrm, axis=1, keepdims=True))
    a, b, c = rng.integers(0, n, size=(3, 50))
    expected = np.einsum("ij,ij->i", frames.normals[c], np.cross(g[c, a], g[c, b]))
    np.testing.assert_allclose(triple_orientation(frames, a, b, c), expected, atol=1e-12)
    other = OrientationFrames(g[::-1, ::-1], frames.normals[::-1])
    anchors_s, anchors_t = np.array([0, 4, 7, 9]), np.array([1, 4, 6, 10])
    disagree = orientation_disagreement(frames, other, anchors_s, anchors_t)
    brute = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            num = den = 0.0
            for p in range(4):
                for q in range(p + 1, 4):
                    s1 = triple_orientation(frames, [anchors_s[p]], [anchors_s[q]], [i])[0]
                    s2 = triple_orientation(other, [anchors_t[p]], [anchors_t[q]], [j])[0]
                    num += abs(s1 * s2) * (np.sign(s1) != np.sign(s2))
                    den += abs(s1 * s2)
            brute[i, j] = num / den
    np.testing.assert_allclose(disagree, brute, atol=1e-9)
