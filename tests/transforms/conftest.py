"""Fixtures for the transform tests: the embedded synthetic shape and one shared real mesh."""

from __future__ import annotations

import pytest

from unispec_torch.transforms import mesh_to_data


@pytest.fixture(scope="module")
def synthetic_mesh():
    from unispec_torch.mesh.synthetic import articulated_shape

    return articulated_shape(resolution=1)  # about 1K vertices


@pytest.fixture(scope="module")
def camel_mesh(shared_data):
    """camel-gallop-01 (about 5K vertices, non-manifold edges, a duplicated face)."""
    import warnings

    from unispec_torch.mesh import load_mesh

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_mesh(shared_data / "camel_gallop" / "camel-gallop-01.off")


@pytest.fixture(params=["synthetic", "camel"], scope="module")
def mesh(request):
    """Each test runs on the synthetic shape and on the real camel frame."""
    return request.getfixturevalue(f"{request.param}_mesh")


@pytest.fixture
def data(mesh):
    return mesh_to_data(mesh)
