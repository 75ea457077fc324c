"""Shared helpers of the functional / nn tests: padding lists of tensors into batches."""

from __future__ import annotations

import numpy as np
import torch


def pad_stack(items: list[torch.Tensor], dims: tuple[int, ...] = (0,), value: float = 0.0):
    """Stack tensors of different sizes along ``dims`` into a zero-padded batch."""
    shape = list(items[0].shape)
    for d in dims:
        shape[d] = max(t.shape[d] for t in items)
    out = torch.full((len(items), *shape), value, dtype=items[0].dtype)
    for b, t in enumerate(items):
        out[(b, *[slice(0, s) for s in t.shape])] = t
    return out


def lengths_mask(lengths: list[int], size: int | None = None) -> torch.Tensor:
    size = max(lengths) if size is None else size
    return torch.arange(size)[None, :] < torch.tensor(lengths)[:, None]


def random_orthonormal(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.standard_normal((n, k)))
    return q
