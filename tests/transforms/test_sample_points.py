"""SamplePoints transform: the mesh samplers' indices, int64, cached."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from unispec_torch.errors import ConfigError, SamplingError
from unispec_torch.mesh import farthest_point_sampling, importance_sampling
from unispec_torch.transforms import SamplePoints, mesh_to_data


def test_fps_matches_the_mesh_sampler(mesh, data):
    out = SamplePoints(40)(data)
    assert out.sample_index.shape == (40,) and out.sample_index.dtype == torch.int64
    assert len(set(out.sample_index.tolist())) == 40
    expected, _ = farthest_point_sampling(mesh, 40)
    np.testing.assert_array_equal(out.sample_index.numpy(), expected)


def test_importance_sampling_and_the_cache(synthetic_mesh, tmp_path):
    transform = SamplePoints(30, method="importance", seed=3, cache=tmp_path)
    out = transform(mesh_to_data(synthetic_mesh))
    expected, _ = importance_sampling(synthetic_mesh, 30, seed=3)
    np.testing.assert_array_equal(out.sample_index.numpy(), expected)
    files = sorted(p for p in tmp_path.rglob("*") if p.is_file())
    assert files, "nothing was written to the cache"
    again = SamplePoints(30, method="importance", seed=3, cache=tmp_path)(
        mesh_to_data(synthetic_mesh)
    )
    assert torch.equal(again.sample_index, out.sample_index)
    assert sorted(p for p in tmp_path.rglob("*") if p.is_file()) == files


def test_bad_requests(synthetic_mesh):
    with pytest.raises(ConfigError):
        SamplePoints(0)
    with pytest.raises(ConfigError):
        SamplePoints(10, method="uniform")
    with pytest.raises(SamplingError, match=f"{synthetic_mesh.num_vertices} vertices"):
        SamplePoints(synthetic_mesh.num_vertices + 1)(mesh_to_data(synthetic_mesh))
