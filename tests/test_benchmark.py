"""benchmark.run_benchmark on a tiny synthetic collection: CSV rows, resume, summary, workers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from unispec_torch.benchmark import (
    CATASTROPHIC,
    curves_of,
    format_summary,
    read_results,
    run_benchmark,
    summarize_results,
)
from unispec_torch.data.collection import ShapeCollection

OPTIONS = {"num_samples": 40, "num_eigenpairs": 30, "spectral_size": 20}


@pytest.fixture(scope="module")
def collection(tmp_path_factory):
    from unispec_torch.mesh.synthetic import articulated_shape, random_pose

    root = tmp_path_factory.mktemp("animals")
    for i in range(2):
        mesh = articulated_shape(random_pose(np.random.default_rng(i)), resolution=0)
        mesh.to_trimesh().export(root / f"animal{i}.off")
    return ShapeCollection(root, ground_truth="identity")


def test_rows_resume_and_summary(tmp_path, collection):
    output = tmp_path / "results.csv"
    seen = []
    rows, curves = run_benchmark(
        collection, output, overrides=OPTIONS, progress=False, on_score=seen.append
    )
    assert len(rows) == len(collection) == 2 and len(seen) == 2
    for row in rows:
        assert row["status"] == "ok"
        assert 0 <= row["mean_error"] < CATASTROPHIC  # two poses of one animal
        assert 0 < row["auc"] <= 1 and 0 <= row["flip_rate"] <= 1 or math.isnan(row["flip_rate"])
        assert 0.5 < row["curvature_agreement"] <= 1.0
        assert 0.6 < row["orientation"] <= 1.0  # the final map keeps the surface orientation
        # the sample-level map is scored too; the dense map refines it
        assert row["mean_error"] < row["coarse_error"] < CATASTROPHIC
        assert 0 < row["dense_stray"] < 1.0 and not row["doubtful"]  # close to the samples
        assert row["relandmarked"] == 0  # nothing reversed to repair on two poses of one animal
    assert set(curves) == {"animal0->animal1", "animal1->animal0"}
    assert all(curve.shape == (101,) for curve in curves.values())
    # resumed: nothing left to do, the CSV keeps its rows
    again, curves_again = run_benchmark(collection, output, overrides=OPTIONS, progress=False)
    assert len(again) == 2 and curves_again == {}
    stored = curves_of(again)  # the CSV keeps every pair's PCK curve
    assert set(stored) == set(curves)
    for name, curve in curves.items():
        np.testing.assert_allclose(stored[name], curve, atol=1e-4)
    summary = summarize_results(again)
    assert summary["pairs"] == 2 and summary["failed"] == 0 and summary["catastrophic"] == 0
    assert summary["worst"][1] == max(row["mean_error"] for row in again)
    assert "2 pairs (0 failed)" in format_summary(summary)
    assert summary["worse_than_coarse"] == 0 and "sample-level map" in format_summary(summary)
    assert summary["relandmarked"] == 0 and "reversed regions' matches on 0" in format_summary(
        summary
    )
    assert all(isinstance(row["relandmarked"], int) for row in again)


def test_errors_become_rows(tmp_path, collection):
    output = tmp_path / "results.csv"
    rows, _ = run_benchmark(
        collection, output, overrides={**OPTIONS, "num_samples": 100000}, progress=False
    )
    assert all(row["status"].startswith("error: SamplingError") for row in rows)
    assert summarize_results(rows)["failed"] == 2
    assert read_results(tmp_path / "missing.csv") == []


@pytest.mark.slow  # spawns worker processes (interpreter and torch start-up)
def test_two_workers_give_the_same_rows(tmp_path, collection):
    one, _ = run_benchmark(collection, tmp_path / "one.csv", overrides=OPTIONS, progress=False)
    two, _ = run_benchmark(
        collection, tmp_path / "two.csv", overrides=OPTIONS, workers=2, progress=False
    )
    key = lambda rows: sorted((r["source"], r["target"], r["mean_error"]) for r in rows)  # noqa: E731
    assert key(one) == key(two)


def test_a_straying_dense_map_makes_the_row_doubtful(tmp_path, collection):
    """``doubt_dense_stray`` below every map's stray: each row is doubtful, with the stray."""
    from unispec_torch.errors import DoubtfulMatchWarning

    with pytest.warns(DoubtfulMatchWarning, match="strays"):
        rows, _ = run_benchmark(
            collection, tmp_path / "r.csv", overrides={**OPTIONS, "doubt_dense_stray": 1e-3},
            progress=False,
        )
    assert all(row["doubtful"] and row["dense_stray"] > 1e-3 for row in rows)


def test_resuming_an_older_file_says_which_columns_it_lacks(tmp_path, collection):
    """A CSV written before ``dense_stray`` existed: resumed in its own columns, with a warning."""
    import csv

    from unispec_torch.benchmark import CSV_FIELDS
    from unispec_torch.errors import UnispecWarning

    output = tmp_path / "old.csv"
    old_fields = [name for name in CSV_FIELDS if name != "dense_stray"]
    with open(output, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=old_fields)
        writer.writeheader()
        for pair in collection:  # every pair done: nothing is matched again
            writer.writerow({"source": pair.source, "target": pair.target, "status": "ok"})
    with pytest.warns(UnispecWarning, match="no column dense_stray"):
        rows, curves = run_benchmark(collection, output, overrides=OPTIONS, progress=False)
    assert len(rows) == 2 and curves == {} and all(math.isnan(r["dense_stray"]) for r in rows)
