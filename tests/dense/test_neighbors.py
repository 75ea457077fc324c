"""Tests of :mod:`unispec_torch.dense.neighbors` (exact, cell-probed and graph-walk searches)."""

from __future__ import annotations

import pytest
import torch

from unispec_torch.dense import (
    cell_nearest_neighbor,
    graph_nearest_neighbor,
    nearest_neighbor,
    normalize_eigenbasis,
    vertex_neighbors,
)
from unispec_torch.errors import ConfigError, TensorError


def test_nearest_neighbor_chunked_equals_unchunked_on_mesh(synthetic):
    _, ops, perm = synthetic
    query = ops["evecs"][:, 1:12] + 1e-3 * torch.randn(
        ops["evecs"].shape[0], 11, generator=torch.Generator().manual_seed(0), dtype=torch.float64
    )
    reference = ops["evecs"][perm][:, 1:12]
    whole = nearest_neighbor(query, reference, chunk_size=query.shape[0])
    brute = torch.cdist(query, reference).argmin(1)
    assert torch.equal(whole, brute)
    for chunk in (7, 100, 1000):
        assert torch.equal(nearest_neighbor(query, reference, chunk_size=chunk), whole)
    assert torch.equal(nearest_neighbor(query[:50], reference, chunk_size=1), whole[:50])
    # the block bound alone decides the chunking too
    assert torch.equal(nearest_neighbor(query, reference, max_block=5 * reference.shape[0]), whole)
    index, dist = nearest_neighbor(query, reference, chunk_size=13, return_distance=True)
    assert torch.equal(index, whole)
    expected = ((query - reference[whole]) ** 2).sum(1)
    assert torch.allclose(dist, expected, atol=1e-12)


def test_nearest_neighbor_float32_and_bad_inputs():
    ref = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    assert nearest_neighbor(torch.tensor([[0.9, 0.1], [0.1, 1.5]]), ref).tolist() == [1, 2]
    with pytest.raises(TensorError, match="columns"):
        nearest_neighbor(torch.zeros(2, 3), ref)
    with pytest.raises(TensorError, match="NaN"):
        nearest_neighbor(torch.tensor([[float("nan"), 0.0]]), ref)
    with pytest.raises(TensorError, match="float32 or float64"):
        nearest_neighbor(torch.zeros(2, 2, dtype=torch.long), ref)
    with pytest.raises(TensorError, match="empty"):
        nearest_neighbor(torch.zeros(2, 2), torch.zeros(0, 2))
    with pytest.raises(ConfigError, match="chunk_size"):
        nearest_neighbor(torch.zeros(2, 2), ref, chunk_size=0)
    with pytest.raises(TensorError, match="float64"):
        nearest_neighbor(torch.zeros(2, 2, dtype=torch.float64), ref)


def test_graph_search_finds_the_exact_neighbour_from_a_nearby_start(synthetic):
    mesh, ops, perm = synthetic
    n = mesh.num_vertices
    reference = ops["evecs"][:, :20]
    neighbors = vertex_neighbors(mesh.faces, n)
    assert neighbors.shape[0] == n and bool((neighbors[:, 0] >= 0).all())
    # started one ring away the answer is one move away; two rings away nearly always found
    one_ring = neighbors[:, 0]
    found = graph_nearest_neighbor(reference, reference, neighbors, one_ring)
    assert torch.equal(found, torch.arange(n))
    start = neighbors[one_ring, 0]
    found = graph_nearest_neighbor(reference, reference, neighbors, start)
    assert (found == torch.arange(n)).double().mean() > 0.85
    # a far start gives a local minimum, never worse than the start
    far = torch.zeros(n, dtype=torch.long)
    found = graph_nearest_neighbor(reference, reference, neighbors, far)
    gain = ((reference[found] - reference) ** 2).sum(1) <= ((reference[far] - reference) ** 2).sum(
        1
    )
    assert bool(gain.all())
    with pytest.raises(TensorError, match="start"):
        graph_nearest_neighbor(reference, reference, neighbors, start[:-1])


def test_cell_search_equals_exact_with_all_cells_and_nearly_with_few(synthetic):
    _, ops, perm = synthetic
    _, evecs, _ = normalize_eigenbasis(ops["evals"], ops["evecs"], ops["mass"])
    query = evecs[:, :20] + 0.05 * torch.randn(
        evecs.shape[0], 20, generator=torch.Generator().manual_seed(4), dtype=evecs.dtype
    )
    reference = evecs[perm][:, :20]
    exact = nearest_neighbor(query, reference)
    every = cell_nearest_neighbor(query, reference, num_cells=30, probes=30)
    assert torch.equal(every, exact)
    few = cell_nearest_neighbor(query, reference, num_cells=30, probes=8)
    assert (few == exact).double().mean() > 0.97
    with pytest.raises(ConfigError, match="probes"):
        cell_nearest_neighbor(query, reference, probes=0)


@pytest.mark.parametrize("rows", [1, 7, 16, 33, 1048])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_column_min_equals_torch_with_ties(rows, dtype):
    from unispec_torch.dense.neighbors import _column_min

    gen = torch.Generator().manual_seed(rows)
    block = torch.randn(rows, 300, generator=gen, dtype=dtype)
    at_rows = torch.randint(0, rows, (60,), generator=gen)
    block[at_rows, torch.randint(0, 300, (60,), generator=gen)] = -9.0  # tied minima
    block[:, :4] = 1.0  # whole columns tied: the first row wins
    value, index = _column_min(block)
    expected_value, expected_index = block.min(dim=0)
    assert torch.equal(value, expected_value)
    assert torch.equal(index, expected_index)
