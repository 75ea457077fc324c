"""Sample sets shared by the baseline tests: a synthetic asymmetric shape and a real camel.

Each fixture gives the samples' geodesic distances, their scaled log-HKS, and a shuffled copy
(the exactly permuted "second shape") with the ground truth ``truth[i]`` = position of source
sample ``i`` in the shuffled target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch

from unispec_torch.functional import heat_kernel_signature
from unispec_torch.mesh import GeodesicSolver, compute_operators, farthest_point_sampling, load_mesh
from unispec_torch.mesh.synthetic import articulated_shape

NUM_SAMPLES = 100


@dataclass
class SampleSet:
    name: str
    dist: torch.Tensor  # [1, n, n] float64
    hks: torch.Tensor  # [1, n, T]
    dist_shuffled: torch.Tensor
    hks_shuffled: torch.Tensor
    truth: torch.Tensor  # [n] long: source sample i is target sample truth[i]
    scale: float  # d_max of the samples


def _sample_set(name: str, mesh, seed: int) -> SampleSet:
    solver = GeodesicSolver(mesh)
    idx, dist = farthest_point_sampling(mesh, NUM_SAMPLES, solver=solver)
    pairwise = dist[:, idx]
    pairwise = 0.5 * (pairwise + pairwise.T)
    ops = compute_operators(mesh, k=60).to_torch(dtype=torch.float64)
    hks = heat_kernel_signature(ops["evals"][None], ops["evecs"][None], scaled=True, log=True)
    hks = hks[0, torch.from_numpy(idx)][None]
    perm = torch.from_numpy(np.random.default_rng(seed).permutation(NUM_SAMPLES))
    d = torch.from_numpy(pairwise)[None]
    return SampleSet(
        name=name,
        dist=d,
        hks=hks,
        dist_shuffled=d[:, perm][:, :, perm],
        hks_shuffled=hks[:, perm],
        truth=torch.argsort(perm),
        scale=float(pairwise.max()),
    )


@pytest.fixture(scope="session")
def synthetic_samples() -> SampleSet:
    """FPS samples of the mildly asymmetric procedural animal (898 vertices)."""
    return _sample_set("synthetic", articulated_shape(seed=1, resolution=1, asymmetry=0.4), 0)


@pytest.fixture(scope="session")
def camel_samples(shared_data) -> SampleSet:
    """FPS samples of the real, dirty camel frame 01 (about 5K vertices)."""
    mesh = load_mesh(shared_data / "camel_gallop" / "camel-gallop-01.off")
    return _sample_set("camel-01", mesh, 1)


@pytest.fixture(params=["synthetic", "camel"])
def sample_set(request) -> SampleSet:
    return request.getfixturevalue(f"{request.param}_samples")


def accuracy(index: torch.Tensor, truth: torch.Tensor) -> float:
    """Share of source samples matched to their true target sample."""
    return float((index.reshape(-1) == truth).double().mean())


def pad(x: torch.Tensor, size: int, dims: tuple[int, ...], value: float = 0.0) -> torch.Tensor:
    """Zero-pad (or ``value``-pad) ``x`` to ``size`` along ``dims``."""
    shape = list(x.shape)
    for d in dims:
        shape[d] = size
    out = torch.full(shape, value, dtype=x.dtype)
    out[tuple(slice(0, s) for s in x.shape)] = x
    return out
