"""template_point_errors: the collections' metric against brute-force distances."""

from __future__ import annotations

import numpy as np
import pytest

from unispec_torch.errors import TensorError
from unispec_torch.mesh import GeodesicSolver
from unispec_torch.metrics import (
    dense_point_predictions,
    sparse_point_predictions,
    template_point_errors,
)


@pytest.fixture(scope="module")
def target():
    from unispec_torch.mesh.synthetic import synthetic_pair

    return synthetic_pair(0, resolution=0)[1]


def test_errors_match_the_solver_and_skip_unknown_points(target):
    solver = GeodesicSolver(target)
    rng = np.random.default_rng(0)
    gt = rng.choice(target.num_vertices, 50)  # repeated points allowed, as in FAUST_r
    pred = rng.choice(target.num_vertices, 50)
    gt[3], pred[7] = -1, -1  # unknown ground truth, unmatched
    out = template_point_errors(solver, pred, gt, chunk_size=7)
    scale = np.sqrt(target.area)
    for k in (0, 1, 20):
        expected = solver.distances(np.array([pred[k]]))[0, gt[k]] / scale  # from the image
        assert out.errors[k] == pytest.approx(expected)
    assert np.isnan(out.errors[3]) and np.isnan(out.errors[7])
    assert out.matched == pytest.approx(48 / 50)
    assert out.mean == pytest.approx(np.nanmean(out.errors))
    assert out.flipped is None and np.isnan(out.flip_rate)


def test_flips_against_the_mirror_list(target):
    from unispec_torch.mesh.synthetic import symmetry_map

    solver = GeodesicSolver(target)
    mirror = symmetry_map()
    gt = np.arange(0, target.num_vertices, 5)
    truth = template_point_errors(solver, gt, gt, sym_target=mirror[gt])
    flipped = template_point_errors(solver, mirror[gt], gt, sym_target=mirror[gt])
    assert truth.mean == 0.0 and truth.flip_rate == 0.0
    assert flipped.flip_rate > 0.95  # every off-plane point landed on its mirror
    assert flipped.eligible.sum() == truth.eligible.sum() > 0.5 * len(gt)


def test_dense_predictions_keep_removed_vertices_unmatched():
    # -1 (a vertex the repair removed) must not read the map's last entry
    assert dense_point_predictions(np.array([2, -1, 0]), np.array([5, 6, 7])).tolist() == [
        7, -1, 5,
    ]
    with pytest.raises(TensorError, match="point_map covers 3"):
        dense_point_predictions(np.array([3]), np.array([5, 6, 7]))


def test_sparse_predictions_and_bad_input(target):
    pred = sparse_point_predictions(np.array([4, 9, 4, -1]), np.array([9, 4]), np.array([1, 2]))
    assert pred.tolist() == [2, 1, 2, -1]
    solver = GeodesicSolver(target)
    with pytest.raises(TensorError, match="predicted has 2 entries"):
        template_point_errors(solver, np.array([0, 1]), np.array([0, 1, 2]))
    with pytest.raises(TensorError, match="outside"):
        template_point_errors(solver, np.array([10**6]), np.array([0]))
    with pytest.raises(TensorError, match="integer"):
        template_point_errors(solver, np.array([0.5]), np.array([0]))
    with pytest.raises(TensorError, match="scale"):
        template_point_errors(solver, np.array([0]), np.array([0]), scale=0.0)


def test_solving_from_the_truth_agrees(target):
    from unispec_torch.mesh.synthetic import symmetry_map

    solver = GeodesicSolver(target)
    mirror = symmetry_map()
    rng = np.random.default_rng(1)
    gt = rng.choice(target.num_vertices, 40)
    pred = np.where(rng.random(40) < 0.5, mirror[gt], gt)
    image = template_point_errors(solver, pred, gt, sym_target=mirror[gt])
    truth = template_point_errors(solver, pred, gt, sym_target=mirror[gt], from_image=False)
    # the heat method is symmetric to about 1%: the two directions agree, and so do the flips
    np.testing.assert_allclose(image.errors, truth.errors, rtol=0.05, atol=0.005)
    assert abs(image.flip_rate - truth.flip_rate) < 0.1
