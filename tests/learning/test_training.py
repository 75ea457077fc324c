"""Training helpers and the training script's quick mode (resume, DDP with 2 processes)."""

from __future__ import annotations

import contextlib
import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from unispec_torch.learning.model import LearnedCorrespondence, load_model
from unispec_torch.learning.training import random_pairs, train_step, validate

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "train_features.py"


def test_train_step_updates_the_network(pair_records):
    torch.manual_seed(0)
    records = {r.name + str(i): r for i, r in enumerate(pair_records)}
    model = LearnedCorrespondence(out_channels=6, width=8, num_blocks=1, num_eigenpairs=16,
                                  num_energies=8)
    before = model.network.output.weight.detach().clone()
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for loss in ("supervised", "unsupervised"):
        pairs = random_pairs(list(records), 2, np.random.default_rng(0))
        value, seconds = train_step(model, opt, records, pairs, loss=loss)
        assert np.isfinite(value) and value > 0 and seconds > 0
    assert not torch.allclose(before, model.network.output.weight)


def test_point_loss_step_trains_per_vertex_features(pair_records):
    from unispec_torch.errors import TensorError
    from unispec_torch.learning.evaluation import DistanceTable

    torch.manual_seed(0)
    records = {f"pose{i}": r for i, r in enumerate(pair_records)}
    candidates = np.arange(0, len(pair_records[0].points), 4)
    tables = {n: DistanceTable(r.mesh, r.points[candidates]) for n, r in records.items()}
    model = LearnedCorrespondence(out_channels=6, width=8, num_blocks=1, num_eigenpairs=16,
                                  num_energies=8, layer="softmax")
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    pairs = [("pose0", "pose1"), ("pose1", "pose0")]
    values = [train_step(model, opt, records, pairs, loss="points", tables=tables,
                         num_points=30, candidates=candidates, rng=np.random.default_rng(0))[0]
              for _ in range(6)]  # the same points every step: the losses compare
    assert all(np.isfinite(values)) and values[-1] < values[0]
    with pytest.raises(TensorError, match="needs tables"):
        train_step(model, opt, records, pairs, loss="points")
    with pytest.raises(TensorError, match="num_points"):
        train_step(model, opt, records, pairs, loss="points", tables=tables, num_points=0,
                   candidates=candidates)
    with pytest.raises(TensorError, match="candidates must be"):
        train_step(model, opt, records, pairs, loss="points", tables=tables,
                   candidates=candidates + 10**6)
    with pytest.raises(TensorError, match="auxiliary"):
        train_step(model, opt, records, pairs, loss="points", tables=tables,
                   candidates=candidates, auxiliary=0.5)
    with pytest.raises(TensorError, match="no distance table for pose1$"):
        train_step(model, opt, records, pairs, loss="points", tables={"pose0": tables["pose0"]},
                   candidates=candidates)


def test_validate_scores_learned_and_hks(pair_records):
    from unispec_torch.learning.evaluation import DistanceTable, scored_points

    s, t = pair_records
    records = {"s": s, "t": t}
    model = LearnedCorrespondence(out_channels=6, width=8, num_blocks=1, num_eigenpairs=16,
                                  num_energies=8)
    rows = validate(model, records, [("s", "t")],
                    {"t": DistanceTable(t.mesh, scored_points(t, 4))}, hks=True, stride=4)
    assert 0 <= rows[0]["mean"] < 1 and 0 <= rows[0]["hks_mean"] < 1


def run_script(*args, out, timeout=240):
    """The script's stdout; its whole process group (the DDP workers too) is killed when it
    overruns, so that a hang fails this test and leaves no orphans."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MPLBACKEND="Agg",
               PYTHONPATH=str(SCRIPT.parents[1]))
    command = [sys.executable, str(SCRIPT), "--quick", "--no-progress", "--out", str(out),
               "--cache", str(out.parent / "cache"), "--epochs", "1", "--steps-per-epoch", "2",
               *args]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=env, start_new_session=True)
    try:
        stdout, stderr = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):  # it may end right at the time-out
            os.killpg(process.pid, signal.SIGKILL)
        stdout, stderr = process.communicate()
        pytest.fail(f"train_features.py {' '.join(args)} overran {timeout} s:\n{stdout}\n{stderr}")
    assert process.returncode == 0, f"exit {process.returncode}:\n{stdout}\n{stderr}"
    return stdout


@pytest.mark.slow
def test_quick_ddp_run_then_resume(tmp_path):
    out = tmp_path / "run"
    printed = run_script("--workers", "2", out=out)  # DDP: 2 processes, gloo
    assert "2 ranks agree on the weights" in printed, printed
    printed = run_script("--resume", "--epochs", "2", "--export", str(tmp_path / "m.pt"), out=out)
    assert "resumed after epoch 1" in printed
    with open(out / "curve.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["epoch"]) for r in rows] == [0, 1, 2]
    assert all(0 < float(r["val_mean"]) < 1 for r in rows)
    assert (out / "curve.png").stat().st_size > 5_000
    assert load_model(tmp_path / "m.pt").config["width"] == 16


def test_quick_point_loss_run_from_a_checkpoint(tmp_path):
    first = run_script("--export", str(tmp_path / "m.pt"), out=tmp_path / "a")
    assert "best: epoch 1" in first
    printed = run_script("--loss", "points", "--points", "40", "--point-stride", "3",
                         "--init", str(tmp_path / "m.pt"), out=tmp_path / "b")
    assert "epoch 0: from m.pt" in printed, printed
    with open(tmp_path / "b" / "curve.csv") as f:
        rows = list(csv.DictReader(f))
    assert float(rows[1]["loss"]) > 0 and float(rows[1]["seconds"]) > 0
