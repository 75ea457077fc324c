"""Parallel, resumable preprocessing: process half, kill -9, restart, only the rest is computed."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from unispec_torch.data.preprocess import preprocess_collection, result_path
from unispec_torch.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
NUM_MESHES = 6


class RecordProcess:
    """Picklable transform: stores the worker's pid and a value computed from the mesh."""

    def __call__(self, data):
        data.worker_pid = os.getpid()
        data.centroid = data.pos.mean(0)
        return data


def _sources():
    from unispec_torch.mesh.synthetic import articulated_shape, random_pose

    return {
        f"pose{i}": articulated_shape(random_pose(i), resolution=0) for i in range(NUM_MESHES)
    }


KILLER = textwrap.dedent(
    """
    import os, signal, sys
    sys.path.insert(0, {repo!r})
    from tests.data.test_preprocess import RecordProcess, _sources
    from unispec_torch.data.preprocess import preprocess_collection
    done = []
    def on_done(key):
        done.append(key)
        if len(done) == {half}:
            os.kill(os.getpid(), signal.SIGKILL)  # interrupted: no clean-up runs
    preprocess_collection(_sources(), RecordProcess(), {out!r}, progress=False, on_done=on_done)
    """
)


@pytest.mark.slow  # worker processes: mostly interpreter start-up
def test_resume_after_kill_computes_only_the_rest(tmp_path):
    out = tmp_path / "processed"
    half = NUM_MESHES // 2
    script = KILLER.format(repo=str(REPO), half=half, out=str(out))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", script], env=env, timeout=120)
    assert proc.returncode == -9  # killed
    finished = sorted(p.stem for p in out.glob("*.pt"))
    assert len(finished) == half
    assert not list(out.glob(".*.tmp"))  # results were written atomically
    stamps = {k: result_path(out, k).stat().st_mtime_ns for k in finished}

    sources = _sources()
    report = preprocess_collection(
        sources, RecordProcess(), out, num_workers=2, progress=False
    )
    assert sorted(report.skipped) == finished
    assert sorted(report.computed) == sorted(set(sources) - set(finished))
    assert {k: result_path(out, k).stat().st_mtime_ns for k in finished} == stamps
    pids = set()
    for key, mesh in sources.items():
        data = torch.load(report.paths[key], weights_only=False)
        assert data.key == key
        torch.testing.assert_close(data.centroid, torch.tensor(mesh.vertices).float().mean(0))
        if key in report.computed:
            pids.add(data.worker_pid)
    assert os.getpid() not in pids  # the second half ran in worker processes
    again = preprocess_collection(sources, RecordProcess(), out, progress=False)
    assert again.computed == [] and sorted(again.skipped) == sorted(sources)


def test_bad_keys_and_workers_are_rejected(tmp_path):
    with pytest.raises(ConfigError, match="key"):
        preprocess_collection({"a/b": None}, None, tmp_path, progress=False)
    with pytest.raises(ConfigError, match="duplicated"):
        preprocess_collection([("a", None), ("a", None)], None, tmp_path, progress=False)
    with pytest.raises(ConfigError, match="num_workers"):
        preprocess_collection({}, None, tmp_path, num_workers=-1, progress=False)
