"""Shared checks of tensor arguments, raising :class:`~unispec_torch.errors.TensorError`.

Every public op of :mod:`unispec_torch.functional` validates its inputs up front with these
helpers so that a bad shape, dtype, mask or a NaN is reported with the argument's name and
the offending counts instead of surfacing later as a NaN, a hang or a silently wrong result.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from unispec_torch.errors import TensorError

FLOAT_DTYPES = (torch.float32, torch.float64)


def _shape(x: Tensor) -> str:
    return "[" + ", ".join(str(s) for s in x.shape) + "]"


def check_float(
    x: object,
    name: str,
    *,
    ndim: int | None = None,
    finite: bool = True,
    allow_inf: bool = False,
    mask: Tensor | None = None,
) -> Tensor:
    """Check that ``x`` is a float32/float64 tensor of ``ndim`` dims with finite values.

    ``mask`` (broadcastable to ``x``; True = valid) restricts the finiteness check to the
    valid entries, so padding may hold anything. ``allow_inf`` accepts ``+inf`` (never NaN or
    ``-inf``), e.g. geodesic distances across disconnected components.
    """
    if not isinstance(x, Tensor):
        raise TensorError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dtype not in FLOAT_DTYPES:
        raise TensorError(f"{name} must be float32 or float64, got {x.dtype}")
    if ndim is not None and x.dim() != ndim:
        raise TensorError(f"{name} must have {ndim} dims, got shape {_shape(x)}")
    if finite and x.numel() > 0:
        # common case, one pass: a finite sum means no NaN/inf (overflow falls through)
        if bool(torch.isfinite(x.detach().sum())):
            return x
        bad = ~torch.isfinite(x)
        if allow_inf:
            bad &= ~(x == torch.inf)
        if mask is not None:
            bad &= mask
        count = int(bad.sum())
        if count:
            kind = "NaN or -inf" if allow_inf else "NaN or inf"
            raise TensorError(f"{name} holds {count} {kind} value(s) in valid entries")
    return x


def check_shape(x: Tensor, name: str, shape: Sequence[int | None]) -> None:
    """Check ``x.shape`` against ``shape`` (``None`` = any size)."""
    if not isinstance(x, Tensor):
        raise TensorError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    ok = x.dim() == len(shape) and all(s is None or s == t for s, t in zip(shape, x.shape))
    if not ok:
        want = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
        raise TensorError(f"{name} must have shape {want}, got {_shape(x)}")


def check_same_device(*named: tuple[str, Tensor | None]) -> None:
    """Check that every given tensor lives on the same device (and float ones share dtype)."""
    tensors = [(n, t) for n, t in named if t is not None]
    if not tensors:
        return
    device = tensors[0][1].device
    floats = [(n, t) for n, t in tensors if t.is_floating_point()]
    for n, t in tensors:
        if t.device != device:
            raise TensorError(f"{n} is on {t.device} but {tensors[0][0]} is on {device}")
    if floats:
        dtype = floats[0][1].dtype
        for n, t in floats:
            if t.dtype != dtype:
                raise TensorError(f"{n} is {t.dtype} but {floats[0][0]} is {dtype}")


def check_mask(
    mask: Tensor | None,
    name: str,
    batch: int,
    size: int,
    device: torch.device,
    *,
    min_valid: int = 1,
) -> Tensor:
    """Return a bool mask ``[batch, size]`` (all True when ``mask`` is None).

    Raises when the mask is not bool, has the wrong shape or device, or when a row holds
    fewer than ``min_valid`` valid entries (an empty shape has no meaningful result).
    """
    if mask is None:
        mask = torch.ones(batch, size, dtype=torch.bool, device=device)
    if not isinstance(mask, Tensor):
        raise TensorError(f"{name} must be a bool torch.Tensor, got {type(mask).__name__}")
    if mask.dtype != torch.bool:
        raise TensorError(f"{name} must be a bool tensor, got {mask.dtype}")
    check_shape(mask, name, (batch, size))
    if mask.device != device:
        raise TensorError(f"{name} is on {mask.device} but the data is on {device}")
    if batch == 0:  # reductions over an empty batch fail deep inside torch (aminmax, ...)
        raise TensorError(f"empty batch: {name} is for a batch of 0 items; pass at least one")
    if min_valid > 0:
        counts = mask.sum(-1)
        short = (counts < min_valid).nonzero().flatten().tolist()
        if short:
            raise TensorError(
                f"{name} has fewer than {min_valid} valid entries in batch item(s) {short[:5]}"
                f"{' ...' if len(short) > 5 else ''} (counts {counts[short[:5]].tolist()})"
            )
    return mask


def check_positive(x: Tensor, name: str) -> None:
    """Check that every entry of ``x`` is > 0 (and finite)."""
    bad = ~(x > 0) | torch.isinf(x)
    count = int(bad.sum())
    if count:
        raise TensorError(f"{name} must be finite and > 0; {count} entrie(s) are not")


def check_number(value, name: str, *, positive: bool = True) -> float:
    """``value`` as a finite ``float`` (``> 0`` with ``positive``), else :class:`TensorError`.

    ``not value > 0`` rather than ``value <= 0``: NaN fails every comparison and would pass
    the latter.
    """
    if isinstance(value, (bool, str, bytes)):
        raise TensorError(f"{name} must be a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError, RuntimeError):
        raise TensorError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number) or (positive and not number > 0):
        kind = "finite positive" if positive else "finite"
        raise TensorError(f"{name} must be a {kind} number, got {value!r}")
    return number


def check_int(value, name: str, minimum: int = 1) -> int:
    """``value`` as an ``int`` if it is an integer >= ``minimum`` (``bool`` is not)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise TensorError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def power_of_two_scale(*blocks: tuple[Tensor, Tensor]) -> Tensor:
    """Per batch item ``[B]``: the power of two just above the largest ``|x|`` over the
    valid rows of each ``(x [B, n, C], mask [B, n])`` block (1 where all are 0).

    Dividing by it is exact (only the exponent changes), so a computation on ``x / s`` and
    rescaled afterwards gives the same bits as before in the normal range while squares of
    huge inputs (1e160 in float64, 1e20 in float32) no longer overflow to inf / NaN.
    """
    peaks = [
        zero_padding(x.detach(), mask).abs().flatten(1).amax(1)
        if x.shape[1] * x.shape[2]
        else x.new_zeros(x.shape[0])
        for x, mask in blocks
    ]
    peak = torch.stack(peaks, 0).amax(0)
    _, exponent = torch.frexp(peak)  # peak = m * 2^e with 0.5 <= m < 1
    scale = torch.ldexp(torch.ones_like(peak), exponent)
    return torch.where(peak > 0, scale, torch.ones_like(peak))


