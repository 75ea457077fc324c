"""Regression tests of the fifteen failures of issue 14 (B1 - B15) and its cosmetic ones.

The fixture is the corpus body (tests/corpus/make_corpus.py): the issue's ellipsoid with a
bump, 642 vertices, plus a second bump so that no rigid motion nearly maps it onto itself.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from unispec_torch import functional as F
from unispec_torch.cli import main
from unispec_torch.errors import (
    ConfigError,
    ConvergenceWarning,
    DisconnectedMeshError,
    FaceIndexError,
    MeshQualityWarning,
    MeshRepairWarning,
    TensorError,
)
from unispec_torch.matcher import ShapeMatcher
from unispec_torch.mesh import load_mesh

sys.path.insert(0, str(Path(__file__).parent / "corpus"))
from make_corpus import _debris, _needle, _uv_seam, _write_obj, _write_off, body  # noqa: E402

NUM_SAMPLES = "30"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reliability")
    v, f = body()
    _write_off(folder / "a.off", v, f)
    _write_off(
        folder / "b.off", np.vstack([np.full((10, 3), 7.0) + np.arange(10)[:, None], v]), f + 10
    )
    return folder, v, f


def _match(*args):
    return main(["match", *map(str, args)])


# ----------------------------------------------------------------------------- B1, B2


def test_b1_plot_and_demo_without_matplotlib_exit_2_before_any_work(
    files, tmp_path, monkeypatch, capsys
):
    folder, _, _ = files
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    out = tmp_path / "o.npz"
    code = _match(folder / "a.off", folder / "a.off", "-o", out, "--plot", tmp_path / "p.png")
    err = capsys.readouterr().err
    assert code == 2 and "pip install" in err and "matplotlib" in err
    assert not out.exists()  # nothing was computed or written
    assert main(["demo", "-o", str(tmp_path / "demo")]) == 2
    assert "pip install" in capsys.readouterr().err
    assert not (tmp_path / "demo").exists()


@pytest.mark.parametrize(
    "option, message",
    [
        (["--device", "bogus"], "not a torch device"),
        (["--threads", "-1"], "--threads must be >= 1"),
        (["--threads", "0"], "--threads must be >= 1"),
    ],
)
def test_b2_bad_device_or_threads_exit_2(files, tmp_path, capsys, option, message):
    folder, _, _ = files
    code = _match(folder / "a.off", folder / "a.off", "-o", tmp_path / "o.npz", *option)
    assert code == 2 and message in capsys.readouterr().err


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a torch without CUDA")
def test_b2_cuda_on_a_cpu_torch_exits_2(files, tmp_path, capsys):
    folder, _, _ = files
    code = _match(folder / "a.off", folder / "a.off", "-o", tmp_path / "o.npz", "--device", "cuda")
    assert code == 2 and "no CUDA" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="no CUDA"):
        ShapeMatcher(device="cuda")


def test_b2_config_type_errors_are_config_errors():
    with pytest.raises(ConfigError, match=r"num_samples must be an integer, got '60' \(str\)"):
        ShapeMatcher(num_samples="60")
    with pytest.raises(ConfigError, match="temperature must be a number"):
        ShapeMatcher(temperature="0.1")
    with pytest.raises(ConfigError, match="refine must be True or False"):
        ShapeMatcher(refine=1)
    with pytest.raises(ConfigError, match="sigma must be a number or None"):
        ShapeMatcher(sigma=[0.1])
    with pytest.raises(ConfigError, match="num_threads must be a positive integer"):
        ShapeMatcher(num_threads=0)
    with pytest.raises(ConfigError, match="not a torch device"):
        ShapeMatcher(device="bogus")
    with pytest.raises(ConfigError, match="temperature must be a positive number"):
        ShapeMatcher(temperature=float("nan"))
    assert ShapeMatcher(num_samples=np.int64(30), sigma=None).config.num_samples == 30
    assert ShapeMatcher(device=torch.device("cpu")).config.device == torch.device("cpu")


# ----------------------------------------------------------------------------- B3 - B8


def test_b3_written_indices_refer_to_the_files(files, tmp_path, capsys):
    folder, v, _ = files
    out = tmp_path / "o.npz"
    # source b.off = a.off with 10 unused vertices written first
    code = _match(
        folder / "b.off", folder / "a.off", "--num-samples", NUM_SAMPLES, "-o", out, "--dense"
    )
    assert code == 0
    data = np.load(out)
    ok = data["matches"] >= 0
    assert data["source_samples"].min() >= 10
    assert np.mean(data["matches"][ok] == data["source_samples"][ok] - 10) >= 0.9
    np.testing.assert_array_equal(data["source_vertex_map"], np.arange(10, 10 + len(v)))
    np.testing.assert_array_equal(data["target_vertex_map"], np.arange(len(v)))
    assert (data["anchors"][:, 0] >= 10).all()
    dense = data["dense"]
    assert dense.shape == (10 + len(v),) and (dense[:10] == -1).all()
    assert np.mean(dense[10:] == np.arange(len(v))) >= 0.9
    # how far the dense map strays from the sample-level map: a line of the summary
    assert "target sample spacings from the sample-level map" in capsys.readouterr().out


def test_b4_uv_seam_is_welded_and_mapped_back(files, tmp_path):
    _, v, f = files
    seam_v, seam_f = _uv_seam(v, f)
    path = tmp_path / "seam.obj"
    _write_obj(path, seam_v, seam_f, uv=True)
    with pytest.warns(MeshRepairWarning, match=r"welded \d+ position-duplicated vertices"):
        mesh = load_mesh(path)
    assert mesh.num_vertices == len(v) and mesh.report.num_components == 1
    assert mesh.report.welded_vertices == len(seam_v) - len(v)
    # every file vertex maps to the welded vertex at its position; originals keep their order
    np.testing.assert_array_equal(mesh.vertices[mesh.input_map], seam_v)
    np.testing.assert_array_equal(mesh.vertex_map, np.arange(len(v)))
    assert load_mesh(path, weld=False, fix_winding=False).report.num_components == 2
    with pytest.raises(Exception, match="repair=False"):
        load_mesh(path, repair=False)


def test_b5_stl_soup_is_one_surface(files, tmp_path):
    _, v, f = files
    path = tmp_path / "a.stl"
    trimesh.Trimesh(v, f, process=False).export(path)
    with pytest.warns(MeshRepairWarning, match="welded"):
        mesh = load_mesh(path)
    assert mesh.num_vertices == len(v) and mesh.report.num_components == 1
    assert len(mesh.input_map) == 3 * len(f)


def test_b6_debris_components_do_not_poison_the_spectral_stages(files):
    _, v, f = files
    dv, df = _debris(v, f)
    with pytest.warns(MeshRepairWarning, match="removed 15 small components"):
        mesh = load_mesh((dv, df))
    assert mesh.num_vertices == len(v) and mesh.report.debris_components == 15
    np.testing.assert_array_equal(mesh.vertex_map, np.arange(len(v)))
    assert (mesh.input_map[len(v) :] == -1).all()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshRepairWarning)
        result = ShapeMatcher(num_samples=60).match((dv, df), (dv, df))
    assert np.isfinite(result.soft).all()
    ok = result.matches >= 0
    assert np.mean(result.matches[ok] == result.source_samples[ok]) >= 0.9
    assert any("small components" in m for m in result.source_mesh.report.messages)
    with pytest.raises(DisconnectedMeshError, match="small components.*repair=False"):
        load_mesh((dv, df), repair=False)
    assert load_mesh((dv, df), min_component_area=0).report.num_components == 16


def test_b7_sliver_needle_is_flagged():
    nv, nf = _needle()
    with pytest.warns(MeshQualityWarning, match="degenerate triangulation.*slivers"):
        mesh = load_mesh((nv, nf))
    assert mesh.report.sliver_faces > 0
    assert any("slivers" in m for m in mesh.report.messages)
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshQualityWarning)
        load_mesh(body())  # a good triangulation is not flagged


def test_b8_output_that_resolves_to_an_input_is_refused(files, tmp_path, capsys):
    folder, _, _ = files
    victim = tmp_path / "victim.off"
    victim.write_bytes((folder / "a.off").read_bytes())
    before = victim.read_bytes()
    link = tmp_path / "link.npz"
    link.symlink_to(victim)
    assert _match(victim, folder / "a.off", "-o", link) == 2
    assert "refusing to overwrite an input" in capsys.readouterr().err
    hard = tmp_path / "hard.npz"
    os.link(victim, hard)
    assert _match(folder / "a.off", victim, "-o", hard) == 2
    assert victim.read_bytes() == before
    gt = tmp_path / "gt.npz"
    np.savez(gt, np.arange(10))
    gt_before = gt.read_bytes()
    code = _match(folder / "a.off", folder / "a.off", "--ground-truth", gt, "-o", gt)
    assert code == 2 and gt.read_bytes() == gt_before
    picture = tmp_path / "picture.png"  # --plot onto a link to the source
    picture.symlink_to(victim)
    out = tmp_path / "o.npz"
    assert _match(victim, folder / "a.off", "-o", out, "--plot", picture) == 2
    assert victim.read_bytes() == before and not out.exists()


# ----------------------------------------------------------------------------- B9 - B15


def test_b9_sinkhorn_rejects_nan_and_inf_temperature():
    cost = torch.rand(1, 5, 6, dtype=torch.float64)
    for bad in (float("nan"), float("inf"), 0.0, -1.0, "0.1"):
        with pytest.raises(TensorError, match="temperature must be"):
            F.sinkhorn(cost, temperature=bad)
    with pytest.raises(TensorError, match="max_iter must be an integer"):
        F.sinkhorn(cost, max_iter=2.5)


def _pair(dtype=torch.float64, n=20, m=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(1, n, 4, generator=g, dtype=dtype)
    y = torch.rand(1, m, 4, generator=g, dtype=dtype)
    return x, y


def test_b10_b11_non_integer_dim_and_empty_batch():
    x, _ = _pair()
    d = torch.cdist(x, x)
    with pytest.raises(TensorError, match="dim must be an integer"):
        F.unified_spectral_correspondence(x, x, d, d, dim=2.5)
    P = F.spatial_affinity(d)
    with pytest.raises(TensorError, match="dim must be an integer"):
        F.unified_spectral_embedding(P, P, P, dim=np.float64(3))
    with pytest.raises(TensorError, match="empty batch"):
        F.unified_spectral_correspondence(x[:0], x[:0], d[:0], d[:0], dim=3)
    with pytest.raises(TensorError, match="empty batch"):
        F.sinkhorn(d[:0])
    with pytest.raises(TensorError, match="empty batch"):
        F.spatial_affinity(d[:0])


def test_b12_gaussian_affinity_is_scale_free():
    for dtype, scale in ((torch.float64, 1e160), (torch.float32, 1e20)):
        x, y = _pair(dtype)
        reference = F.gaussian_affinity(x, y)
        scaled = F.gaussian_affinity(x * scale, y * scale)
        assert torch.isfinite(scaled).all()
        torch.testing.assert_close(scaled, reference)
        sigma = F.median_nn_bandwidth(x * scale, y * scale)
        torch.testing.assert_close(sigma / scale, F.median_nn_bandwidth(x, y))
    x, _ = _pair(n=30)
    d = torch.cdist(x, x)
    base = F.unified_spectral_correspondence(x, x, d, d, dim=4)
    huge = F.unified_spectral_correspondence(x * 1e160, x * 1e160, d * 1e160, d * 1e160, dim=4)
    assert torch.isfinite(huge.soft).all()
    assert torch.equal(huge.index, base.index)


def test_b13_heat_kernel_signature_at_huge_eigenvector_scales():
    evals = torch.tensor([[0.0, 1.0, 2.5, 4.0]], dtype=torch.float64)
    evecs = torch.rand(1, 12, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    for dtype, scale in ((torch.float64, 1e200), (torch.float32, 1e20)):
        e, phi = evals.to(dtype), evecs.to(dtype)
        log_h = F.heat_kernel_signature(e, phi, log=True)
        log_huge = F.heat_kernel_signature(e, phi * scale, log=True)
        assert torch.isfinite(log_huge).all()
        torch.testing.assert_close(log_huge - 2 * np.log(scale), log_h, rtol=0, atol=1e-4)
        with pytest.raises(TensorError, match="overflows"):
            F.heat_kernel_signature(e, phi * scale, scaled=False)


def test_b14_combine_signatures_rejects_nan_and_inf_weight():
    x, _ = _pair()
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(TensorError, match="weight must be a finite number"):
            F.combine_signatures(x, x, weight=bad)
        with pytest.raises(TensorError, match="weight must be a finite number"):
            F.combine_signature_pair(x, x, x, x, weight=bad)


@pytest.mark.parametrize("temperature, max_iter", [(1e-3, 200), (1e-6, 2000)])
def test_b15_unconverged_sinkhorn_warns_and_keeps_its_bounds(temperature, max_iter):
    cost = torch.rand(2, 30, 40, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    with pytest.warns(ConvergenceWarning, match="did not converge"):
        soft = F.sinkhorn(cost, temperature=temperature, max_iter=max_iter)
    assert torch.isfinite(soft).all()
    assert soft.sum(-1).max() <= 1 + 1e-12 and soft.sum(-2).max() <= 1 + 1e-12
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        converged = F.sinkhorn(cost, temperature=0.5)
    torch.testing.assert_close(converged.sum(-1), torch.ones(2, 30, dtype=torch.float64))


# ----------------------------------------------------------------------------- cosmetic


def test_summaries_print_no_nan(files, tmp_path, capsys):
    folder, _, _ = files
    code = _match(
        folder / "a.off",
        folder / "a.off",
        "--num-samples",
        NUM_SAMPLES,
        "-o",
        tmp_path / "o.npz",
        "--ground-truth",
        "identity",
    )
    printed = capsys.readouterr().out
    assert code == 0 and "flip rate n/a" in printed and " nan" not in printed
    result = ShapeMatcher(num_samples=30).match(folder / "a.off", folder / "a.off")
    unmeasured = dataclasses.replace(result, orientation=float("nan"), timings={})
    summary = unmeasured.summary()
    assert "orientation agreement n/a" in summary and " nan" not in summary


def test_polygon_faces_of_a_file_are_triangulated_and_reported(tmp_path):
    quad = tmp_path / "quad.off"
    quad.write_text("OFF\n5 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 0.5 1\n4 0 1 2 3\n3 0 1 4\n")
    with pytest.warns(MeshRepairWarning, match="triangulated the file's polygon faces: 1"):
        mesh = load_mesh(quad)
    assert mesh.num_faces == 3 and mesh.report.triangulated_faces == 1
    with pytest.raises(FaceIndexError, match="triangulated.*repair=False"):
        load_mesh(quad, repair=False)
    with pytest.raises(FaceIndexError, match="triangles"):  # arrays are never triangulated
        load_mesh((np.eye(4, 3), np.array([[0, 1, 2, 3]])))
