"""The example scripts that need no data run end to end (the benchmarks are run by hand)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.slow
def test_demo_script_matches_the_synthetic_pair(tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "demo.py"), "--output", str(tmp_path),
         "--num-samples", "80"],
        capture_output=True, text=True, timeout=300, env=env, check=True,
    ).stdout
    d_avg = float(re.search(r"D_avg (\d\.\d+)", out).group(1))
    flips = float(re.search(r"flip rate (\d\.\d+)", out).group(1))
    assert d_avg < 0.03 and flips < 0.1, out
    assert (tmp_path / "matches.png").stat().st_size > 10_000
    assert (tmp_path / "matches_curves.png").stat().st_size > 5_000


@pytest.mark.slow
def test_compare_presets_prints_the_quality_signal_and_draws(tmp_path):
    from unispec_torch.mesh.synthetic import synthetic_pair

    for name, mesh in zip(("a", "b"), synthetic_pair(0, resolution=1)):
        mesh.to_trimesh().export(tmp_path / f"{name}.off")
    env = dict(os.environ, OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "compare_presets.py"), "--folder", str(tmp_path),
         "--pairs", "a:b", "--presets", "default", "learned", "--plot-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=300, env=env, check=True,
    ).stdout
    rows = [line for line in out.splitlines() if line.startswith("| a -> b |")]
    assert [row.split("|")[2].strip() for row in rows] == ["default", "learned"], out
    for row in rows:
        orientation = float(row.split("|")[3])
        assert 0.5 < orientation <= 1.0, row
    for preset in ("default", "learned"):
        assert (tmp_path / f"{preset}_a_b.png").stat().st_size > 10_000


@pytest.mark.slow
def test_benchmark_layers_baseline_times_both_paths_with_the_same_matches():
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "benchmark_layers.py"), "--threads", "1",
         "--batches", "2", "--repeats", "1", "--samples", "60", "--baseline"],
        capture_output=True, text=True, timeout=300, env=env, check=True,
    ).stdout
    rows = [line.split("|") for line in out.splitlines() if line.startswith("| cpu")]
    assert [row[1].strip() for row in rows] == ["cpu", "cpu, earlier paths"], out
    assert rows[0][-2] == rows[1][-2], out  # the same hard accuracy on both paths
    assert re.search(r"today / earlier at B = 2: forward \d+\.\d+, fwd\+bwd \d+\.\d+", out), out


@pytest.mark.slow
def test_compare_layers_versions_loads_an_earlier_commit_beside_this_checkout():
    # against HEAD the two packages are the same code: the same matches and plans
    import shutil

    probe = ["git", "-C", str(EXAMPLES.parent), "rev-parse", "HEAD"]
    if shutil.which("git") is None or subprocess.run(probe, capture_output=True).returncode:
        pytest.skip("not a git checkout")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "compare_layers_versions.py"), "--against", "HEAD",
         "--batches", "2", "--repeats", "1", "--samples", "60"],
        capture_output=True, text=True, timeout=300, env=env, check=True,
    ).stdout
    rows = [line.split("|") for line in out.splitlines() if line.startswith("| 2 ")]
    assert len(rows) == 1, out
    assert rows[0][5].strip() == "True" and float(rows[0][6]) == 0.0, out


@pytest.mark.slow
def test_compare_dense_options_scores_each_option_set_and_resumes(tmp_path):
    import numpy as np

    from unispec_torch.mesh.synthetic import synthetic_pair

    (tmp_path / "corres").mkdir()
    for name, mesh in zip(("a", "b"), synthetic_pair(0, resolution=1)):
        mesh.to_trimesh().export(tmp_path / f"{name}.off")
        np.savetxt(tmp_path / "corres" / f"{name}.vts", np.arange(1, mesh.num_vertices + 1), "%d")
    (tmp_path / "pairs.txt").write_text("a b\n")
    output = tmp_path / "rows.csv"
    command = [sys.executable, str(EXAMPLES / "compare_dense_options.py"), str(tmp_path),
               "--options", "{}", '{"num_subset": 300}', "--output", str(output)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run(command, capture_output=True, text=True, timeout=300, env=env,
                         check=True).stdout
    rows = [line.split("|") for line in out.splitlines() if line.startswith("| `")]
    assert [row[1].strip() for row in rows] == ['`{}`', '`{"num_subset": 300}`'], out
    assert all(float(row[2]) < 5.0 for row in rows), out  # x100: a near-isometric pair
    assert len(output.read_text().splitlines()) == 3  # header + one row per option set
    again = subprocess.run(command, capture_output=True, text=True, timeout=300, env=env,
                           check=True).stdout
    assert "[1/1]" not in again and len(output.read_text().splitlines()) == 3, again


@pytest.mark.slow
def test_show_part_flips_prints_the_isometry_of_the_flipped_rows_and_draws(tmp_path):
    import numpy as np

    from unispec_torch.mesh.synthetic import symmetry_map, synthetic_pair

    (tmp_path / "corres").mkdir()
    mirror = symmetry_map(resolution=1)
    meshes = synthetic_pair(0, resolution=1)
    # a "truth" that puts one side's lower legs on the other side: the right map reads flipped
    # there, and the swapped truth is the less isometric of the two
    vertices = meshes[0].vertices
    leg = (vertices[:, 1] > 0) & (vertices[:, 2] < np.percentile(vertices[:, 2], 15))
    truth = {"a": np.arange(len(vertices)), "b": np.where(leg, mirror, np.arange(len(vertices)))}
    for name, mesh in zip(("a", "b"), meshes):
        mesh.to_trimesh().export(tmp_path / f"{name}.off")
        np.savetxt(tmp_path / "corres" / f"{name}.vts", truth[name] + 1, "%d")
        np.savetxt(tmp_path / "corres" / f"{name}.sym.vts", mirror[truth[name]] + 1, "%d")
    picture = tmp_path / "flips.png"
    env = dict(os.environ, OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "show_part_flips.py"), str(tmp_path), "--pairs", "a:b",
         "--num-samples", "60", "--points", "300", "--output", str(picture)],
        capture_output=True, text=True, timeout=300, env=env, check=True,
    ).stdout
    row = next(line for line in out.splitlines() if line.startswith("| a -> b |")).split("|")
    flipped, reversed_ = int(row[3]), int(row[4])
    found, swapped = (float(x) for x in row[5].split("/"))
    assert flipped >= 2 and reversed_ >= 0, out
    assert found < swapped, out  # the map that keeps the legs where they are is the isometric one
    assert picture.stat().st_size > 10_000
