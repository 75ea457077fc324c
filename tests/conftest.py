"""Shared fixtures: the real meshes in ``../shared/data`` (skipped cleanly when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

# One torch thread for the whole suite: on 2 cores, two torch threads next to BLAS threads and
# the DDP / worker-process tests made the layers 10-20x slower (threads spinning for a core).
torch.set_num_threads(1)

REPO_ROOT = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path | None:
    env = os.environ.get("UNISPEC_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(REPO_ROOT.parent / "shared" / "data")
    for path in candidates:
        if (path / "tosca").is_dir():
            return path
    return None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Folder holding ``tosca/`` and ``camel_gallop/``; skips the test when missing."""
    path = shared_data_dir()
    if path is None:
        pytest.skip("../shared/data is not available")
    return path
