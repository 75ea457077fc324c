"""The pipeline's stages run one by one give what :meth:`ShapeMatcher.match` gives."""

from __future__ import annotations

import numpy as np
import pytest

from unispec_torch.dense import dense_from_match
from unispec_torch.matching import (
    AnchoredPair,
    Assignment,
    MatchResult,
    PreparedShape,
    RefinedMatches,
    ShapeMatcher,
    anchor_pair,
    correspond,
    prepare_shape,
    refine_and_reject,
)
from unispec_torch.mesh.synthetic import synthetic_pair


@pytest.fixture(scope="module")
def by_hand():
    matcher = ShapeMatcher(num_samples=60, num_eigenpairs=30)
    cfg = matcher.config
    source, target = synthetic_pair(0, resolution=1)
    ps, pt = prepare_shape(source, cfg), prepare_shape(target, cfg)
    pair = anchor_pair(ps, pt, cfg)
    (assignment,) = correspond([pair], cfg)
    refined = refine_and_reject(pair, assignment, cfg)
    result = MatchResult.from_stages(pair, assignment, refined, cfg)
    return matcher, (source, target), (ps, pair, assignment, refined, result)


def test_stage_results_have_the_documented_shapes(by_hand):
    _, _, (ps, pair, assignment, refined, result) = by_hand
    n = m = 60
    assert isinstance(ps, PreparedShape) and isinstance(pair, AnchoredPair)
    assert ps.samples.dtype == np.int64 and ps.samples.shape == (n,)
    assert ps.sample_distances.shape == (n, ps.mesh.num_vertices)
    assert ps.pairwise.shape == (n, n) and ps.hks.shape[0] == n
    assert ps.frames.gradients.shape == (n, n, 3) and ps.frames.normals.shape == (n, 3)
    k = pair.anchors.num_anchors
    assert k >= 3 and pair.anchors.source.dtype == np.int64 and pair.anchors.target.shape == (k,)
    assert isinstance(assignment, Assignment)
    assert assignment.soft.dtype == np.float32 and assignment.soft.shape == (n, m)
    assert assignment.hard.dtype == np.int64 and assignment.hard.shape == (n,)
    assert isinstance(refined, RefinedMatches)
    assert refined.matches.dtype == np.int64 and refined.matches.shape == (n,)
    assert refined.num_dropped <= refined.num_outliers
    for key in ("anchors", "total"):
        assert key in result.timings


def test_stages_by_hand_equal_match(by_hand):
    matcher, (source, target), (_, _, assignment, refined, result) = by_hand
    direct = matcher.match(source, target)
    np.testing.assert_array_equal(direct.hard, assignment.hard)
    np.testing.assert_array_equal(direct.soft, assignment.soft)
    np.testing.assert_array_equal(direct.matches, refined.matches)
    np.testing.assert_array_equal(direct.anchor_vertices, result.anchor_vertices)
    assert direct.orientation == result.orientation
    # stage 5: the dense map takes the assembled result
    np.testing.assert_array_equal(dense_from_match(direct), dense_from_match(result))


def test_prepare_dense_computes_the_dense_basis_in_stage_one(by_hand, monkeypatch):
    import unispec_torch.mesh as mesh_module

    _, (source, target), _ = by_hand
    options = dict(num_samples=60, num_eigenpairs=30, dense_eigenpairs=40)
    eager = ShapeMatcher(**options, prepare_dense=True)
    ps_eager, pt_eager = eager.prepare(source), eager.prepare(target)
    assert ShapeMatcher(**options).prepare(source).dense_operators is None  # on demand
    assert len(ps_eager.dense_operators.evals) == 40 and "dense operators" in ps_eager.timings
    # the dense step takes that basis as it is (no new eigensolve) and gives the on-demand map
    on_demand = dense_from_match(ShapeMatcher(**options).match(source, target))

    def no_eigensolve(*args, **kwargs):
        raise AssertionError("the dense step solved for eigenpairs again")

    monkeypatch.setattr(mesh_module, "compute_operators", no_eigensolve)
    np.testing.assert_array_equal(dense_from_match(eager.match(ps_eager, pt_eager)), on_demand)
