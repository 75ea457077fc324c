"""Tests of :mod:`unispec_torch.matching.anchor_polish`: the local search over anchor targets."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.matching import (
    MatcherConfig,
    find_anchors,
    orientation_agreement,
    polish_anchors,
)
from unispec_torch.matching.anchors import geodesic_field_assignment, map_distortion


@pytest.fixture(scope="module")
def self_anchors(synthetic_frames):
    """A mirror-symmetric shape matched to itself: correct (identity) anchors and the
    samples' mirror twins."""
    source, samples, dist, frames, pairwise, sym = synthetic_frames
    hks = np.sort(pairwise, 1)[:, 1:9]
    res = find_anchors(pairwise, pairwise, hks, hks, frames, frames, max_anchors=10)
    assert np.all(res.source == res.target)  # the test's premise: the identity anchors
    mirror = np.argmin(dist[:, sym[samples]], 0)  # mirror twin sample of each sample
    return res, mirror, pairwise, frames


def _with_targets(anchors, target, pairwise, frames):
    sample_map = geodesic_field_assignment(
        pairwise, pairwise, anchors.source, target, frames, frames, orientation_weight=0.15
    )
    return dataclasses.replace(
        anchors,
        target=target,
        sample_map=sample_map,
        distortion=map_distortion(pairwise, pairwise, sample_map),
        orientation=orientation_agreement(frames, frames, sample_map, pairwise),
    )


def _lateral(anchors, mirror, pairwise):
    """Anchor positions whose sample lies far from its mirror twin (a paw, not the spine)."""
    gap = pairwise[anchors.source, mirror[anchors.source]]
    return [int(i) for i in np.argsort(-gap) if gap[i] > 0.1]


def _swapped_pair(anchors, mirror, pairwise, frames):
    """The anchors with the targets of two lateral anchors exchanged (a pair of legs)."""
    lateral = _lateral(anchors, mirror, pairwise)
    assert len(lateral) >= 2, "the shape needs two lateral anchors"
    i, j = lateral[:2]
    target = anchors.target.copy()
    target[i], target[j] = anchors.target[j], anchors.target[i]
    return _with_targets(anchors, target, pairwise, frames)


def test_correct_anchors_stay(self_anchors):
    res, _, pairwise, frames = self_anchors
    out = polish_anchors(pairwise, pairwise, frames, frames, res, orientation_weight=0.15)
    assert out is res


def test_an_anchor_on_the_wrong_side_comes_back(self_anchors):
    """One lateral anchor moved to its mirror twin: the induced map keeps the orientation
    worse; the polish moves it back."""
    res, mirror, pairwise, frames = self_anchors
    lateral = _lateral(res, mirror, pairwise)
    assert lateral, "the shape needs a lateral anchor"
    i = next((i for i in lateral if mirror[res.source[i]] not in res.target), None)
    if i is None:  # the search found its twin too (it does with some BLAS builds): drop the twin
        i = lateral[0]
        twin = int(np.flatnonzero(res.target == mirror[res.source[i]])[0])
        kept = np.delete(np.arange(res.num_anchors), twin)
        res = _with_targets(
            dataclasses.replace(res, source=res.source[kept]), res.target[kept], pairwise, frames
        )
        i -= int(twin < i)
        assert polish_anchors(pairwise, pairwise, frames, frames, res,
                              orientation_weight=0.15) is res  # still the right anchors
    target = res.target.copy()
    target[i] = mirror[res.source[i]]
    wrong = _with_targets(res, target, pairwise, frames)
    out = polish_anchors(pairwise, pairwise, frames, frames, wrong, orientation_weight=0.15)
    assert out is not wrong
    assert out.target[i] == res.target[i]
    assert out.orientation > wrong.orientation
    assert "anchor polish" in out.messages[-1]
    assert np.all(out.source == wrong.source)  # only targets move


def test_two_anchors_swapped_together_are_exchanged_back(self_anchors):
    """Two lateral anchors exchange targets (a pair of legs swapped): one exchange fixes it."""
    res, mirror, pairwise, frames = self_anchors
    wrong = _swapped_pair(res, mirror, pairwise, frames)
    out = polish_anchors(pairwise, pairwise, frames, frames, wrong, orientation_weight=0.15)
    # each anchor back on its own side (on its sample or a neighbour), the map the identity
    assert np.all(pairwise[res.target, out.target] < 0.05), pairwise[res.target, out.target]
    assert np.mean(out.sample_map == np.arange(len(pairwise))) > 0.95
    assert out.distortion < wrong.distortion


