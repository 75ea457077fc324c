"""DistributedDataParallel: 2 CPU processes (gloo) train the example model on a
DistributedSampler; both ranks end with identical parameters and a finite, decreasing loss."""

from __future__ import annotations

import gc
import os
import time

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader
from torch.utils.data.distributed import DistributedSampler
from torch_geometric.transforms import Compose

from unispec_torch.data import PairCollater
from unispec_torch.data.synthetic import SyntheticPairs
from unispec_torch.features import (
    LearnedFeatureCorrespondence,
    SpectralFeatureNet,
    correspondence_loss,
)
from unispec_torch.nn import UnifiedSpectralCorrespondence
from unispec_torch.transforms import (
    ComputeOperators,
    HeatKernelSignature,
    SampleGeodesics,
    SamplePoints,
)

WORLD_SIZE = 2
STEPS = 8
TIMEOUT_S = 300


def _model() -> torch.nn.Module:
    # a soft temperature: the loss through the eigen-decomposition is jagged at sharp ones
    torch.manual_seed(0)  # same initial parameters on every rank (DDP also broadcasts them)
    net = SpectralFeatureNet(in_channels=8, width=16, out_channels=8)
    layer = UnifiedSpectralCorrespondence(dim=8, hard=False, temperature=0.3)
    return LearnedFeatureCorrespondence(net, layer)


def _worker(rank: int, init_file: str, pairs, out_dir: str) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank,
                            world_size=WORLD_SIZE)
    try:
        model = DistributedDataParallel(_model())
        optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
        sampler = DistributedSampler(pairs, num_replicas=WORLD_SIZE, rank=rank, shuffle=True,
                                     seed=0)
        loader = DataLoader(pairs, batch_size=2, sampler=sampler, collate_fn=PairCollater())
        losses, seen = [], []
        for step in range(STEPS):
            sampler.set_epoch(0)  # the same pairs every step: the loss must go down
            for batch in loader:
                seen.append(list(batch.names))
                loss = correspondence_loss(model(batch), batch, symmetric=True)
                optimizer.zero_grad()
                loss.backward()  # DDP all-reduces the gradients here
                optimizer.step()
                mean = loss.detach().clone()
                dist.all_reduce(mean)
                losses.append(float(mean) / WORLD_SIZE)
            del step
        flat = torch.cat([p.detach().reshape(-1) for p in model.module.parameters()])
        torch.save({"params": flat, "losses": losses, "seen": seen},
                   os.path.join(out_dir, f"rank{rank}.pt"))
        dist.barrier()
        # Free DDP's reducer while the default group still holds the process group: when the
        # reducer drops the last reference at interpreter exit, gloo's destructor joins its
        # worker thread under the GIL, which that thread may need (seen to deadlock).
        del model, optimizer, loader
        gc.collect()
    finally:
        dist.destroy_process_group()


@pytest.fixture(scope="module")
def pairs():
    pre = Compose([ComputeOperators(k=20), HeatKernelSignature(8),
                   SamplePoints(48, start="random", seed=None), SampleGeodesics("both")])
    dataset = SyntheticPairs(4, resolution=0, pre_transform=pre)
    return [dataset[i] for i in range(len(dataset))]


@pytest.mark.slow  # worker processes: mostly interpreter start-up
def test_two_ranks_agree_and_the_loss_decreases(tmp_path, pairs):
    start = time.perf_counter()
    context = mp.start_processes(_worker, args=(str(tmp_path / "init"), pairs, str(tmp_path)),
                                 nprocs=WORLD_SIZE, join=False, start_method="spawn")
    # never hang the suite: a stuck rank fails the test after a generous deadline
    while not context.join(timeout=5):
        if time.perf_counter() - start > TIMEOUT_S:
            for process in context.processes:
                process.kill()
            pytest.fail(f"DDP ranks did not finish within {TIMEOUT_S} s")
    elapsed = time.perf_counter() - start
    results = [torch.load(tmp_path / f"rank{r}.pt") for r in range(WORLD_SIZE)]
    # the sampler split the data: the ranks saw disjoint pairs
    seen = [{name for names in r["seen"] for name in names} for r in results]
    assert len(seen[0]) == len(seen[1]) == 2 and not seen[0] & seen[1]
    assert torch.equal(results[0]["params"], results[1]["params"])
    assert not torch.equal(results[0]["params"], torch.cat(
        [p.detach().reshape(-1) for p in _model().parameters()]))  # it did train
    losses = torch.tensor(results[0]["losses"])
    assert results[0]["losses"] == results[1]["losses"]
    assert len(losses) == STEPS and bool(torch.isfinite(losses).all())
    assert float(losses[-1]) < float(losses[0])
    print(f"DDP test: {elapsed:.1f} s for {WORLD_SIZE} ranks x {STEPS} steps")
