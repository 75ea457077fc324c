"""Tests of :mod:`unispec_torch.matching.config`: presets, validation, documented defaults."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from unispec_torch.errors import ConfigError
from unispec_torch.matching import PRESETS, MatcherConfig, ShapeMatcher

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results.md"


def test_presets_and_config_validation():
    paper = ShapeMatcher("paper").config
    assert (paper.spatial_weight, paper.sigma, paper.signature_weight) == (0.005, 0.005, 1.0)
    assert ShapeMatcher().config == MatcherConfig(**PRESETS["default"])
    assert ShapeMatcher(dim=7).config.dim == 7
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper.dim = 3
    with pytest.raises(ConfigError, match="unknown preset"):
        ShapeMatcher("fast")
    with pytest.raises(ConfigError, match="unknown matcher option"):
        ShapeMatcher(num_sample=10)
    with pytest.raises(ConfigError, match="assignment"):
        ShapeMatcher(assignment="greedy")
    with pytest.raises(ConfigError, match="spatial_weight"):
        ShapeMatcher(spatial_weight=-1.0)
    with pytest.raises(ConfigError, match="assignment_orientation_weight"):
        ShapeMatcher(assignment_orientation_weight=float("nan"))
    with pytest.raises(ConfigError, match="family_curvature_scale"):
        ShapeMatcher(family_curvature_scale=0.0)
    assert ShapeMatcher(family_curvature_scale=None).config.family_curvature_scale is None
    for bad in (
        dict(spectral_size=0),
        dict(spectral_subset=2.5),
        dict(pre_refine_passes=-1),
        dict(family_queries=0),
        dict(sinkhorn_iterations=0),
    ):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            ShapeMatcher(**bad)
    with pytest.raises(ConfigError, match="consensus_tolerance"):
        ShapeMatcher(consensus_tolerance=0.0)
    assert ShapeMatcher(consensus_tolerance=None).config.consensus_tolerance is None
    assert not ShapeMatcher("paper").config.refine  # no refinement, no spectral consensus


def test_every_default_is_justified_in_the_results():
    """Each MatcherConfig field has a row (its default and why) in docs/results.md's section
    "Why the defaults", where the evidence moved from code."""
    text = RESULTS.read_text()
    section = text.split("## Why the defaults", 1)[1].split("\n## ", 1)[0]
    rows = dict(re.findall(r"^\| `(\w+)` \| ([^|]+) \|", section, flags=re.M))
    fields = {f.name: f.default for f in dataclasses.fields(MatcherConfig)}
    assert set(rows) == set(fields)
    for name, default in fields.items():
        shown = rows[name].strip()
        assert shown.split()[0].strip("`").strip('"') == str(default), (name, shown, default)


def test_sinkhorn_iterations_reach_the_soft_matrix():
    import warnings

    from unispec_torch.errors import ConvergenceWarning
    from unispec_torch.mesh.synthetic import synthetic_pair

    pair = synthetic_pair(0, resolution=1)
    with pytest.warns(ConvergenceWarning, match="did not converge in 1 iterations"):
        ShapeMatcher(num_samples=60, sinkhorn_iterations=1).match(*pair)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        result = ShapeMatcher(num_samples=60).match(*pair)
    np.testing.assert_allclose(result.soft.sum(1), 1.0, atol=1e-2)
