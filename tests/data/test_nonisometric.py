"""Tests of :mod:`unispec_torch.data.nonisometric` (deformations, distortion, the layout)."""

from __future__ import annotations

import numpy as np
import pytest

from unispec_torch.data import ShapeCollection
from unispec_torch.data.nonisometric import (
    ground_truth_distortion,
    remesh_with_points,
    stretch_below,
    stretch_outward,
    thicken,
    write_template_collection,
)
from unispec_torch.errors import ConfigError
from unispec_torch.mesh import TriMesh
from unispec_torch.mesh.synthetic import articulated_shape, symmetry_map


@pytest.fixture(scope="module")
def animal():
    return articulated_shape(resolution=1)


def test_stretch_below_scales_the_part_below_the_level_and_keeps_the_rest():
    t = np.linspace(-1.0, 1.0, 401)
    points = np.stack([np.zeros_like(t), np.zeros_like(t), t], axis=1)
    moved = stretch_below(points, axis=(0, 0, 2), level=0.2, factor=1.5, width=0.01)
    assert np.all(np.diff(moved[:, 2]) > 0)  # injective along the axis
    np.testing.assert_allclose(moved[t > 0.4, 2], t[t > 0.4], atol=1e-6)
    np.testing.assert_allclose(0.2 - moved[t < 0.0, 2], 1.5 * (0.2 - t[t < 0.0]), atol=1e-3)
    np.testing.assert_array_equal(moved[:, :2], 0.0)


def test_stretch_outward_is_odd_about_the_mid_plane():
    x = np.linspace(-1.0, 1.0, 201)
    points = np.stack([x, np.ones_like(x), np.zeros_like(x)], axis=1)
    moved = stretch_outward(points, axis=(1, 0, 0), centre=0.0, offset=0.3, factor=2.0, width=0.01)
    np.testing.assert_allclose(moved[:, 0], -moved[::-1, 0], atol=1e-12)
    assert np.all(np.diff(moved[:, 0]) > 0)
    np.testing.assert_allclose(moved[np.abs(x) < 0.2, 0], x[np.abs(x) < 0.2], atol=1e-4)
    assert np.isclose(moved[-1, 0], 0.3 + 2.0 * 0.7, atol=1e-3)


def test_thicken_keeps_the_level_and_scales_the_band(animal):
    v = animal.vertices
    moved = thicken(v, axis=(0, 0, 1), low=0.1, high=0.5, factor=1.5, width=0.01)
    np.testing.assert_allclose(moved[:, 2], v[:, 2], atol=1e-12)
    centre = v.mean(axis=0)
    inside = (v[:, 2] > 0.2) & (v[:, 2] < 0.4)
    ratio = np.linalg.norm((moved - centre)[inside, :2], axis=1) / np.linalg.norm(
        (v - centre)[inside, :2], axis=1
    )
    np.testing.assert_allclose(ratio, 1.5, atol=0.01)
    with pytest.raises(ConfigError, match="high must exceed low"):
        thicken(v, axis=(0, 0, 1), low=0.5, high=0.1, factor=1.5, width=0.01)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"factor": 0.0}, "factor"),
        ({"factor": float("nan")}, "factor"),
        ({"width": -1.0}, "width"),
        ({"axis": (0, 0, 0)}, "axis"),
    ],
)
def test_bad_deformation_arguments(animal, kwargs, message):
    options = {"axis": (0, 0, 1), "level": 0.0, "factor": 1.5, "width": 0.01, **kwargs}
    with pytest.raises(ConfigError, match=message):
        stretch_below(animal.vertices, **options)


def test_map_distortion_is_zero_for_a_rigid_copy_and_grows_with_the_stretch(animal):
    rotation = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    rigid = TriMesh(2.0 * animal.vertices @ rotation.T, animal.faces)
    points = np.arange(0, animal.num_vertices, 3)
    assert ground_truth_distortion(animal, rigid, points, points) < 1e-6  # scale and motion removed
    distortions = []
    for factor in (1.3, 1.8):
        moved = stretch_below(animal.vertices, axis=(0, 0, 1), level=0.0, factor=factor, width=0.02)
        stretched = TriMesh(moved, animal.faces)
        distortions.append(ground_truth_distortion(animal, stretched, points, points))
    assert 0.02 < distortions[0] < distortions[1]
    with pytest.raises(ConfigError, match="one length"):
        ground_truth_distortion(animal, rigid, points, points[:-1])


def test_written_collection_reads_back_with_the_remeshed_ground_truth(animal, tmp_path):
    mirror = symmetry_map(resolution=1)
    points = np.arange(0, animal.num_vertices, 2)
    other = articulated_shape(resolution=1, proportions={"leg_length": 1.5})
    shapes = {
        "a": remesh_with_points(animal, points, 600, seed=0, mirror=mirror[points]),
        "b": remesh_with_points(other, points, 600, seed=1, mirror=mirror[points]),
    }
    mesh_b, points_b, mirror_b = shapes["b"]
    # a remeshed point stays where the template point was (within about one new edge)
    edge = np.sqrt(mesh_b.area / mesh_b.num_vertices) * 2
    gap = np.linalg.norm(mesh_b.vertices[points_b] - other.vertices[points], axis=1)
    assert np.median(gap) < edge
    root = write_template_collection(tmp_path / "coll", shapes, [("a", "b")])
    collection = ShapeCollection(root)
    assert len(collection) == 1
    pair = collection[0]
    assert (pair.source, pair.target) == ("a", "b")
    np.testing.assert_array_equal(pair.gt_target, points_b)
    np.testing.assert_array_equal(pair.sym_target, mirror_b)
    with pytest.raises(ConfigError, match="not given"):
        write_template_collection(tmp_path / "bad", shapes, [("a", "c")])


@pytest.mark.slow
def test_lion_to_cat_written_as_a_collection_and_benchmarked(shared_data, tmp_path):
    """The real non-isometric pair through the layout writer, the reader and the benchmark:
    the field's metric on all 5,000 lion vertices (measured 0.020, docs/results.md)."""
    from unispec_torch.benchmark import run_benchmark
    from unispec_torch.mesh import load_mesh
    from unispec_torch.metrics.ground_truth import read_index_file

    folder = shared_data / "shrec_lion_cat"
    if not folder.is_dir():
        pytest.skip("../shared/data/shrec_lion_cat is not available")
    lion, cat = load_mesh(folder / "lion-00.off"), load_mesh(folder / "cat-00.off")
    cat_points = cat.from_input(read_index_file(folder / "lion2cat", base=0))
    shapes = {
        "lion": (lion, lion.from_input(np.arange(lion.num_vertices)), None),
        "cat": (cat, cat_points, None),
    }
    root = write_template_collection(tmp_path / "lion_cat", shapes, [("lion", "cat")])
    (row,), _ = run_benchmark(ShapeCollection(root), tmp_path / "rows.csv", progress=False)
    assert row["status"] == "ok"
    assert row["mean_error"] < 0.03  # the target
    assert row["mean_error"] < row["coarse_error"]  # the dense map refines the sample map
