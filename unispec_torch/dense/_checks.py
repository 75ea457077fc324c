"""Input checks shared by the dense-map functions (shapes, index ranges, sizes)."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from unispec_torch._checks import _is_real, check_positive_int
from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.functional._validation import (
    check_float,
    check_same_device,
)


def _check_basis(evecs, name: str, *, ndim: int = 2) -> Tensor:
    check_float(evecs, name, ndim=ndim)
    if evecs.shape[-2] < 1 or evecs.shape[-1] < 1:
        raise TensorError(f"{name} must be non-empty, got shape {tuple(evecs.shape)}")
    return evecs


def _check_indices(x, name: str, upper: int, device, *, allow_unmatched: bool = False) -> Tensor:
    if not isinstance(x, Tensor):
        try:
            x = torch.as_tensor(np.asarray(x))
        except (TypeError, ValueError) as exc:
            raise TensorError(f"{name} must be an integer tensor, got {type(x).__name__}") from exc
    if x.dtype.is_floating_point or x.dtype == torch.bool or x.is_complex():
        raise TensorError(f"{name} must be an integer tensor, got {x.dtype}")
    if x.dim() != 1:
        raise TensorError(f"{name} must be 1-d, got shape {tuple(x.shape)}")
    x = x.to(device=device, dtype=torch.long)
    low = -1 if allow_unmatched else 0
    bad = (x < low) | (x >= upper)
    if bool(bad.any()):
        raise TensorError(
            f"{name}: {int(bad.sum())} of {x.numel()} indices outside [{low}, {upper}) "
            f"(first: {int(x[bad][0])})"
        )
    return x


def _check_size(value, name: str, upper: int | None = None) -> int:
    value = check_positive_int(value, name)
    if upper is not None and value > upper:
        raise ConfigError(f"{name} = {value} exceeds the {upper} available")
    return int(value)


def _check_query_reference(query, reference, *, allow_empty: bool = False) -> None:
    """Shared validation of the nearest-neighbour searches: ``[N_q, C]`` vs ``[N_r, C]``
    (``allow_empty``: let an empty reference through, for a caller that checks it itself)."""
    check_float(query, "query", ndim=2)
    check_float(reference, "reference", ndim=2)
    check_same_device(("query", query), ("reference", reference))
    if query.shape[1] != reference.shape[1]:
        raise TensorError(
            f"query has {query.shape[1]} columns but reference has {reference.shape[1]}"
        )
    if reference.shape[0] == 0 and not allow_empty:
        raise TensorError("reference is empty: no neighbour to find")


def _check_weights(weights, n: int, like: Tensor) -> Tensor:
    if weights is None:
        return torch.ones(n, dtype=like.dtype, device=like.device)
    check_float(weights, "weights", ndim=1)
    if weights.shape[0] != n:
        raise TensorError(f"weights has {weights.shape[0]} entries for {n} pairs")
    weights = weights.to(dtype=like.dtype, device=like.device)
    if bool((weights < 0).any()) or not bool((weights > 0).any()):
        raise TensorError("weights must be >= 0 with at least one > 0")
    return weights


def _check_nonnegative(value, name: str) -> float:
    if isinstance(value, bool) or not (
        isinstance(value, (int, float)) and math.isfinite(value) and value >= 0
    ):
        raise ConfigError(f"{name} must be a number >= 0, got {value!r}")
    return float(value)


def _check_descriptors(descriptors, weight, phi_s: Tensor, phi_t: Tensor):
    """``((D_s, D_t), weight)``: a pair of float ``[N_s, C]`` and ``[N_t, C]`` descriptors
    checked against the bases' rows, cast to their dtype and device, each row divided by its
    norm, and their weight (finite, > 0) as a float."""
    if not isinstance(descriptors, (tuple, list)) or len(descriptors) != 2:
        raise ConfigError("descriptors must be a pair (source [N_s, C], target [N_t, C])")
    if not (_is_real(weight) and math.isfinite(weight) and weight > 0):
        raise ConfigError(f"descriptor_weight must be finite and > 0, got {weight!r}")
    checked = []
    for d, name, basis in zip(descriptors, ("descriptors[0]", "descriptors[1]"), (phi_s, phi_t)):
        check_float(d, name, ndim=2)
        if d.shape[0] != basis.shape[0]:
            raise TensorError(
                f"{name} must have one row per vertex ({basis.shape[0]}), got {tuple(d.shape)}"
            )
        d = d.to(device=basis.device, dtype=basis.dtype)
        checked.append(d / d.norm(dim=1, keepdim=True).clamp_min(torch.finfo(d.dtype).tiny))
    if checked[0].shape[1] != checked[1].shape[1]:
        raise TensorError(
            f"descriptors[0] {tuple(checked[0].shape)} and descriptors[1] "
            f"{tuple(checked[1].shape)} must have the same number of channels"
        )
    return (checked[0], checked[1]), float(weight)