def test_threads_give_the_same_polish(self_anchors):
    """Two legs swapped: scoring the moves in threads changes nothing, down to the bits."""
    res, mirror, pairwise, frames = self_anchors
    wrong = _swapped_pair(res, mirror, pairwise, frames)
    one = polish_anchors(pairwise, pairwise, frames, frames, wrong, orientation_weight=0.15)
    two = polish_anchors(
        pairwise, pairwise, frames, frames, wrong, orientation_weight=0.15, threads=3
    )
    assert one is not wrong and np.array_equal(one.target, two.target)
    assert np.array_equal(one.sample_map, two.sample_map)
    assert (one.distortion, one.orientation, one.messages) == (
        two.distortion, two.orientation, two.messages)
    with pytest.raises(ConfigError, match="threads"):
        polish_anchors(pairwise, pairwise, frames, frames, wrong, threads=0)
    with pytest.raises(ConfigError, match="anchor_threads"):
        MatcherConfig(anchor_threads=0)


def test_no_rounds_no_moves(self_anchors):
    res, mirror, pairwise, frames = self_anchors
    i = _lateral(res, mirror, pairwise)[0]
    target = res.target.copy()
    target[i] = mirror[res.source[i]]
    wrong = _with_targets(res, target, pairwise, frames)
    assert polish_anchors(pairwise, pairwise, frames, frames, wrong, max_rounds=0) is wrong


def test_config_validates_the_polish():
    with pytest.raises(ConfigError, match="anchor_polish_rounds"):
        MatcherConfig(anchor_polish_rounds=-1)
    with pytest.raises(ConfigError, match="anchor_polish_distortion"):
        MatcherConfig(anchor_polish_distortion=float("nan"))


@pytest.mark.slow
def test_polish_puts_the_legs_back_on_a_real_pair(shared_data):
    """TOSCA_r cat5 -> cat9 (cat9 curled sideways): the grown anchors put about half their
    targets on the wrong side of the body; the polished anchors' induced map is at least
    twice as close to the ground truth (docs/results.md, "Anchor polish")."""
    from scipy.spatial import cKDTree

    from unispec_torch.data import ShapeCollection
    from unispec_torch.matching import ShapeMatcher
    from unispec_torch.matching.anchoring import pair_anchors
    from unispec_torch.mesh import GeodesicSolver

    collection = ShapeCollection(shared_data / "tosca_r", pairs=[("cat5", "cat9")])
    pair = collection[0]
    matcher = ShapeMatcher()
    ps, pt = matcher.prepare(pair.source_path), matcher.prepare(pair.target_path)
    gt_s = ps.mesh.from_input(pair.gt_source)
    gt_t = pt.mesh.from_input(pair.gt_target)
    nearest = cKDTree(ps.mesh.vertices[gt_s]).query(ps.mesh.vertices[ps.samples])[1]
    solver = GeodesicSolver(pt.mesh)
    truth = np.stack([np.ravel(solver.distances(int(v))) for v in gt_t[nearest]])

    def error(anchors):  # mean geodesic error of the induced sample map / d_max
        mapped = pt.samples[anchors.sample_map]
        return truth[np.arange(len(mapped)), mapped].mean() / pt.d_max

    grown = pair_anchors(ps, pt, dataclasses.replace(matcher.config, anchor_polish_rounds=0))
    polished = pair_anchors(ps, pt, matcher.config)
    assert np.all(polished.source == grown.source)
    assert polished.orientation > grown.orientation + 0.03
    assert error(polished) < 0.5 * error(grown), (error(polished), error(grown))
    assert "anchor polish" in polished.messages[-1]
    # the polish's moves scored in two threads (the CLI's match): the same anchors, bit for bit
    threaded = pair_anchors(ps, pt, dataclasses.replace(matcher.config, anchor_threads=2))
    assert np.array_equal(threaded.target, polished.target)
    assert np.array_equal(threaded.sample_map, polished.sample_map)
    assert threaded.messages == polished.messages