def squares_are_safe(x: Tensor) -> Tensor:
    """Bool, same shape: ``tiny^(1/4) < |x| < max^(1/4)`` of the dtype, where products of
    two squares neither overflow nor underflow. Inside it the ops keep their plain
    formulas (bit for bit what they always computed); outside, their rescaled forms."""
    info = torch.finfo(x.dtype)
    magnitude = x.detach().abs()
    return (magnitude > info.tiny**0.25) & (magnitude < info.max**0.25)


def check_finite_result(x: Tensor, where: str) -> Tensor:
    """Raise :class:`TensorError` when an op's result overflowed (inputs finite, too big)."""
    if x.numel() and not bool(torch.isfinite(x.detach()).all()):
        raise TensorError(
            f"{where}: the result overflows {x.dtype} (inputs too large in magnitude; "
            "rescale them or use float64)"
        )
    return x


def as_batch_scalar(
    value: float | Tensor, name: str, batch: int, like: Tensor, *, positive: bool = True
) -> Tensor:
    """Turn a float or a ``[B]`` / 0-dim tensor into a ``[B]`` tensor of ``like``'s dtype."""
    if isinstance(value, Tensor):
        if value.dim() == 0:
            value = value.expand(batch)
        check_shape(value, name, (batch,))
        value = value.to(dtype=like.dtype, device=like.device)
    else:
        try:
            value = torch.full((batch,), float(value), dtype=like.dtype, device=like.device)
        except (TypeError, ValueError) as exc:
            raise TensorError(f"{name} must be a number or a [B] tensor, got {value!r}") from exc
    if positive:
        check_positive(value, name)
    elif bool(torch.isnan(value).any()):
        raise TensorError(f"{name} holds NaN")
    return value


