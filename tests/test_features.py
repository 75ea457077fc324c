"""The learned feature network: spectral diffusion, normalisation, loss, training steps."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch_geometric.transforms import Compose

from unispec_torch.data import collate_pairs
from unispec_torch.data.synthetic import SyntheticPairs
from unispec_torch.errors import TensorError
from unispec_torch.features import (
    LearnedFeatureCorrespondence,
    SpectralFeatureNet,
    correspondence_loss,
    expected_geodesic_error,
    spectral_diffusion,
    standardize_per_shape,
)
from unispec_torch.functional import heat_kernel_signature
from unispec_torch.nn import UnifiedSpectralCorrespondence
from unispec_torch.transforms import (
    ComputeOperators,
    HeatKernelSignature,
    SampleGeodesics,
    SamplePoints,
    mesh_to_data,
)


def _operators(mesh, k=30, scale=1.0):
    data = mesh_to_data(mesh)
    data.pos = data.pos * scale
    data = ComputeOperators(k=k)(data)
    return data.evals[None].double(), data.evecs[None].double(), data.mass[None].double()


@pytest.fixture(scope="module")
def synthetic_mesh():
    from unispec_torch.mesh.synthetic import articulated_shape

    return articulated_shape(resolution=0)


@pytest.fixture(scope="module")
def camel_operators(shared_data):
    import warnings

    from unispec_torch.mesh import load_mesh

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mesh = load_mesh(shared_data / "camel_gallop" / "camel-gallop-01.off")
    return _operators(mesh, k=30)


def test_diffusion_matches_the_formula_and_keeps_constants(synthetic_mesh):
    evals, evecs, mass = _operators(synthetic_mesh)
    x = torch.randn(1, evecs.shape[1], 3, dtype=torch.float64)
    times = torch.tensor([1e-3, 1e-2, 1e-1], dtype=torch.float64)
    out = spectral_diffusion(x, evals, evecs, mass, times)
    phi, lam, m, area = evecs[0].numpy(), evals[0].numpy(), mass[0].numpy(), mass.sum().item()
    for c, t in enumerate(times.tolist()):
        expected = phi @ (np.exp(-lam * t * area) * (phi.T @ (m * x[0, :, c].numpy())))
        np.testing.assert_allclose(out[0, :, c].numpy(), expected, rtol=1e-10, atol=1e-12)
    ones = torch.ones(1, evecs.shape[1], 3, dtype=torch.float64)
    torch.testing.assert_close(spectral_diffusion(ones, evals, evecs, mass, times), ones)
    # a semigroup: diffusing for t1 then t2 is diffusing for t1 + t2
    t1 = torch.full((3,), 0.01, dtype=torch.float64)
    t2 = torch.full((3,), 0.03, dtype=torch.float64)
    once = spectral_diffusion(x, evals, evecs, mass, t1)
    twice = spectral_diffusion(once, evals, evecs, mass, t2)
    torch.testing.assert_close(twice, spectral_diffusion(x, evals, evecs, mass, t1 + t2))


def test_diffusion_and_network_are_scale_invariant(synthetic_mesh):
    small = _operators(synthetic_mesh, scale=1.0)
    large = _operators(synthetic_mesh, scale=7.0)
    torch.manual_seed(0)
    net = SpectralFeatureNet(in_channels=4, width=8, out_channels=5).double()
    hks = [heat_kernel_signature(ev, ph, num_times=4) for ev, ph, _ in (small, large)]
    # times from each spectrum, log input standardised per shape: the scale cancels
    a = net(hks[0], *small)
    b = net(hks[1], *large)
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_standardize_per_shape_ignores_padding():
    x = torch.randn(2, 6, 3, dtype=torch.float64)
    mass = torch.tensor([[1.0, 2, 1, 1, 0, 0], [1, 1, 1, 1, 1, 1]], dtype=torch.float64)
    out = standardize_per_shape(x, mass)
    w = mass / mass.sum(-1, keepdim=True)
    torch.testing.assert_close((w[..., None] * out).sum(1), torch.zeros(2, 3, dtype=torch.float64))
    var = (w[..., None] * out**2).sum(1)
    torch.testing.assert_close(var, torch.ones(2, 3, dtype=torch.float64), rtol=1e-4, atol=0)
    assert float(out[0, 4:].abs().sum()) == 0.0
    x_changed = x.clone()
    x_changed[0, 4:] = 1e6
    torch.testing.assert_close(standardize_per_shape(x_changed, mass), out)


def test_network_on_a_real_mesh(camel_operators):
    evals, evecs, mass = camel_operators
    hks = (evecs[..., :16] ** 2 + 1e-4).float()
    net = SpectralFeatureNet()
    out = net(hks, evals.float(), evecs.float(), mass.float())
    assert out.shape == (1, evecs.shape[1], 16) and bool(torch.isfinite(out).all())
    out.square().mean().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())
    with pytest.raises(TensorError, match="positive"):
        net(-hks, evals.float(), evecs.float(), mass.float())
    with pytest.raises(TensorError, match="evecs"):
        net(hks, evals.float(), evecs.float()[:, :-1], mass.float())


@pytest.fixture(scope="module")
def batch():
    pre = Compose([ComputeOperators(k=20), HeatKernelSignature(8),
                   SamplePoints(24, start="random", seed=None), SampleGeodesics("both")])
    pairs = SyntheticPairs(2, resolution=0, pre_transform=pre)
    return collate_pairs([pairs[0], pairs[1]])


def test_loss_is_the_expected_error_and_mirror_tolerant(batch):
    dist, mask = batch.ground_truth_distances()
    sym_dist, _ = batch.ground_truth_distances(mirrored=True)
    scale = batch.target_diameter()
    best = dist.masked_fill(~batch.target.sample_mask[:, None, :], float("inf")).argmin(-1)
    perfect = torch.nn.functional.one_hot(best, dist.shape[-1]).float()
    expected = (dist.gather(2, best[..., None])[..., 0] / scale[:, None])[mask].mean()
    torch.testing.assert_close(expected_geodesic_error(perfect, dist, mask, scale), expected)

    class Result:
        soft = perfect

    assert float(correspondence_loss(Result, batch)) == pytest.approx(float(expected), rel=1e-5)
    # the mirror image of the perfect map costs a lot plainly, nothing more with symmetric=True
    mirrored = sym_dist.masked_fill(~batch.target.sample_mask[:, None, :], float("inf")).argmin(-1)
    Result.soft = torch.nn.functional.one_hot(mirrored, dist.shape[-1]).float()
    plain = float(correspondence_loss(Result, batch))
    tolerant = float(correspondence_loss(Result, batch, symmetric=True))
    assert plain > 3 * float(expected) and tolerant < 1.5 * float(expected) + 1e-3


def test_training_steps_lower_the_loss(batch):
    torch.manual_seed(0)
    model = LearnedFeatureCorrespondence(
        SpectralFeatureNet(in_channels=8, width=16, out_channels=8),
        UnifiedSpectralCorrespondence(dim=8, hard=False, temperature=0.1),
    )
    # lr 3e-3 as in the DDP test: the loss through the eigen-decomposition is jagged, and at
    # 1e-2 Adam's first steps overshoot it (measured: 0.153 -> 0.176)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(10):
        loss = correspondence_loss(model(batch), batch, symmetric=True)
        optimizer.zero_grad()
        loss.backward()
        assert all(torch.isfinite(p.grad).all() for p in model.parameters())
        optimizer.step()
        losses.append(loss.item())
    assert np.isfinite(losses).all()
    assert min(losses[-5:]) < losses[0]


def test_anchor_field_is_gathered_from_the_sample_tables(batch):
    side = batch.source
    # pretend the first three samples are anchors on both sides (identity ground truth)
    side.anchor_index = side.sample_index[:, :3].clone()
    side.anchor_mask = torch.ones_like(side.anchor_index, dtype=torch.bool)
    field = LearnedFeatureCorrespondence.anchor_field(side)
    d_max = side.sample_dist.flatten(1).amax(-1)
    expected = side.sample_dist[:, :, :3] / d_max[:, None, None]
    for b in range(batch.batch_size):
        for a in range(3):
            column = side.sample_vertex_dist[b, :, int(side.anchor_index[b, a])] / d_max[b]
            torch.testing.assert_close(field[b, :, a], column * side.sample_mask[b])
    # heat-method distances are symmetrised in sample_dist, not in the [n, N] table
    torch.testing.assert_close(field * side.sample_mask[..., None], expected, atol=4e-2, rtol=0)
    side.anchor_index = side.anchor_mask = None
