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