def test_pair_anchors_polishes_the_chosen_family(monkeypatch):
    """Stage 2 hands the chosen anchors to the polish with the configured constants, and the
    ``paper`` preset (and ``anchor_polish_rounds=0``) leaves them as grown."""
    from unispec_torch.matching import PRESETS, ShapeMatcher, anchoring
    from unispec_torch.mesh.synthetic import synthetic_pair

    calls = []

    def recording(dist_s, dist_t, frames_s, frames_t, anchors, **options):
        calls.append(options)
        return anchors

    monkeypatch.setattr(anchoring, "polish_anchors", recording)
    source, target = synthetic_pair(0)
    matcher = ShapeMatcher(num_samples=60, num_eigenpairs=30)
    ps, pt = matcher.prepare(source), matcher.prepare(target)
    anchoring.pair_anchors(ps, pt, matcher.config)
    assert calls and calls[0]["max_rounds"] == 8 and calls[0]["distortion_weight"] == 5.0
    assert calls[0]["one_to_one"] is True
    calls.clear()
    anchoring.pair_anchors(ps, pt, matcher.config, relaxed=True)
    assert calls[0]["one_to_one"] is False  # the relaxed search's many-to-one maps
    calls.clear()
    for config in (
        dataclasses.replace(matcher.config, anchor_polish_rounds=0),
        MatcherConfig(**{**PRESETS["paper"], "num_samples": 60, "num_eigenpairs": 30}),
    ):
        anchoring.pair_anchors(ps, pt, config)
    assert calls == []


def test_large_sample_sets_gather_instead_of_tabulating(self_anchors, monkeypatch):
    """Above ``TABLE_ENTRIES`` the target triple table is not built (200 samples: 64 MB; 500
    would take 1 GB); the gathered orientations give the same polish."""
    from unispec_torch.matching import anchor_polish

    res, mirror, pairwise, frames = self_anchors
    wrong = _swapped_pair(res, mirror, pairwise, frames)
    tabulated = polish_anchors(pairwise, pairwise, frames, frames, wrong, orientation_weight=0.15)
    monkeypatch.setattr(anchor_polish, "TABLE_ENTRIES", 0)
    gathered = polish_anchors(pairwise, pairwise, frames, frames, wrong, orientation_weight=0.15)
    assert np.array_equal(gathered.target, tabulated.target)
    assert gathered.distortion == pytest.approx(tabulated.distortion)


@pytest.mark.parametrize("one_to_one", [True, False])
@pytest.mark.parametrize("num_target", [60, 45])  # n = m, and n > m (unmatched samples)
def test_induced_maps_are_the_anchor_search_maps(
    self_anchors, one_to_one, num_target, monkeypatch
):
    """The polish scores exactly the map :func:`geodesic_field_assignment` induces (its cost
    kept faster), with wrong targets and fewer target than source samples as well."""
    from unispec_torch.matching import anchor_polish
    from unispec_torch.matching.orientation import OrientationFrames

    res, mirror, pairwise, frames = self_anchors
    keep = np.arange(num_target)  # the first farthest-point samples: a smaller target
    dist_t = pairwise[np.ix_(keep, keep)]
    frames_t = OrientationFrames(frames.gradients[np.ix_(keep, keep)], frames.normals[keep])
    inside = res.target < num_target
    source, target = res.source[inside], res.target[inside]
    target = target.copy()
    target[0], target[1] = target[1], target[0]
    for table in (True, False):
        if not table:  # the gathered orientations of large sample sets
            monkeypatch.setattr(anchor_polish, "TABLE_ENTRIES", 0)
        maps = anchor_polish._InducedMaps(
            pairwise, dist_t, frames, frames_t, source, 0.15, one_to_one
        )
        assert (maps.signed_table_t is not None) == table
        got = maps.induced(target)
        want = geodesic_field_assignment(
            pairwise, dist_t, source, target, frames, frames_t, 0.15, one_to_one
        )
        assert np.array_equal(got, want)
        if one_to_one and num_target < len(pairwise):
            assert np.sum(got < 0) == len(pairwise) - num_target
        score, distortion, orientation = maps.score(got, target, 5.0)
        assert np.isfinite(score) and 0.0 <= orientation <= 1.0 and distortion >= 0.0


def test_polish_rejects_bad_inputs(self_anchors):
    res, _, pairwise, frames = self_anchors
    with pytest.raises(TensorError, match="square"):
        polish_anchors(pairwise[:, :-1], pairwise, frames, frames, res)
    with pytest.raises(TensorError, match="frames_t"):
        polish_anchors(pairwise, pairwise[:-1, :-1], frames, frames, res)
    bad = dataclasses.replace(res, target=res.target + len(pairwise))
    with pytest.raises(TensorError, match="anchors"):
        polish_anchors(pairwise, pairwise, frames, frames, bad)
    for option in (
        {"distortion_weight": float("nan")},
        {"orientation_weight": -0.1},
        {"min_gain": float("inf")},
        {"candidates": 0},
        {"max_rounds": -1},
        {"max_rounds": True},
    ):
        with pytest.raises(ConfigError):
            polish_anchors(pairwise, pairwise, frames, frames, res, **option)
