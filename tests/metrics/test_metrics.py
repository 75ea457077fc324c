"""Tests of ``unispec_torch.metrics`` against hand-computed values and on TOSCA cat0 -> cat1."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from unispec_torch.errors import MeshError, MeshFileError, TensorError
from unispec_torch.metrics import (
    auc,
    error_curve,
    evaluate,
    geodesic_errors,
    ground_truth_distances,
    load_ground_truth,
    load_symmetry_map,
    mean_max_errors,
    sampling_floor,
    summarize,
    summarize_batch,
    symmetric_flip_rate,
    symmetry_tolerant_errors,
)

# A path graph 0 - 1 - 2 - 3 - 4 with unit edges: d(i, j) = |i - j|, mirror i <-> 4 - i.
PATH = np.abs(np.arange(5.0)[:, None] - np.arange(5.0)[None, :])
PATH_MIRROR = np.arange(5)[::-1].copy()


def path_rows(vertices):
    """dist_from_gt rows for ground-truth vertices on the path."""
    return PATH[np.asarray(vertices)]


def test_geodesic_errors_path_by_hand():
    errors = geodesic_errors(path_rows([0, 1, 2, 3, 4]), np.array([0, 2, 2, -1, 4]), scale=4.0)
    assert errors.dtype == np.float64
    np.testing.assert_allclose(errors[[0, 1, 2, 4]], [0.0, 0.25, 0.0, 0.0])
    assert np.isnan(errors[3])
    d_avg, d_max = mean_max_errors(errors)
    assert d_avg == pytest.approx(0.0625) and d_max == pytest.approx(0.25)


def test_flat_grid_errors_and_flip_by_hand():
    # 5 x 3 grid with unit spacing: flat, so geodesic = Euclidean; mirror x -> 4 - x
    xy = np.array([(x, y) for y in range(3) for x in range(5)], dtype=float)
    dist = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    mirror = np.array([(4 - x) + 5 * y for y in range(3) for x in range(5)])
    diameter = math.hypot(4, 2)
    samples = np.array([0, 7, 14, 2])  # (0,0), (2,1) on the mirror plane, (4,2), (2,0)
    predicted = np.array([4, 8, 14, 2])  # (4,0) is the mirror of (0,0); (3,1) one step off
    errors = geodesic_errors(dist[samples], predicted, diameter)
    np.testing.assert_allclose(errors, [4 / diameter, 1 / diameter, 0.0, 0.0])
    # (0,0) -> (4,0) is a flip; the others are exact or on the symmetry plane (x = 2)
    rate = symmetric_flip_rate(dist[samples], dist[mirror[samples]], predicted, scale=diameter)
    assert rate == pytest.approx(1 / 2)  # eligible: samples 0 and 14 (x != 2)


def test_symmetry_tolerant_is_map_level_not_per_point():
    samples = [0, 1, 3]
    predicted = np.array([4, 3, 3])
    direct = geodesic_errors(path_rows(samples), predicted, 4.0)
    np.testing.assert_allclose(direct, [1.0, 0.5, 0.0])  # mean 0.5
    tolerant = symmetry_tolerant_errors(
        path_rows(samples), path_rows(PATH_MIRROR[samples]), predicted, 4.0
    )
    # against the mirror: |4-4|, |3-3|, |3-1| -> mean 1/6 < 1/2, so the whole map flips;
    # a per-point minimum would have given [0, 0, 0]
    np.testing.assert_allclose(tolerant, [0.0, 0.0, 0.5])
    # and a good map keeps its direct errors
    kept = symmetry_tolerant_errors(
        path_rows(samples), path_rows(PATH_MIRROR[samples]), np.array([0, 1, 2]), 4.0
    )
    np.testing.assert_allclose(kept, [0.0, 0.0, 0.25])


def test_flip_rate_path_by_hand():
    samples = np.array([0, 1, 3, 2])
    predicted = np.array([4, 3, 3, 1])
    rate = symmetric_flip_rate(path_rows(samples), path_rows(PATH_MIRROR[samples]), predicted)
    # 0 -> 4 and 1 -> 3 are flips, 3 -> 3 is not, vertex 2 is its own mirror (left out)
    assert rate == pytest.approx(2 / 3)
    unmatched = symmetric_flip_rate(
        path_rows(samples), path_rows(PATH_MIRROR[samples]), np.array([-1, -1, -1, 1])
    )
    assert math.isnan(unmatched)  # nothing eligible


def test_sampling_floor_by_hand():
    rows = path_rows([0, 2, 4])
    errors, chosen = sampling_floor(rows, np.array([1, 2, 3]), scale=2.0, return_assignment=True)
    np.testing.assert_array_equal(chosen, [1, 2, 3])
    np.testing.assert_allclose(errors, [0.5, 0.0, 0.5])
    # more source than target samples: the worst-placed sample stays unassigned
    errors = sampling_floor(rows, np.array([4, 0]))
    np.testing.assert_allclose(errors[[0, 2]], [0.0, 0.0])
    assert np.isnan(errors[1])


def test_error_curve_and_auc_by_hand():
    thr, frac = error_curve(np.array([0.0, 0.1, 0.2, np.nan]), thresholds=[0.0, 0.1, 0.25])
    np.testing.assert_allclose(frac, [0.25, 0.5, 0.75])  # unmatched counts as a failure
    assert auc(thr, frac) == pytest.approx((0.0375 + 0.09375) / 0.25)
    thr, frac = error_curve(np.zeros(7))
    assert thr[0] == 0.0 and thr[-1] == pytest.approx(0.25) and len(thr) == 101
    assert auc(thr, frac) == pytest.approx(1.0)


def test_summarize_keys_and_values():
    samples = np.array([0, 1, 3])
    out = summarize(
        path_rows(samples),
        np.array([4, 3, -1]),
        diameter=4.0,
        sqrt_area=2.0,
        target_samples=np.array([0, 1, 3]),
        dist_from_sym_gt=path_rows(PATH_MIRROR[samples]),
    )
    assert out["matched_fraction"] == pytest.approx(2 / 3)
    assert out["D_avg"] == out["D_avg_diameter"] == pytest.approx((1.0 + 0.5) / 2)
    assert out["D_max"] == pytest.approx(1.0)
    assert out["D_avg_sqrt_area"] == pytest.approx(2 * out["D_avg_diameter"])
    # Princeton curve on the sqrt(area) scale: errors 0.5, 1.0 (> 0.25) and one unmatched
    assert out["auc"] == out["auc_sqrt_area"] == 0.0
    assert out["auc_diameter"] == 0.0
    assert out["floor_D_avg"] == 0.0 and math.isnan(out["floor_ratio"])
    assert out["flip_rate"] == pytest.approx(1.0)
    assert out["D_avg_sym"] == pytest.approx(0.0) and out["auc_sym_diameter"] == pytest.approx(
        2 / 3
    )
    assert all(isinstance(v, float) for v in out.values())
    bare = summarize(path_rows(samples), np.array([0, 1, 3]), diameter=4.0)
    assert bare["D_avg"] == 0.0 and math.isnan(bare["flip_rate"]) and math.isnan(bare["sqrt_area"])


def test_batched_torch_matches_per_pair_and_ignores_padding():
    rng = np.random.default_rng(0)
    pairs = []
    for n, n_target in ((6, 9), (4, 7)):
        xy = rng.uniform(size=(n_target, 2))
        full = np.linalg.norm(xy[:, None] - xy[None], axis=2)
        gt = rng.choice(n_target, n, replace=False)
        mirror = rng.permutation(n_target)
        pred = rng.integers(-1, n_target, size=n)
        pairs.append((full[gt], full[mirror[gt]], pred))
    batch, n_max, t_max = 2, 6, 9
    dist = torch.full((batch, n_max, t_max), 123.0, dtype=torch.float32)  # garbage padding
    sym = torch.full_like(dist, 456.0)
    pred = torch.full((batch, n_max), 5, dtype=torch.long)  # padded samples point anywhere
    mask = torch.zeros(batch, n_max, dtype=torch.bool)
    for b, (d, s, p) in enumerate(pairs):
        dist[b, : len(p), : d.shape[1]] = torch.from_numpy(d)
        sym[b, : len(p), : d.shape[1]] = torch.from_numpy(s)
        pred[b, : len(p)] = torch.from_numpy(p)
        mask[b, : len(p)] = True
    scale = torch.tensor([2.0, 3.0])
    errors = geodesic_errors(dist, pred, scale, mask=mask)
    assert errors.dtype == torch.float32 and errors.shape == (2, 6)
    assert torch.isnan(errors[~mask]).all()
    stats = summarize_batch(dist, pred, scale, mask=mask, dist_from_sym_gt=sym)
    for b, (d, s, p) in enumerate(pairs):
        single = summarize(d, p, diameter=float(scale[b]), dist_from_sym_gt=s)
        assert float(stats["D_avg"][b]) == pytest.approx(single["D_avg"], rel=1e-5)
        assert float(stats["D_max"][b]) == pytest.approx(single["D_max"], rel=1e-5)
        assert float(stats["matched_fraction"][b]) == pytest.approx(single["matched_fraction"])
        assert float(stats["auc"][b]) == pytest.approx(single["auc_diameter"], abs=1e-6)
        assert float(stats["auc_sym"][b]) == pytest.approx(single["auc_sym_diameter"], abs=1e-6)
        expected_flip = symmetric_flip_rate(d, s, p, scale=float(scale[b]))
        got = float(stats["flip_rate"][b])
        assert (math.isnan(got) and math.isnan(expected_flip)) or got == pytest.approx(
            expected_flip
        )


@pytest.mark.parametrize(
    "dist, predicted, scale, message",
    [
        (PATH[:3], np.array([0, 5, 1]), 1.0, "outside \\[-1, 5\\)"),
        (PATH[:3], np.array([0, -2, 1]), 1.0, "outside"),
        (PATH[:3], np.array([0, 1]), 1.0, "shape"),
        (PATH[:3], np.array([0.0, 1.0, 2.0]), 1.0, "integer"),
        (PATH[:3], np.array([0, 1, 2]), 0.0, "scale"),
        (PATH[:3], np.array([0, 1, 2]), float("nan"), "scale"),
        (np.where(PATH[:3] == 1, np.nan, PATH[:3]), np.array([0, 1, 2]), 1.0, "NaN"),
        (PATH[0], np.array([0]), 1.0, "\\[n, N_t\\]"),
    ],
)
def test_bad_inputs_raise_tensor_error(dist, predicted, scale, message):
    with pytest.raises(TensorError, match=message):
        geodesic_errors(dist, predicted, scale)


def test_bad_mask_and_thresholds():
    with pytest.raises(TensorError, match="mask"):
        geodesic_errors(PATH[:3], np.array([0, 1, 2]), 1.0, mask=np.array([1, 0, 1]))
    with pytest.raises(TensorError, match="ascending"):
        error_curve(np.zeros(3), thresholds=[0.2, 0.1])
    with pytest.raises(TensorError, match="target_samples"):
        sampling_floor(PATH[:3], np.array([0, 9]))


def test_load_symmetry_map(tmp_path):
    good = tmp_path / "shape.sym"
    good.write_text("3\n2\n1\n")
    np.testing.assert_array_equal(load_symmetry_map(good, 3), [2, 1, 0])
    assert load_symmetry_map(good).dtype == np.int64
    zero = tmp_path / "zero.sym"
    zero.write_text("2\n1\n0\n")
    with pytest.raises(MeshError, match="0-based"):
        load_symmetry_map(zero, 3)
    with pytest.raises(MeshError, match="3 entries, the mesh 4 vertices"):
        load_symmetry_map(good, 4)
    bad = tmp_path / "bad.sym"
    bad.write_text("1\nabc\n")
    with pytest.raises(MeshFileError, match="cannot read"):
        load_symmetry_map(bad)
    with pytest.raises(MeshFileError, match="does not exist"):
        load_symmetry_map(tmp_path / "missing.sym")


def test_load_ground_truth(tmp_path):
    np.testing.assert_array_equal(load_ground_truth("identity", 4, 4), np.arange(4))
    with pytest.raises(MeshError, match="equal vertex counts"):
        load_ground_truth("identity", 4, 5)
    one = tmp_path / "one.txt"
    one.write_text("5\n1\n2\n")
    np.testing.assert_array_equal(load_ground_truth(one, 3, 5), [4, 0, 1])  # has n_target
    zero = tmp_path / "zero.txt"
    zero.write_text("0\n4\n2\n")
    np.testing.assert_array_equal(load_ground_truth(zero, 3, 5), [0, 4, 2])  # has a 0
    ambiguous = tmp_path / "ambiguous.txt"
    ambiguous.write_text("2\n3\n2\n")
    with pytest.raises(MeshFileError, match="0- or 1-based"):
        load_ground_truth(ambiguous, 3, 5)
    np.testing.assert_array_equal(load_ground_truth(ambiguous, 3, 5, one_based=True), [1, 2, 1])
    npy = tmp_path / "gt.npy"
    np.save(npy, np.array([1, 0, 2]))
    np.testing.assert_array_equal(load_ground_truth(npy, 3, 3, one_based=False), [1, 0, 2])
    with pytest.raises(MeshError, match="2 entries, the source 3"):
        load_ground_truth(np.array([0, 1]), 3, 3)
    with pytest.raises(MeshError, match="outside"):
        load_ground_truth(np.array([0, 1, 3]), 3, 3)


def test_ground_truth_distances_with_solver():
    class PathSolver:
        def distances(self, sources):
            return PATH[np.asarray(sources)]

    gt = np.array([1, 2, 3, 4, 0])
    dist, sym = ground_truth_distances(PathSolver(), [0, 4], gt, symmetry=PATH_MIRROR)
    np.testing.assert_array_equal(dist, PATH[[1, 0]])
    np.testing.assert_array_equal(sym, PATH[[3, 4]])
    with pytest.raises(MeshError, match="symmetry map has 2 entries"):
        ground_truth_distances(PathSolver(), [0], gt, symmetry=np.array([1, 0]))


@pytest.fixture(scope="module")
def cat_pair(shared_data):
    from unispec_torch.mesh.geodesics import GeodesicSolver, geodesic_diameter
    from unispec_torch.mesh.io import load_mesh

    cat0 = load_mesh(shared_data / "tosca" / "cat0.off")
    cat1 = load_mesh(shared_data / "tosca" / "cat1.off")
    sym = load_symmetry_map(shared_data / "tosca" / "cat.sym", cat1.num_vertices)
    gt = load_ground_truth("identity", cat0.num_vertices, cat1.num_vertices)
    samples = np.random.default_rng(0).choice(cat0.num_vertices, 60, replace=False)
    solver = GeodesicSolver(cat1)  # heat method, the library's default engine
    dist, dist_sym = ground_truth_distances(solver, samples, gt, symmetry=sym)
    diameter = geodesic_diameter(solver)
    return cat0, cat1, sym, gt, samples, dist, dist_sym, diameter


@pytest.mark.slow
def test_tosca_cat_identity_and_flipped_maps(cat_pair):
    cat0, cat1, sym, gt, samples, dist, dist_sym, diameter = cat_pair
    assert sym.min() == 0 and sym.max() == cat1.num_vertices - 1
    sqrt_area = math.sqrt(cat1.area)
    exact = summarize(
        dist, gt[samples], diameter=diameter, sqrt_area=sqrt_area, dist_from_sym_gt=dist_sym
    )
    assert exact["D_avg"] == 0.0 and exact["D_max"] == 0.0 and exact["flip_rate"] == 0.0
    assert exact["auc_sqrt_area"] == pytest.approx(1.0)
    flipped = summarize(
        dist, sym[gt[samples]], diameter=diameter, sqrt_area=sqrt_area, dist_from_sym_gt=dist_sym
    )
    assert flipped["flip_rate"] > 0.9  # the points near the symmetry plane are left out
    assert flipped["D_avg"] > 0.05  # a mirrored map is far from the truth ...
    assert flipped["D_avg_sym"] == 0.0  # ... and exact once flips are allowed
    assert flipped["auc_sym_sqrt_area"] == pytest.approx(1.0)
    assert flipped["auc_sqrt_area"] < 0.8
    # diameter/sqrt(area) relates the two scales
    ratio = flipped["D_avg_sqrt_area"] / flipped["D_avg_diameter"]
    assert ratio == pytest.approx(diameter / sqrt_area)


@pytest.mark.slow
def test_tosca_cat_sampling_floor(cat_pair):
    cat0, cat1, sym, gt, samples, dist, dist_sym, diameter = cat_pair
    # the same samples on the target: the floor is exactly 0
    assert np.nanmax(sampling_floor(dist, gt[samples], diameter)) == 0.0
    # independently drawn target samples: a positive floor, below a random assignment
    other = np.random.default_rng(1).choice(cat1.num_vertices, 60, replace=False)
    floor = sampling_floor(dist, other, diameter)
    random_errors = geodesic_errors(dist, other, diameter)
    assert 0.0 < np.nanmean(floor) < 0.5 * np.nanmean(random_errors)
    out = summarize(dist, other, diameter=diameter, target_samples=other)
    assert out["floor_ratio"] == pytest.approx(out["D_avg"] / out["floor_D_avg"])
    assert out["floor_ratio"] > 1.0


def test_evaluate_on_the_synthetic_pair():
    from unispec_torch.mesh.synthetic import symmetry_map, synthetic_pair

    source, target = synthetic_pair(seed=0, resolution=1)
    mirror = symmetry_map(resolution=1)
    samples = np.arange(0, source.num_vertices, 9)
    exact = evaluate(
        target,
        samples,
        samples,
        n_source=source.num_vertices,
        symmetry=mirror,
        target_samples=samples,
    )
    assert exact["D_avg"] == 0.0 and exact["flip_rate"] == 0.0 and exact["floor_D_avg"] == 0.0
    assert exact["diameter"] > 3.0  # the animal is about 4.5 units from nose to tail tip
    flipped = evaluate(
        target, samples, mirror[samples], ground_truth=np.arange(len(mirror)), symmetry=mirror
    )
    assert flipped["flip_rate"] > 0.9 and flipped["D_avg_sym"] == 0.0 and flipped["D_avg"] > 0.05
    with pytest.raises(MeshError, match="n_source"):
        evaluate(target, samples, samples)
