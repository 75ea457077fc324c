"""Tests of the command line (python -m unispec_torch match | demo)."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from unispec_torch._threads import usable_cores
from unispec_torch.cli import main
from unispec_torch.mesh.synthetic import symmetry_map, synthetic_pair


@pytest.fixture(scope="module")
def pair_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pair")
    source, target = synthetic_pair(0)
    paths = []
    for mesh, name in ((source, "source.off"), (target, "target.off")):
        path = folder / name
        trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(path)
        paths.append(str(path))
    sym = folder / "synthetic.sym"
    np.savetxt(sym, symmetry_map() + 1, fmt="%d")  # 1-based like TOSCA
    return paths[0], paths[1], str(sym), folder


def test_match_writes_the_npz_and_reports_errors(pair_files, capsys):
    source, target, sym, folder = pair_files
    out = folder / "out.npz"
    code = main(
        [
            "match",
            source,
            target,
            "--num-samples",
            "60",
            "--seed",
            "0",
            "--output",
            str(out),
            "--ground-truth",
            "identity",
            "--symmetry",
            sym,
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0, printed
    data = np.load(out)
    assert data["source_samples"].dtype == np.int64 and data["source_samples"].shape == (60,)
    assert data["target_samples"].shape == (60,)
    assert data["matches"].dtype == np.int64 and data["matches"].shape == (60,)
    assert data["soft"].dtype == np.float32 and data["soft"].shape == (60, 60)
    n_target = trimesh.load(target, process=False).vertices.shape[0]
    assert np.all((data["matches"] >= -1) & (data["matches"] < n_target))
    d_avg = float(re.search(r"D_avg (\S+)\s+D_max", printed).group(1))
    assert d_avg < 0.05, printed
    assert "flip rate" in printed and "matched" in printed


def test_missing_file_exits_2(tmp_path, capsys):
    code = main(
        [
            "match",
            str(tmp_path / "nope.off"),
            str(tmp_path / "nope.off"),
            "--output",
            str(tmp_path / "o.npz"),
        ]
    )
    assert code == 2
    assert "not found" in capsys.readouterr().err


def test_bad_file_exits_2(tmp_path, pair_files, capsys):
    garbage = tmp_path / "garbage.off"
    garbage.write_text("OFF\n3 1 0\n0 0 0\nnot a number\n")
    code = main(["match", str(garbage), pair_files[1], "--output", str(tmp_path / "o.npz")])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and len(err) > 10


def test_bad_arguments_exit_2(tmp_path, pair_files, capsys):
    source, target, _, _ = pair_files
    assert main(["match", source, target, "--output", str(tmp_path / "o.txt")]) == 2
    assert ".npz" in capsys.readouterr().err
    assert main(["match", source, target]) == 2  # --output missing
    assert "required" in capsys.readouterr().err
    assert (
        main(
            [
                "match",
                source,
                target,
                "--output",
                str(tmp_path / "o.npz"),
                "--ground-truth",
                str(tmp_path / "missing.txt"),
            ]
        )
        == 2
    )
    assert "does not exist" in capsys.readouterr().err


def test_demo_writes_a_picture(tmp_path):
    # through the real entry point: `python -m unispec_torch` must return the exit code
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "unispec_torch",
            "demo",
            "--output",
            str(tmp_path),
            "--num-samples",
            "60",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "demo.png").stat().st_size > 10_000
    assert "D_avg" in proc.stdout


@pytest.mark.parametrize("flag", [[], ["--spectral-dense"]])
def test_spectral_dense_reaches_the_matcher_and_the_benchmark(pair_files, monkeypatch, flag):
    # match and benchmark: --spectral-dense is dense_descriptors=None, else the default's
    import unispec_torch.benchmark as benchmark
    import unispec_torch.matching as matching

    source, target, _, folder = pair_files
    configs = []

    class Stop(Exception):
        pass

    class Spy(matching.ShapeMatcher):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            configs.append(self.config.dense_descriptors)
            raise Stop

    monkeypatch.setattr(matching, "ShapeMatcher", Spy)
    with pytest.raises(Stop):
        main(["match", source, target, "-o", str(folder / "spy.npz"), "--dense", *flag])

    def fake_run(collection, output, *, overrides, **kwargs):
        configs.append(overrides.get("dense_descriptors", "learned"))
        raise Stop

    monkeypatch.setattr(benchmark, "run_benchmark", fake_run)
    collection = folder / "collection"
    collection.mkdir(exist_ok=True)
    for name, path in (("animal0.off", source), ("animal1.off", target)):
        (collection / name).write_bytes(open(path, "rb").read())
    with pytest.raises(Stop):
        main(["benchmark", str(collection), "--output", str(folder / "spy.csv"), *flag])
    expected = None if flag else "learned"
    assert configs == [expected, expected]


@pytest.mark.parametrize(
    "flag, expected", [([], usable_cores()), (["--dense-threads", "1"], 1)]
)
def test_dense_step_runs_on_the_dense_threads(pair_files, monkeypatch, flag, expected):
    # one pair: the dense step's matrix products take every core unless told otherwise, and
    # the matcher's own stages keep --threads
    import torch

    import unispec_torch.dense as dense

    source, target, _, folder = pair_files
    seen = []

    class Stop(Exception):
        pass

    def spy(result, **kwargs):
        seen.append(torch.get_num_threads())
        assert result.config.anchor_threads == usable_cores()  # the polish's moves too
        assert result.config.speculate_relaxed == (usable_cores() >= 2)
        raise Stop

    monkeypatch.setattr(dense, "dense_match", spy)
    before = torch.get_num_threads()
    with pytest.raises(Stop):
        main(["match", source, target, "--num-samples", "60", "-o", str(folder / "t.npz"),
              "--dense", *flag])
    assert seen == [expected]
    assert torch.get_num_threads() == before


def test_bad_dense_threads_exit_2(pair_files, capsys):
    source, target, _, folder = pair_files
    out = str(folder / "b.npz")
    assert main(["match", source, target, "-o", out, "--dense", "--dense-threads", "0"]) == 2
    assert "--dense-threads must be >= 1" in capsys.readouterr().err
    assert main(["match", source, target, "-o", out, "--dense-threads", "2"]) == 2
    assert "--dense-threads needs --dense" in capsys.readouterr().err
