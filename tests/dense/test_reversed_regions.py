"""Tests of :mod:`unispec_torch.dense.reversed_regions` (reversed regions of a dense map)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from unispec_torch.dense import (
    dense_match,
    face_orientation,
    landmark_distortion,
    relandmark_reversed,
    sample_orientation,
)
from unispec_torch.errors import ConfigError
from unispec_torch.mesh import TriMesh
from unispec_torch.mesh.synthetic import symmetry_map, synthetic_pair


@pytest.fixture(scope="module")
def matched():
    """The synthetic pair (identity ground truth), its match and a map with one leg mirrored."""
    from unispec_torch.matching import ShapeMatcher

    source, target = synthetic_pair(0, resolution=1)
    result = ShapeMatcher(num_samples=60).match(source, target)
    vertices = source.vertices
    # the legs' lower ends on one side (y > 0): mapped onto the other side's legs
    leg = (vertices[:, 1] > 0) & (vertices[:, 2] < np.percentile(vertices[:, 2], 15))
    mirrored = np.arange(source.num_vertices)
    mirrored[leg] = symmetry_map(resolution=1)[leg]
    return result, leg, mirrored


def test_face_orientation_reads_a_mirrored_leg_as_reversed(matched):
    result, leg, mirrored = matched
    source, target = result.source_mesh, result.target_mesh
    identity = np.arange(source.num_vertices)
    assert (face_orientation(source, target, identity) == 1).all()
    signs = face_orientation(source, target, mirrored)
    assert signs.dtype == np.int8 and signs.shape == (len(source.faces),)
    inside, touching = leg[source.faces].all(1), leg[source.faces].any(1)
    assert (signs[inside] == -1).all() and (signs[~touching] == 1).all()
    # the target's winding convention does not matter (the sign follows the majority)
    rewound = TriMesh(target.vertices, target.faces[:, ::-1].copy())
    assert (face_orientation(source, rewound, mirrored) == signs).all()
    # a face whose corners share an image has no orientation
    collapsed = identity.copy()
    a, b, _ = source.faces[0]
    collapsed[b] = a
    assert face_orientation(source, target, collapsed)[0] == 0
    with pytest.raises(ConfigError, match="point_map"):
        face_orientation(source, target, identity[:-1])
    with pytest.raises(ConfigError, match="point_map"):
        face_orientation(source, target, np.full(source.num_vertices, -1))


def test_sample_orientation_is_low_only_around_the_mirrored_leg(matched):
    result, leg, mirrored = matched
    scores = sample_orientation(result, mirrored)
    samples = np.asarray(result.source_samples)
    assert scores.shape == (len(samples),) and ((scores >= 0) & (scores <= 1)).all()
    on_leg = leg[samples]
    assert on_leg.any() and scores[on_leg].max() < 0.5 < scores[~on_leg].min()
    assert (sample_orientation(result, np.arange(len(leg))) == 1).all()


def test_relandmark_keeps_the_recomputed_map_only_when_it_moved_the_released_samples(matched):
    result, leg, mirrored = matched
    identity = np.arange(len(leg))
    calls = []

    def right_map(of):  # the map without the released landmarks puts the leg back
        calls.append(np.asarray(of.matches).copy())
        return identity

    done = relandmark_reversed(result, mirrored, right_map)
    samples = np.asarray(result.source_samples)
    # the leg's samples, and neighbours whose pooled neighbourhood reaches into it
    assert done.released[leg[samples]].all() and done.released.sum() < len(samples) / 4
    assert len(calls) == 1 and (calls[0][done.released] == -1).all()
    kept = ~done.released
    assert (calls[0][kept] == np.asarray(result.matches)[kept]).all()
    assert done.accepted and done.share_moved > 0.1 and (done.point_map == identity).all()
    assert (done.moved[done.released] > 3).any()
    # the recomputed map is kept only where it is the more isometric of the two
    assert landmark_distortion(result, identity, ~done.released) < landmark_distortion(
        result, mirrored, ~done.released
    )
    elsewhere = mirrored.copy()  # the leg sent far away, onto one vertex of the other end
    far_end = int(np.argmax(np.linalg.norm(result.target_mesh.vertices - result.target_mesh.
                                           vertices[mirrored[leg][0]], axis=1)))
    elsewhere[leg] = far_end
    worse = relandmark_reversed(result, mirrored, lambda of: elsewhere)
    assert worse.share_moved > 0.05 and not worse.accepted
    assert (worse.point_map == mirrored).all()
    # the same map again: the released matches were right, the first map stays
    stays = relandmark_reversed(result, mirrored, lambda of: mirrored)
    assert not stays.accepted and stays.point_map is not None
    assert (stays.point_map == mirrored).all() and stays.share_moved == 0.0
    # nothing reversed: nothing recomputed
    none = relandmark_reversed(result, identity, lambda of: pytest.fail("recomputed"))
    assert not none.released.any() and not none.accepted and np.isnan(none.moved).all()


def test_the_screen_decides_whether_the_full_recomputation_runs(matched):
    result, leg, mirrored = matched
    identity = np.arange(len(leg))
    # the cheap map leaves the released samples where they were: no full recomputation
    seen = []

    def still(of):
        seen.append(np.asarray(of.matches).copy())
        return mirrored

    out = relandmark_reversed(result, mirrored, lambda of: pytest.fail("recomputed"),
                              screen=still)
    assert len(seen) == 1 and (seen[0][out.released] == -1).all()
    assert out.screened_out and not out.accepted and out.released.any()
    assert out.share_moved == 0.0 and (out.point_map == mirrored).all()
    assert (out.matches == seen[0]).all() and np.isfinite(out.moved).all()
    # the cheap map moves them: the full one is made, and the usual rule keeps it
    full = []
    out = relandmark_reversed(result, mirrored, lambda of: full.append(1) or identity,
                              screen=lambda of: identity)
    assert full == [1] and not out.screened_out and out.accepted
    assert (out.point_map == identity).all()
    # the full map has the last word: the screen moved them, the full map did not
    out = relandmark_reversed(result, mirrored, lambda of: mirrored, screen=lambda of: identity)
    assert not out.screened_out and not out.accepted and out.share_moved == 0.0


def test_the_screen_passes_on_above_half_the_share(matched):
    """A screen that moved a share in (share / 2, share] goes on to the full map; at or below
    share / 2 it stops there."""
    result, leg, mirrored = matched
    first = relandmark_reversed(result, mirrored, lambda of: np.arange(len(leg)))
    released = np.flatnonzero(first.released)
    samples = np.asarray(result.source_samples)
    far = np.argsort(first.moved[released])[::-1]  # the released samples the fix moves most
    assert (first.moved[released][far[:2]] > 3).all()

    def moving(count):  # a screen that puts back the first `count` of those samples only
        def screen(of):
            out = mirrored.copy()
            for index in released[far[:count]]:
                out[samples[index]] = samples[index]
            return out
        return screen

    share = 1.5 / len(released)  # one moved sample is in (share / 2, share], none is 0
    ran = []
    out = relandmark_reversed(result, mirrored, lambda of: ran.append(1) or mirrored,
                              share=share, screen=moving(1))
    assert ran == [1] and not out.screened_out
    out = relandmark_reversed(result, mirrored, lambda of: pytest.fail("recomputed"),
                              share=share, screen=moving(0))
    assert out.screened_out and out.share_moved == 0.0


def test_dense_match_screens_on_the_cheaper_basis(matched, monkeypatch):
    import unispec_torch.dense.from_match as from_match
    from unispec_torch.matching import MatcherConfig

    result, _, _ = matched
    calls, screens = [], []
    real_map, real_relandmark = from_match._dense_map, from_match.relandmark_reversed

    def spy_map(of, **options):
        calls.append(options)
        return real_map(of, **options)

    def spy_relandmark(*args, screen=None, **options):
        screens.append(screen)
        return real_relandmark(*args, screen=screen, **options)

    monkeypatch.setattr(from_match, "_dense_map", spy_map)
    monkeypatch.setattr(from_match, "relandmark_reversed", spy_relandmark)

    def run(config=None, **options):
        calls.clear()
        dense_match(dataclasses.replace(result, config=config or base), **options)
        return screens[-1]

    base = dataclasses.replace(result.config, dense_eigenpairs=40,
                               dense_reversed_screen_eigenpairs=20,
                               dense_reversed_screen_subset=300)
    screen = run()
    assert screen is not None and calls[0].get("num_subset") is None  # the first map in full
    calls.clear()
    cheap = screen(result)
    assert (calls[0]["eigenpairs"], calls[0]["final_size"], calls[0]["num_subset"]) == (20, 20, 300)
    assert cheap.shape == (result.source_mesh.num_vertices,)
    screen = run(num_subset=200)  # never more vertices than the caller's own subsets
    calls.clear()
    screen(result)
    assert calls[0]["num_subset"] == 200
    # no screen where it would be no cheaper than the full map
    assert run(dataclasses.replace(base, dense_reversed_screen_eigenpairs=40)) is None
    assert run(final_size=20) is None  # the full map stops at 20 eigenpairs itself
    assert run(eigenpairs=20) is None
    assert run(dataclasses.replace(base, dense_eigenpairs=None)) is not None  # the result's 50
    assert run(dataclasses.replace(base, dense_eigenpairs=None,
                                   dense_reversed_screen_eigenpairs=60)) is None
    assert run(dataclasses.replace(base, dense_reversed_screen_eigenpairs=None)) is None
    with pytest.raises(ConfigError, match="dense_reversed_screen_subset"):
        MatcherConfig(dense_reversed_screen_subset=0)
    with pytest.raises(ConfigError, match="dense_reversed_screen_eigenpairs"):
        MatcherConfig(dense_reversed_screen_eigenpairs=0)


def test_dense_match_reports_what_it_measured_and_can_be_switched_off(matched):
    from unispec_torch.dense import dense_from_match

    result, _, _ = matched
    outcome = dense_match(result)
    assert outcome.point_map.shape == (result.source_mesh.num_vertices,)
    assert outcome.relandmarking is not None and outcome.relandmarked == 0
    assert np.isfinite(outcome.stray) and outcome.reasons == []
    assert (dense_from_match(result) == outcome.point_map).all()
    off = dataclasses.replace(
        result, config=dataclasses.replace(result.config, dense_reversed_below=None)
    )
    assert dense_match(off).relandmarking is None
    assert dense_match(dataclasses.replace(result, config=None)).relandmarking is None


def test_dense_match_measures_the_stray_against_the_landmarks_it_kept(matched, monkeypatch):
    """When the recomputed map is kept, the released matches no longer count: the stray and
    the count of released samples come from the kept map and the reduced matches."""
    import unispec_torch.dense.from_match as from_match
    from unispec_torch.dense import coarse_disagreement

    result, leg, mirrored = matched
    seen = {}

    def recomputed_is_kept(res, point_map, dense_map, **options):
        done = relandmark_reversed(res, mirrored, lambda of: np.arange(len(leg)), **options)
        seen["done"] = done
        return done

    monkeypatch.setattr(from_match, "relandmark_reversed", recomputed_is_kept)
    outcome = dense_match(result)
    done = seen["done"]
    assert done.accepted and outcome.relandmarked == done.num_released > 0
    assert (outcome.point_map == np.arange(len(leg))).all()
    reduced = dataclasses.replace(result, matches=done.matches)
    cells = np.argmin(result.source.sample_distances, axis=0)
    outside = ~done.released[cells]
    assert outside.any() and not outside.all()
    assert outcome.stray == pytest.approx(coarse_disagreement(reduced, outcome.point_map, outside))


def test_config_checks_the_reversed_region_constants():
    from unispec_torch.matching import MatcherConfig

    assert MatcherConfig().dense_reversed_below == 0.6
    assert MatcherConfig(dense_reversed_below=None).dense_reversed_below is None
    with pytest.raises(ConfigError, match="dense_reversed_below"):
        MatcherConfig(dense_reversed_below=1.5)
    with pytest.raises(ConfigError, match="dense_reversed_share"):
        MatcherConfig(dense_reversed_share=-0.1)
    with pytest.raises(ConfigError, match="dense_reversed_moved"):
        MatcherConfig(dense_reversed_moved=0.0)


def test_a_real_mirrored_paw_reads_reversed(shared_data):
    """TOSCA cat (identity ground truth, ``cat.sym``): the true map keeps the orientation of
    almost every face; a paw sent to its mirror reverses it there."""
    from unispec_torch.mesh import load_mesh
    from unispec_torch.metrics.ground_truth import read_index_file

    folder = shared_data / "tosca"
    source, target = load_mesh(folder / "cat0.off"), load_mesh(folder / "cat1.off")
    identity = np.arange(source.num_vertices)
    kept = face_orientation(source, target, identity) == 1
    assert kept.mean() > 0.99
    mirror = read_index_file(folder / "cat.sym", base=1)
    lowest = source.vertices[np.argmin(source.vertices[:, 2])]
    size = np.ptp(source.vertices, axis=0).max()
    paw = np.linalg.norm(source.vertices - lowest, axis=1) < 0.05 * size
    mirrored = identity.copy()
    mirrored[paw] = mirror[paw]
    signs = face_orientation(source, target, mirrored)
    inside = paw[source.faces].all(1)
    assert inside.sum() > 100 and (signs[inside] == -1).mean() > 0.95
    assert (signs[~paw[source.faces].any(1)] == 1).mean() > 0.99


@pytest.mark.slow
def test_a_real_swapped_leg_pair_is_repaired_with_and_without_the_screen(shared_data):
    """TOSCA_r horse10 -> horse14: its sample matches put a hind leg on the wrong side
    (7.0 x100 before the repair, 1.4 after, docs/results.md "Reversed regions"). The screen
    passes it on to the full recomputation, and the map is the same as without the screen."""
    from unispec_torch.data import ShapeCollection
    from unispec_torch.matching import ShapeMatcher
    from unispec_torch.mesh import GeodesicSolver
    from unispec_torch.metrics import dense_point_predictions, template_point_errors

    folder = shared_data / "tosca_r"
    if not (folder / "horse10.off").exists():
        pytest.skip("no TOSCA_r horses in ../shared/data")
    pair = ShapeCollection(folder, pairs=[("horse10", "horse14")])[0]
    result = ShapeMatcher().match(pair.source_path, pair.target_path)
    screened = dense_match(result)
    done = screened.relandmarking
    assert done.accepted and not done.screened_out and done.share_moved > 0.05
    unscreened = dataclasses.replace(
        result, config=dataclasses.replace(result.config, dense_reversed_screen_eigenpairs=None)
    )
    assert (dense_match(unscreened).point_map == screened.point_map).all()
    points = np.random.default_rng(0).choice(pair.num_points, 500, replace=False)
    source = result.source_mesh.from_input(pair.gt_source[points])
    target = result.target_mesh.from_input(pair.gt_target[points])
    errors = template_point_errors(
        GeodesicSolver(result.target_mesh), dense_point_predictions(source, screened.point_map),
        target,
    )
    assert errors.mean < 0.03  # 0.014 measured; the swapped map scored 0.070
