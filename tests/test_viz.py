"""Tests of ``unispec_torch.viz``: files written, sizes, flip visibility, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from unispec_torch.errors import ConfigError, MeshError, TensorError
from unispec_torch.mesh.synthetic import symmetry_map, synthetic_pair
from unispec_torch.metrics import error_curve, load_symmetry_map
from unispec_torch.viz import (
    _rigid_fit,
    _visible,
    canonical_frame,
    local_orientation_agreement,
    plot_correspondence,
    plot_error_curves,
    plot_texture_transfer,
    position_colors,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _read_png(path):
    import matplotlib.image

    assert path.read_bytes()[:8] == PNG_MAGIC
    return matplotlib.image.imread(path)


@pytest.fixture(scope="module")
def small_pair():
    source, target = synthetic_pair(seed=0, resolution=1)
    mirror = symmetry_map(resolution=1)
    samples = np.random.default_rng(0).choice(source.num_vertices, 80, replace=False)
    return source, target, mirror, samples


def test_plot_correspondence_writes_png(tmp_path, small_pair):
    source, target, mirror, samples = small_pair
    matches = samples.copy()
    matches[::7] = -1  # some unmatched
    out = tmp_path / "deep" / "pair.png"
    assert plot_correspondence(source, target, samples, matches, out, dpi=60) == out
    image = _read_png(out)
    assert image.shape[0] > 400 and image.shape[1] > 600  # 11 x 8.5 in at 60 dpi
    rgb = image[..., :3]
    saturated = (rgb.max(axis=2) - rgb.min(axis=2)) > 0.3  # coloured sample dots
    assert saturated.mean() > 0.001
    assert out.stat().st_size > 10_000


def test_flip_changes_only_the_target_panels(tmp_path, small_pair):
    source, target, mirror, samples = small_pair
    a = _read_png(
        plot_correspondence(source, target, samples, samples, tmp_path / "id.png", dpi=50)
    )
    b = _read_png(
        plot_correspondence(source, target, samples, mirror[samples], tmp_path / "f.png", dpi=50)
    )
    width = a.shape[1]
    body = slice(int(0.12 * a.shape[0]), None)  # below the title, which also changes
    left = np.abs(a[body, : width // 2 - 5] - b[body, : width // 2 - 5]).max()
    right = np.abs(a[body, width // 2 + 5 :] - b[body, width // 2 + 5 :]).mean()
    assert left == 0.0  # the source panels are identical
    assert right > 1e-3  # the target's sample colours moved to the other side


def test_orientation_agreement_detects_a_mirror_across_poses():
    source, target = synthetic_pair(seed=0)
    mirror = symmetry_map()
    samples = np.arange(0, source.num_vertices, 13)
    assert local_orientation_agreement(source, target, samples, samples) > 0.95
    assert local_orientation_agreement(source, target, samples, mirror[samples]) < 0.05
    # one flipped leg among correct matches lowers it only a little
    partial = samples.copy()
    leg = (source.vertices[samples, 0] > 0.5) & (source.vertices[samples, 2] < -0.3)
    partial[leg] = mirror[samples[leg]]
    value = local_orientation_agreement(source, target, samples, partial)
    assert 0.5 < value < 0.99
    assert np.isnan(local_orientation_agreement(source, target, samples[:2], samples[:2]))


def test_rigid_fit_is_a_rotation():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(30, 3))
    angle = 0.7
    rot = np.array(
        [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    )
    fitted = _rigid_fit(points, points @ rot.T)
    np.testing.assert_allclose(fitted @ rot, np.eye(3), atol=1e-10)
    mirrored = _rigid_fit(points, points * [1, 1, -1])
    assert np.linalg.det(mirrored) == pytest.approx(1.0)  # never a reflection


def test_canonical_frame_is_proper_and_cannot_undo_a_mirror(small_pair):
    source = small_pair[0]
    centre, axes = canonical_frame(source.vertices, source.faces)
    assert np.linalg.det(axes) == pytest.approx(1.0)
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    mirrored = source.vertices * [1.0, -1.0, 1.0]  # reflect and re-wind the faces
    c2, axes2 = canonical_frame(mirrored, source.faces[:, ::-1])
    a = (source.vertices - centre) @ axes.T
    b = (mirrored - c2) @ axes2.T
    np.testing.assert_allclose(np.abs(a), np.abs(b), atol=1e-9)
    assert not np.allclose(a, b, atol=1e-6)  # a rotation cannot map a shape to its mirror


def test_position_colors_range():
    colors = position_colors(np.random.default_rng(0).normal(size=(50, 3)))
    assert colors.shape == (50, 3) and colors.min() == 0.0 and colors.max() == 1.0


def test_hidden_points_are_not_drawn(small_pair):
    source = small_pair[0]
    screen = source.vertices  # view along +z: screen x, y = x, y and depth = z
    top = screen[[np.argmax(screen[:, 2])]]
    assert _visible(screen, source.faces, top).all()
    # the same screen position far behind the surface is hidden
    behind = top.copy()
    behind[0, 2] = screen[:, 2].min() - 1.0
    assert not _visible(screen, source.faces, behind).any()


def test_texture_transfer_both_directions(tmp_path, small_pair):
    source, target, mirror, _ = small_pair
    pull = plot_texture_transfer(source, target, mirror, tmp_path / "t.png", dpi=50)
    push_map = np.arange(source.num_vertices)
    push_map[::3] = -1
    push = plot_texture_transfer(
        source, target, push_map, tmp_path / "p.png", direction="source_to_target", dpi=50
    )
    for path in (pull, push):
        image = _read_png(path)
        assert image.shape[1] > 500
        assert ((image[..., :3].max(2) - image[..., :3].min(2)) > 0.3).mean() > 0.05


def test_error_curves_png(tmp_path):
    errors = np.linspace(0, 0.3, 40)
    out = plot_error_curves(
        {"method": error_curve(errors), "floor": error_curve(errors / 3)},
        tmp_path / "curves.png",
        title="t",
    )
    assert _read_png(out).shape[:2] == (495, 660)  # 6 x 4.5 in at 110 dpi


@pytest.mark.parametrize(
    "change, error, message",
    [
        ({"source_samples": np.array([0, 1])}, TensorError, "2 source samples but 3"),
        ({"source_samples": np.array([0.0, 1.0, 2.0])}, TensorError, "integer"),
        ({"matched": np.array([0, 1, 10**7])}, TensorError, "outside \\[-1,"),
        ({"source_samples": np.array([-1, 1, 2])}, TensorError, "outside \\[0,"),
        ({"path": "pair.gif"}, ConfigError, "must end in"),
        ({"align": "icp"}, ConfigError, "align"),
        ({"mesh_s": "not a mesh"}, MeshError, "vertices and faces"),
    ],
)
def test_plot_correspondence_bad_input(tmp_path, small_pair, change, error, message):
    source, target, _, _ = small_pair
    args = {
        "mesh_s": source,
        "source_samples": np.array([0, 1, 2]),
        "matched": np.array([0, 1, 2]),
        "path": "pair.png",
        "align": "matches",
    }
    args.update(change)
    with pytest.raises(error, match=message):
        plot_correspondence(
            args["mesh_s"],
            target,
            args["source_samples"],
            args["matched"],
            tmp_path / args["path"],
            align=args["align"],
        )
    assert not (tmp_path / "pair.png").exists()


def test_other_bad_input(tmp_path, small_pair):
    source, target, _, _ = small_pair
    with pytest.raises(TensorError, match="dense_map has 5 entries"):
        plot_texture_transfer(source, target, np.arange(5), tmp_path / "t.png")
    with pytest.raises(ConfigError, match="direction"):
        plot_texture_transfer(source, target, np.arange(5), tmp_path / "t.png", direction="x")
    with pytest.raises(ConfigError, match="non-empty dict"):
        plot_error_curves({}, tmp_path / "c.png")
    with pytest.raises(TensorError, match="equal-length"):
        plot_error_curves({"a": (np.arange(3.0), np.arange(4.0))}, tmp_path / "c.png")


@pytest.mark.slow
def test_tosca_cat_flip_picture(tmp_path, shared_data):
    from unispec_torch.mesh.io import load_mesh

    cat0 = load_mesh(shared_data / "tosca" / "cat0.off")
    cat1 = load_mesh(shared_data / "tosca" / "cat1.off")
    mirror = load_symmetry_map(shared_data / "tosca" / "cat.sym", cat1.num_vertices)
    samples = np.random.default_rng(0).choice(cat0.num_vertices, 200, replace=False)
    out = plot_correspondence(cat0, cat1, samples, mirror[samples], tmp_path / "cat.png", dpi=60)
    assert _read_png(out).shape[1] > 600
    # measured: identity 0.99, .sym-flipped 0.006 (the picture's title flags it as mirrored)
    assert local_orientation_agreement(cat0, cat1, samples, samples) > 0.95
    assert local_orientation_agreement(cat0, cat1, samples, mirror[samples]) < 0.05
