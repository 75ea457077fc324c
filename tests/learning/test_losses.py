"""Losses on the soft map: zero at the truth, positive off it, shape errors that say why."""

from __future__ import annotations

import pytest
import torch

from unispec_torch.errors import TensorError
from unispec_torch.learning.losses import (
    distortion_loss,
    ground_truth_indices,
    supervised_loss,
)
from unispec_torch.learning.shapes import collate_shapes


def test_identity_map_of_a_shape_to_itself_costs_nothing(pair_records):
    source = target = collate_shapes(pair_records[:1])
    n = source.sample_mask.shape[1]
    perfect = torch.eye(n)[None]
    assert float(supervised_loss(perfect, source, target)) < 1e-6
    assert float(distortion_loss(perfect, source, target)) < 1e-6
    shuffled = perfect[:, torch.randperm(n, generator=torch.Generator().manual_seed(0))]
    assert float(supervised_loss(shuffled, source, target)) > 0.05
    assert float(distortion_loss(shuffled, source, target)) > 0.05


def test_ground_truth_goes_through_the_template(pair_records):
    source, target = collate_shapes(pair_records[:1]), collate_shapes(pair_records[1:])
    index, mask = ground_truth_indices(source, target)
    assert mask.all()  # identity ground truth: the sample's own vertex on the other pose
    assert torch.equal(index[0], source.samples[0])


def test_gradient_flows_and_errors_name_the_problem(pair_records):
    source, target = collate_shapes(pair_records[:1]), collate_shapes(pair_records[1:])
    n = source.sample_mask.shape[1]
    soft = torch.full((1, n, n), 1.0 / n, requires_grad=True)
    supervised_loss(soft, source, target).backward()
    assert soft.grad.abs().sum() > 0
    N = source.mask.shape[1]
    with pytest.raises(TensorError, match="per-vertex"):
        supervised_loss(torch.ones(1, N, N), source, target)
    with pytest.raises(TensorError, match="soft=False|soft=None"):
        distortion_loss(None, source, target)


def _point_inputs(record, stride=4):
    from unispec_torch.learning.evaluation import DistanceTable, scored_points

    table = DistanceTable(record.mesh, scored_points(record, stride))
    points = torch.as_tensor(record.points[::stride][None])
    truth = torch.as_tensor(table.distances(record.points[::stride])[None], dtype=torch.float32)
    return points, truth


def test_point_loss_is_zero_on_the_identity_and_grows_off_it(pair_records):
    from unispec_torch.learning.losses import point_supervised_loss

    record = pair_records[0]
    points, truth = _point_inputs(record)
    N = record.num_vertices
    exact = torch.eye(N)[None]  # one-hot features: each vertex only like itself
    assert float(point_supervised_loss(exact, exact, points, truth, temperature=0.01)) < 1e-6
    shuffled = exact[:, torch.randperm(N, generator=torch.Generator().manual_seed(0))]
    features = exact.clone().requires_grad_(True)
    value = point_supervised_loss(features, shuffled, points, truth, temperature=0.01)
    assert float(value) > 0.1 * float(truth.mean())
    value.backward()
    assert features.grad.abs().sum() > 0
    scaled = point_supervised_loss(exact, shuffled, points, truth, temperature=0.01,
                                   scale=torch.tensor([2.0]))
    assert torch.isclose(scaled, value.detach() / 2)


def test_point_loss_masks_padding_and_names_wrong_shapes(pair_records):
    from unispec_torch.learning.losses import point_supervised_loss

    record = pair_records[0]
    points, truth = _point_inputs(record)
    N = record.num_vertices
    exact = torch.eye(N)[None]
    padded = torch.cat([exact, torch.ones(1, 5, N)], 1)  # padding rows like everything
    mask = torch.arange(N + 5)[None] < N
    truth_padded = torch.cat([truth, torch.zeros(1, truth.shape[1], 5)], 2)
    value = point_supervised_loss(exact, padded, points, truth_padded, mask_t=mask,
                                  temperature=0.01)
    assert float(value) < 1e-6
    with pytest.raises(TensorError, match="truth_dist must be"):
        point_supervised_loss(exact, exact, points, truth[:, :, :-1])
    with pytest.raises(TensorError, match="points_s must be long"):
        point_supervised_loss(exact, exact, points.float(), truth)
    with pytest.raises(TensorError, match="features_s"):
        point_supervised_loss(exact[0], exact, points, truth)
    with pytest.raises(TensorError, match="temperature"):
        point_supervised_loss(exact, exact, points, truth, temperature=float("nan"))
    with pytest.raises(TensorError, match="no -1"):
        point_supervised_loss(exact, exact, points - 1, truth)
    with pytest.raises(TensorError, match="R = 0"):
        point_supervised_loss(exact, exact, points[:, :0], truth[:, :0])
    with pytest.raises(TensorError, match="mask_t"):
        point_supervised_loss(exact, exact, points, truth, mask_t=torch.zeros(1, N, dtype=bool))
    with pytest.raises(TensorError, match="scale"):
        point_supervised_loss(exact, exact, points, truth, scale=torch.tensor([0.0]))
