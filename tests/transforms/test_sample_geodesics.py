"""SampleGeodesics transform: [n, n] and [n, N] geodesics equal to the solver's."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch_geometric.data import Data
from torch_geometric.transforms import Compose

from unispec_torch.errors import ConfigError, MeshError
from unispec_torch.mesh import GeodesicSolver
from unispec_torch.transforms import SampleGeodesics, SamplePoints


def test_both_forms_match_the_solver(mesh, data):
    out = Compose([SamplePoints(25), SampleGeodesics(to="both")])(data)
    n, index = mesh.num_vertices, out.sample_index.numpy()
    assert out.sample_dist.shape == (25, 25) and out.sample_dist.dtype == torch.float32
    assert out.sample_vertex_dist.shape == (25, n)
    assert out.sample_vertex_dist.dtype == torch.float32
    reference = GeodesicSolver(mesh).distances(index)
    np.testing.assert_allclose(out.sample_vertex_dist.numpy(), reference, rtol=1e-5, atol=1e-6)
    among = reference[:, index]
    expected = 0.5 * (among + among.T)
    np.fill_diagonal(expected, 0.0)
    np.testing.assert_allclose(out.sample_dist.numpy(), expected, rtol=1e-5, atol=1e-6)
    assert torch.equal(out.sample_dist, out.sample_dist.T)
    assert float(out.sample_dist.diagonal().abs().max()) == 0.0
    assert float(out.sample_dist.max()) > 0


def test_only_the_requested_form_is_stored(synthetic_mesh, tmp_path):
    from unispec_torch.transforms import mesh_to_data

    data = SamplePoints(10)(mesh_to_data(synthetic_mesh))
    samples = SampleGeodesics(to="samples", cache=tmp_path)(data.clone())
    vertices = SampleGeodesics(to="vertices", cache=tmp_path)(data.clone())
    assert "sample_vertex_dist" not in samples and "sample_dist" not in vertices
    column = vertices.sample_vertex_dist[:, data.sample_index]
    torch.testing.assert_close(samples.sample_dist, 0.5 * (column + column.T) * (1 - torch.eye(10)))


def test_needs_samples():
    with pytest.raises(ConfigError):
        SampleGeodesics(to="everything")
    with pytest.raises(MeshError, match="SamplePoints"):
        SampleGeodesics()(Data(pos=torch.rand(3, 3), face=torch.tensor([[0], [1], [2]])))


def test_fields_of_sample_points_are_not_solved_again(synthetic_mesh, tmp_path, monkeypatch):
    """SamplePoints -> SampleGeodesics: the second transform takes the fields the first one
    computed (no second solve, nothing cached twice), with the same values as a fresh solve."""
    from unispec_torch.transforms import mesh_to_data

    data = SamplePoints(12, cache=tmp_path)(mesh_to_data(synthetic_mesh))
    fresh = GeodesicSolver(synthetic_mesh).distances(data.sample_index.numpy())
    calls = []
    original = GeodesicSolver.distances
    monkeypatch.setattr(
        GeodesicSolver, "distances", lambda self, s: calls.append(s) or original(self, s)
    )
    out = SampleGeodesics(to="vertices", cache=tmp_path)(data)
    assert calls == []
    assert list(tmp_path.rglob("samples-*.npz"))  # one copy, SamplePoints'
    assert not list(tmp_path.rglob("sample_geodesics-*"))
    np.testing.assert_allclose(out.sample_vertex_dist.numpy(), fresh, rtol=1e-5, atol=1e-6)
    # other samples (or another method) are solved as before
    other = data.clone()
    other.sample_index = other.sample_index[:5]
    SampleGeodesics(to="vertices")(other)
    assert len(calls) == 1