def zero_padding(x: Tensor, mask: Tensor) -> Tensor:
    """``x`` with the entries outside ``mask`` (broadcast from the left) set to exactly 0.

    ``masked_fill`` rather than a product: padding may hold NaN or inf, and ``NaN * 0`` is
    NaN. Every op applies this to its inputs so that padding can never leak into a result.
    """
    while mask.dim() < x.dim():
        mask = mask.unsqueeze(-1)
    return x.masked_fill(~mask, 0.0)


def flush_tiny(x: Tensor, scale: Tensor | float = 1.0) -> Tensor:
    """Set entries with ``|x| < eps^2 * scale`` to 0 (``eps`` of the dtype).

    Such entries are far below the rounding error of any sum they enter, but Gaussian
    tails reach the subnormal range, where LAPACK (eigh, svd) and matrix products run
    10-100x slower on x86. Removing them perturbs a matrix by less than the solvers'
    own backward error. Exact zeros are left alone so that their gradient still flows.
    """
    eps = torch.finfo(x.dtype).eps
    if not x.requires_grad and not isinstance(scale, Tensor):
        # one fused pass (5x faster than abs, compare, fill at 200 x 200); it zeroes
        # |x| <= threshold rather than <, which no rounding can tell apart
        return torch.nn.functional.hardshrink(x, (eps * eps) * float(scale))
    tiny = x.abs() < (eps * eps) * scale
    if not x.requires_grad:  # same values; the zeros' test only matters for the gradient
        return x.masked_fill(tiny, 0.0)
    return x.masked_fill(tiny & (x != 0), 0.0)


def flush_cutoff(dtype: torch.dtype) -> float:
    """``1 - log(eps^2)`` of ``dtype``: ``exp(-x)`` for any ``x`` above it is below the
    :func:`flush_tiny` threshold ``eps^2``, so exponents may be clamped there first."""
    return 1.0 - 2.0 * math.log(torch.finfo(dtype).eps)


def exp_neg_flushed(exponent: Tensor) -> Tensor:
    """``flush_tiny(exp(-exponent))`` for ``exponent >= 0`` (or ``+inf``), same values.

    Exponents are first clamped at :func:`flush_cutoff`, where the result is flushed to 0
    anyway: the vectorised ``exp`` takes a slow path for results near underflow (a Gaussian
    affinity's far tail), 13-17 ms against 1.3 ms for 32 x 200 x 200 float32 here.
    """
    return flush_tiny(torch.exp(-exponent.clamp_max(flush_cutoff(exponent.dtype))))


def pair_mask(mask_x: Tensor, mask_y: Tensor) -> Tensor:
    """Outer product of two bool masks: ``[B, n] x [B, m] -> [B, n, m]``."""
    return mask_x.unsqueeze(-1) & mask_y.unsqueeze(-2)


def pair_mask_if_padded(mask_x: Tensor, mask_y: Tensor) -> Tensor | None:
    """:func:`pair_mask`, or ``None`` when every pair is valid (no padding): callers then
    skip their mask passes, each a full pass over ``[B, n, m]`` (about 1 ms at
    32 x 200 x 200; a dozen of them were a fifth of the layers' forward)."""
    if bool(mask_x.all()) and bool(mask_y.all()):
        return None
    return pair_mask(mask_x, mask_y)


def masked_count(mask: Tensor, dtype: torch.dtype) -> Tensor:
    """Number of True entries per batch item as a float tensor ``[B]``."""
    return mask.sum(-1).to(dtype)


def masked_lower_median(values: Tensor, mask: Tensor) -> Tensor:
    """Lower median of ``values[b][mask[b]]`` per batch item (values ``[B, K]``) -> ``[B]``.

    Differentiable (a gather). The lower median, i.e. ``sorted[(count - 1) // 2]``, is what
    ``torch.median`` returns too.
    """
    big = torch.finfo(values.dtype).max
    filled = values.masked_fill(~mask, big)
    sorted_values, _ = torch.sort(filled, dim=-1)
    index = ((mask.sum(-1) - 1).clamp_min(0) // 2).unsqueeze(-1)
    return sorted_values.gather(-1, index).squeeze(-1)
