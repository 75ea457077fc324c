"""Consistent face winding (unispec_torch.mesh.orientation)."""

from __future__ import annotations

import contextlib
import time

import numpy as np
import pytest
import trimesh

from unispec_torch.mesh import is_consistently_oriented, load_mesh, orient_faces_consistently


def _flip(faces, which):
    faces = faces.copy()
    faces[which] = faces[which][:, [0, 2, 1]]
    return faces


def _signed_volume(mesh):
    v = mesh.vertices[mesh.faces]
    return np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0


def test_closed_mesh_gets_outward_orientation():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(0)
    flipped = rng.random(len(sphere.faces)) < 0.3
    mesh = load_mesh((sphere.vertices, _flip(sphere.faces, flipped)), fix_winding=False)
    assert not is_consistently_oriented(mesh)
    fixed, count = orient_faces_consistently(mesh)
    assert count == flipped.sum()
    assert is_consistently_oriented(fixed) and _signed_volume(fixed) > 0
    np.testing.assert_array_equal(fixed.faces, sphere.faces)  # exactly the original winding
    assert fixed.report.flipped_faces == count
    # an inside-out sphere is turned outward even though it is consistent
    inside_out = load_mesh((sphere.vertices, _flip(sphere.faces, slice(None))), fix_winding=False)
    fixed, count = orient_faces_consistently(inside_out)
    assert count == len(sphere.faces) and _signed_volume(fixed) > 0


def test_open_mesh_majority_and_components():
    n = 12
    x, y = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    v = np.c_[x.ravel(), y.ravel(), np.zeros(n * n)].astype(float)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:]
    faces = np.r_[np.c_[a, b, c], np.c_[a, c, d.ravel()]]
    sphere = trimesh.creation.icosphere(subdivisions=1)
    all_v = np.vstack([v, sphere.vertices + [50, 0, 0]])
    all_f = np.vstack([faces, sphere.faces + len(v)])
    rng = np.random.default_rng(1)
    which = np.zeros(len(all_f), dtype=bool)
    which[rng.choice(len(faces), 20, replace=False)] = True  # a minority of the grid
    which[len(faces) :] = True  # the whole sphere inside out
    mesh = load_mesh((all_v, _flip(all_f, which)), fix_winding=False)
    fixed, count = orient_faces_consistently(mesh)
    assert count == which.sum()
    np.testing.assert_array_equal(fixed.faces, all_f)


def test_load_mesh_fixes_winding_by_default():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    faces = _flip(sphere.faces, np.arange(0, len(sphere.faces), 7))
    mesh = load_mesh((sphere.vertices, faces))
    assert is_consistently_oriented(mesh)
    assert mesh.report.flipped_faces == len(range(0, len(sphere.faces), 7))
    assert any("re-wound" in m for m in mesh.report.messages)
    raw = load_mesh((sphere.vertices, faces), fix_winding=False)
    assert raw.report.flipped_faces == 0 and not is_consistently_oriented(raw)


def test_non_orientable_strip_reports_conflicts():
    # a Moebius strip: no consistent winding exists
    k = 24
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    inner = np.c_[np.cos(t) * (1 - 0.2 * np.cos(t / 2)), np.sin(t) * (1 - 0.2 * np.cos(t / 2)),
                  -0.2 * np.sin(t / 2)]
    outer = np.c_[np.cos(t) * (1 + 0.2 * np.cos(t / 2)), np.sin(t) * (1 + 0.2 * np.cos(t / 2)),
                  0.2 * np.sin(t / 2)]
    v = np.vstack([inner, outer])
    faces = []
    for i in range(k):
        j = (i + 1) % k
        a, b = i, k + i
        c, d = (j, k + j) if j else (k + j, j)  # the half twist swaps the sides at the seam
        faces += [[a, b, d], [a, d, c]]
    mesh = load_mesh((v, np.array(faces)), fix_winding=False)
    fixed, _ = orient_faces_consistently(mesh)
    assert fixed.report.orientation_conflicts >= 1
    assert not is_consistently_oriented(fixed)


def test_michael_winding_repaired_fast(shared_data):
    raw = load_mesh(shared_data / "tosca" / "michael1.off", fix_winding=False)
    assert not is_consistently_oriented(raw)
    start = time.perf_counter()
    fixed, count = orient_faces_consistently(raw)
    elapsed = time.perf_counter() - start
    assert 1000 < count < 2500  # about 1,600 faces are wound the other way
    assert is_consistently_oriented(fixed) and fixed.report.orientation_conflicts == 0
    assert elapsed < 5.0  # generous: well under a second when the machine is idle
    np.testing.assert_array_equal(np.sort(fixed.faces, axis=1), np.sort(raw.faces, axis=1))


@pytest.mark.parametrize("frame", ["01", "10"])
def test_camel_consistent_despite_nonmanifold_edges(shared_data, frame):
    with pytest.warns() if frame == "01" else contextlib.nullcontext():
        mesh = load_mesh(shared_data / "camel_gallop" / f"camel-gallop-{frame}.off")
    assert is_consistently_oriented(mesh)
    assert _signed_volume(mesh) > 0 or mesh.report.boundary_edges > 0

