"""Time the batched correspondence layer: forward and forward + backward per batch.

B = 1, 8, 32 pairs of 200 samples (float32), on the CPU and on CUDA when present. Each
pair is a noisy, permuted copy of a random point cloud with geodesic-field-like features
(distances to 6 anchors), so Sinkhorn and the eigensolver see realistic inputs. Prints a
Markdown table of medians over ``--repeats`` runs (after one warm-up run): wall time and
the process's CPU time (summed over its threads; on a shared machine the wall time also
counts waiting for a core). "forward" includes the exact assignment (scipy, CPU);
"fwd+bwd" is the soft path (no assignment) with a loss on the true matches.

    python examples/benchmark_layers.py --threads 2 --repeats 5
"""

from __future__ import annotations

import argparse
import os
import sys


def _parse() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="CPU threads (torch and BLAS)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per setting")
    parser.add_argument("--samples", type=int, default=200, help="samples per shape")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 8, 32])
    parser.add_argument("--device", nargs="+", default=None, help="cpu and/or cuda")
    parser.add_argument("--dim", type=int, default=10)
    return parser.parse_args()


ARGS = _parse()
# thread counts must be set before numpy / torch load their BLAS
for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[var] = str(ARGS.threads)

import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import torch  # noqa: E402

from unispec_torch.nn import UnifiedSpectralCorrespondence  # noqa: E402


def make_batch(B: int, n: int, device: str, seed: int = 0):
    """Random point clouds, their permuted noisy copies, anchor-distance features."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(B, n, 3, generator=gen) * torch.tensor([1.0, 0.6, 0.3])
    perm = torch.stack([torch.randperm(n, generator=gen) for _ in range(B)])
    y = torch.gather(x, 1, perm.unsqueeze(-1).expand(-1, -1, 3))
    y = y + 0.01 * torch.randn(B, n, 3, generator=gen)
    ds, dt = torch.cdist(x, x), torch.cdist(y, y)
    anchors = torch.arange(6)
    inverse = torch.argsort(perm, -1)[:, anchors]  # where the anchors went in the target
    fs = ds[:, :, anchors] / ds.amax((1, 2), keepdim=True)
    ft = torch.gather(dt, 2, inverse.unsqueeze(1).expand(-1, n, -1)) / dt.amax((1, 2), keepdim=True)
    tensors = [fs, ft, ds, dt]
    return [t.to(device=device, dtype=torch.float32) for t in tensors], perm.to(device)


def _sync(device: str) -> None:
    if device == "cuda":
        torch.cuda.synchronize()


def time_setting(B: int, device: str, repeats: int) -> tuple[float, ...]:
    (fs, ft, ds, dt), perm = make_batch(B, ARGS.samples, device)
    layer = UnifiedSpectralCorrespondence(dim=ARGS.dim, hard=True)
    soft_layer = UnifiedSpectralCorrespondence(dim=ARGS.dim, hard=False)
    truth = torch.argsort(perm, -1)

    def forward():
        return layer(fs, ft, ds, dt)

    def forward_backward():
        f_s = fs.clone().requires_grad_(True)
        f_t = ft.clone().requires_grad_(True)
        res = soft_layer(f_s, f_t, ds, dt)
        picked = torch.gather(res.soft, 2, truth.unsqueeze(-1)).clamp_min(1e-12)
        (-picked.log().mean()).backward()
        return res

    walls, cpus, both_walls, both_cpus = [], [], [], []
    accuracy = float("nan")
    for run in range(repeats + 1):  # the first run warms up
        _sync(device)
        t0, c0 = time.perf_counter(), time.process_time()
        res = forward()
        _sync(device)
        t1, c1 = time.perf_counter(), time.process_time()
        forward_backward()
        _sync(device)
        t2, c2 = time.perf_counter(), time.process_time()
        if run:
            walls.append(t1 - t0)
            cpus.append(c1 - c0)
            both_walls.append(t2 - t1)
            both_cpus.append(c2 - c1)
        accuracy = float((res.index == truth).float().mean())
    med = statistics.median
    return med(walls), med(cpus), med(both_walls), med(both_cpus), accuracy


def main() -> int:
    torch.set_num_threads(ARGS.threads)
    devices = ARGS.device or (["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"])
    print(
        f"torch {torch.__version__}, threads {ARGS.threads}, {ARGS.samples} samples per shape, "
        f"d = {ARGS.dim}, float32, medians of {ARGS.repeats} runs"
    )
    if "cuda" in devices:
        print(f"GPU: {torch.cuda.get_device_name()}")
    print(
        "| device | B | forward wall (s) | forward CPU (s) | fwd+bwd wall (s) | fwd+bwd CPU (s) "
        "| fwd+bwd / fwd | hard acc |"
    )
    print("|---|---|---|---|---|---|---|---|")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for device in devices:
            for B in ARGS.batches:
                fwd, fwd_cpu, both, both_cpu, acc = time_setting(B, device, ARGS.repeats)
                print(
                    f"| {device} | {B} | {fwd:.3f} | {fwd_cpu:.3f} | {both:.3f} | {both_cpu:.3f} "
                    f"| {both / fwd:.2f} | {acc:.3f} |",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
