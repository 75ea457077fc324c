"""Bad inputs raise TensorError (never NaN, a hang or a silent wrong answer)."""

import pytest
import torch

from unispec_torch import functional as F
from unispec_torch.errors import TensorError


def test_rejects_wrong_dtype_shape_and_device_mix():
    x = torch.rand(1, 4, 3)
    with pytest.raises(TensorError, match="float32 or float64"):
        F.gaussian_affinity(x.long(), x, 1.0)
    with pytest.raises(TensorError, match="3 dims"):
        F.gaussian_affinity(x[0], x, 1.0)
    with pytest.raises(TensorError, match="shape"):
        F.gaussian_affinity(x, torch.rand(1, 4, 2), 1.0)
    with pytest.raises(TensorError, match="float64"):
        F.gaussian_affinity(x, x.double(), 1.0)


def test_rejects_bad_masks():
    x = torch.rand(2, 4, 3)
    with pytest.raises(TensorError, match="bool"):
        F.gaussian_affinity(x, x, 1.0, mask_x=torch.ones(2, 4))
    with pytest.raises(TensorError, match="shape"):
        F.gaussian_affinity(x, x, 1.0, mask_x=torch.ones(2, 5, dtype=torch.bool))
    empty = torch.ones(2, 4, dtype=torch.bool)
    empty[1] = False
    with pytest.raises(TensorError, match=r"batch item\(s\) \[1\]"):
        F.sinkhorn(torch.rand(2, 4, 4), mask_s=empty)


def test_rejects_nan_but_ignores_padding():
    x = torch.rand(1, 4, 3)
    x[0, 3, 0] = float("nan")
    with pytest.raises(TensorError, match="1 NaN"):
        F.gaussian_affinity(x, x, 1.0)
    mask = torch.tensor([[True, True, True, False]])
    out = F.gaussian_affinity(x, x, 1.0, mask_x=mask, mask_y=mask)  # NaN only in padding
    assert torch.isfinite(out).all() and out[0, 3].abs().sum() == 0


@pytest.mark.parametrize(
    "call",
    [
        lambda: F.heat_kernel_signature(torch.rand(1, 3), torch.rand(1, 4, 2)),
        lambda: F.hks_times(torch.zeros(1, 3)),
        lambda: F.geodesic_field(-torch.ones(1, 2, 2), 1.0),
        lambda: F.geodesic_field(torch.ones(1, 2, 2), 0.0),
        lambda: F.spatial_affinity(torch.zeros(1, 3, 3), 0.1),
        lambda: F.spatial_affinity(torch.rand(1, 3, 4), 0.1),
        lambda: F.slh_orthogonalize(torch.full((1, 2, 2), float("inf"))),
        lambda: F.unified_spectral_embedding(
            -torch.ones(1, 3, 3), torch.ones(1, 3, 3), torch.ones(1, 3, 3)
        ),
        lambda: F.sinkhorn(torch.rand(1, 3, 3), temperature=0.0),
        lambda: F.hard_assignment(torch.full((1, 2, 2), float("nan"))),
        lambda: F.embedding_cost(torch.rand(1, 2, 3), torch.rand(2, 2, 3)),
        lambda: F.heat_kernel_map(
            torch.rand(1, 2), torch.rand(1, 3, 2), torch.tensor([[5]]), torch.ones(1)
        ),
    ],
)
def test_every_op_validates(call):
    with pytest.raises(TensorError):
        call()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_flush_tiny_zeroes_subnormal_range_only(dtype):
    """Entries below eps^2 * scale become 0 on both paths (fused without gradient,
    masked with one); larger ones, signs and the gradient of exact zeros are kept."""
    from unispec_torch.functional._validation import flush_tiny

    eps2 = torch.finfo(dtype).eps ** 2
    x = torch.tensor([0.0, 0.1 * eps2, -0.1 * eps2, 10 * eps2, -10 * eps2, 1.0], dtype=dtype)
    expected = torch.tensor([0.0, 0.0, 0.0, 10 * eps2, -10 * eps2, 1.0], dtype=dtype)
    assert torch.equal(flush_tiny(x), expected)
    assert torch.equal(flush_tiny(x, 100.0), torch.tensor([0, 0, 0, 0, 0, 1.0], dtype=dtype))
    assert torch.equal(flush_tiny(x, torch.tensor(100.0, dtype=dtype)), flush_tiny(x, 100.0))
    leaf = x.clone().requires_grad_(True)
    out = flush_tiny(leaf)
    assert torch.equal(out.detach(), expected)
    out.sum().backward()
    # exact zeros keep their gradient; flushed entries have none
    assert leaf.grad.tolist() == [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_exp_neg_flushed_equals_flushed_exp(dtype):
    """The clamp before ``exp`` changes no value: what it clamps is flushed either way,
    ``+inf`` gives 0, and the gradient of the clamped entries is 0 as before."""
    from unispec_torch.functional._validation import exp_neg_flushed, flush_tiny

    x = torch.cat([torch.linspace(0.0, 800.0, 4001, dtype=dtype), torch.tensor([torch.inf])])
    assert torch.equal(exp_neg_flushed(x), flush_tiny(torch.exp(-x)))
    leaf = x[:-1].clone().requires_grad_(True)
    exp_neg_flushed(leaf).sum().backward()
    reference = leaf.detach().clone().requires_grad_(True)
    flush_tiny(torch.exp(-reference)).sum().backward()
    assert torch.equal(leaf.grad, reference.grad)


def test_pair_mask_if_padded_is_none_without_padding():
    from unispec_torch.functional._validation import pair_mask, pair_mask_if_padded

    full = torch.ones(2, 3, dtype=torch.bool)
    assert pair_mask_if_padded(full, full[:, :2]) is None
    padded = full.clone()
    padded[1, 2] = False
    assert torch.equal(pair_mask_if_padded(padded, full), pair_mask(padded, full))
    assert torch.equal(pair_mask_if_padded(full, padded), pair_mask(full, padded))
