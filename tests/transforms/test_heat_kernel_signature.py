"""HeatKernelSignature transform: equals the functional op and the formula."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch_geometric.data import Data
from torch_geometric.transforms import Compose

from unispec_torch.errors import MeshError
from unispec_torch.functional import heat_kernel_signature, hks_times
from unispec_torch.transforms import ComputeOperators, HeatKernelSignature


def test_matches_the_functional_op_and_the_formula(mesh, data):
    out = Compose([ComputeOperators(k=30), HeatKernelSignature(num_times=8)])(data)
    n = mesh.num_vertices
    assert out.hks.shape == (n, 8) and out.hks.dtype == torch.float32
    assert out.hks_times.shape == (8,)
    evals, evecs = out.evals.double()[None], out.evecs.double()[None]
    times = hks_times(evals, 8)
    torch.testing.assert_close(out.hks_times, times[0].float())
    expected = heat_kernel_signature(evals, evecs, times, scaled=True)[0]
    torch.testing.assert_close(out.hks.double(), expected, rtol=1e-5, atol=0)
    # the formula, in numpy: sum_k exp(-lambda_k t) phi_k^2 / sum_k exp(-lambda_k t)
    lam, phi, t = evals[0].numpy(), evecs[0].numpy(), times[0].numpy()
    decay = np.exp(-lam[:, None] * t[None])
    np.testing.assert_allclose(out.hks.numpy(), (phi**2 @ decay) / decay.sum(0), rtol=1e-4)


def test_fixed_times_unscaled_and_log(synthetic_mesh):
    from unispec_torch.transforms import mesh_to_data

    data = ComputeOperators(k=20)(mesh_to_data(synthetic_mesh))
    times = torch.tensor([0.01, 0.1])
    raw = HeatKernelSignature(times=times, scaled=False)(data.clone()).hks
    logged = HeatKernelSignature(times=times, scaled=False, log=True)(data.clone()).hks
    torch.testing.assert_close(logged, raw.log(), rtol=1e-5, atol=1e-5)
    phi = data.evecs.double()
    expected = (phi**2) @ torch.exp(-data.evals.double()[:, None] * times.double()[None])
    torch.testing.assert_close(raw.double(), expected, rtol=1e-5, atol=0)


def test_needs_the_operators():
    with pytest.raises(MeshError, match="ComputeOperators"):
        HeatKernelSignature()(Data(pos=torch.rand(3, 3)))
