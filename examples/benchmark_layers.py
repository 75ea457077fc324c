"""Time the batched correspondence layer: forward and forward + backward per batch.

B = 1, 8, 32 pairs of 200 samples (float32), on the CPU and on CUDA when present. The
pairs are one synthetic near-isometric mesh pair (two poses of the procedural animal,
HKS + geodesic field to 6 known anchors) with the target samples shuffled per pair, so
Sinkhorn and the eigensolver see realistic inputs; "hard acc" is the fraction of exact
sample matches (bounded by the sampling: independent poses, same sample vertices). Prints a
Markdown table of medians over ``--repeats`` runs (after one warm-up run): wall time and
the process's CPU time (summed over its threads; on a shared machine the wall time also
counts waiting for a core). "forward" includes the exact assignment (scipy, CPU);
"fwd+bwd" is the soft path (no assignment) with a loss on the true matches.

    python examples/benchmark_layers.py --threads 2 --repeats 5
    python examples/benchmark_layers.py --threads 1 --batches 8 32 --baseline   # A/B ratios
"""

from __future__ import annotations

import argparse
import sys

from _threads import set_thread_variables


def _parse() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="CPU threads (torch and BLAS)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per setting")
    parser.add_argument("--samples", type=int, default=200, help="samples per shape")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 8, 32])
    parser.add_argument("--device", nargs="+", default=None, help="cpu and/or cuda")
    parser.add_argument("--dim", type=int, default=10)
    parser.add_argument(
        "--baseline",
        action="store_true",
        help="also time the float32 paths of before the eleventh session (SVD polar factor, "
        "torch scaling loop) in this process, alternating with today's, and print the ratios",
    )
    return parser.parse_args()


# parsed only when run: compare_layers_versions.py imports make_batch from here
ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    set_thread_variables(ARGS.threads)  # before numpy / torch load their BLAS

import functools  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import torch  # noqa: E402

from unispec_torch.functional import affinity, assignment  # noqa: E402
from unispec_torch.nn import UnifiedSpectralCorrespondence  # noqa: E402


def _mesh_pair(n: int, seed: int):
    """Per-sample tensors of one synthetic near-isometric pair (two poses of the procedural
    animal, ground truth = identity on vertices): HKS (scaled, log) + geodesic field to 6
    anchors, block-normalised, and the within-shape geodesic matrices."""
    import numpy as np

    from unispec_torch import functional as F
    from unispec_torch.mesh import GeodesicSolver, compute_operators, farthest_point_sampling
    from unispec_torch.mesh.synthetic import synthetic_pair

    source, target = synthetic_pair(seed, resolution=1, asymmetry=0.3)
    samples, _ = farthest_point_sampling(source, n)
    order = np.random.default_rng(seed).permutation(n)  # target sample j = source order[j]
    per_shape = []
    for mesh, idx in ((source, samples), (target, samples[order])):
        ops = compute_operators(mesh, k=60)
        D = GeodesicSolver(mesh).distances(idx)[:, idx]
        per_shape.append((ops, torch.tensor(0.5 * (D + D.T))[None], idx))
    anchors = [np.arange(6), np.argsort(order)[:6]]
    hks, field = [], []
    for (ops, D, idx), anc in zip(per_shape, anchors):
        evecs = torch.tensor(ops.evecs[idx])[None]
        hks.append(F.heat_kernel_signature(torch.tensor(ops.evals)[None], evecs, log=True))
        field.append(F.geodesic_field(D[:, :, anc], D.amax((1, 2))))
    fs, ft = F.combine_signature_pair(hks[0], field[0], hks[1], field[1], 1.0)
    return [fs[0], ft[0], per_shape[0][1][0], per_shape[1][1][0]], torch.tensor(np.argsort(order))


def make_batch(B: int, n: int, device: str, seed: int = 0):
    """B copies of one synthetic mesh pair, each with its target samples shuffled anew.

    Returns ``[fs, ft, ds, dt]`` (float32 on ``device``) and ``truth [B, n]`` (the target
    sample of each source sample)."""
    (fs, ft, ds, dt), truth = _mesh_pair(n, seed)
    gen = torch.Generator().manual_seed(seed)
    out = [[], [], [], []]
    truths = []
    for _ in range(B):
        perm = torch.randperm(n, generator=gen)  # new target sample k = old sample perm[k]
        out[0].append(fs)
        out[1].append(ft[perm])
        out[2].append(ds)
        out[3].append(dt[perm][:, perm])
        truths.append(torch.argsort(perm)[truth])
    tensors = [torch.stack(t).to(device=device, dtype=torch.float32) for t in out]
    return tensors, torch.stack(truths).to(device)


def _sync(device: str) -> None:
    if device == "cuda":
        torch.cuda.synchronize()


# today's float32 internals, kept here so that --baseline can switch back to them
TODAY = (assignment._scaling_block, affinity.GRAM_MIN_RTOL)


def use_baseline(old: bool) -> None:
    """Switch the float32 layer internals between today's paths and the earlier ones (a float32
    SVD for the polar factor, the torch Sinkhorn scaling loop): the same math, for A/B timing."""
    block, rtol = TODAY
    assignment._scaling_block = functools.partial(block, numpy=False) if old else block
    affinity.GRAM_MIN_RTOL = float("inf") if old else rtol


def time_setting(B: int, device: str, repeats: int, baseline: bool = False):
    """Medians (forward wall, forward CPU, fwd+bwd wall, fwd+bwd CPU) and the hard accuracy;
    with ``baseline`` the same for the earlier paths, run alternately, as a second tuple."""
    (fs, ft, ds, dt), truth = make_batch(B, ARGS.samples, device)
    layer = UnifiedSpectralCorrespondence(dim=ARGS.dim, hard=True)
    soft_layer = UnifiedSpectralCorrespondence(dim=ARGS.dim, hard=False)

    def forward():
        return layer(fs, ft, ds, dt)

    def forward_backward():
        f_s = fs.clone().requires_grad_(True)
        f_t = ft.clone().requires_grad_(True)
        res = soft_layer(f_s, f_t, ds, dt)
        picked = torch.gather(res.soft, 2, truth.unsqueeze(-1)).clamp_min(1e-12)
        (-picked.log().mean()).backward()
        return res

    modes = (False, True) if baseline else (False,)
    samples = {old: ([], [], [], []) for old in modes}
    accuracy = {}
    for run in range(repeats + 1):  # the first run warms up
        for old in modes if run % 2 else modes[::-1]:  # alternate which path goes first
            if baseline:
                use_baseline(old)
            _sync(device)
            t0, c0 = time.perf_counter(), time.process_time()
            res = forward()
            _sync(device)
            t1, c1 = time.perf_counter(), time.process_time()
            forward_backward()
            _sync(device)
            t2, c2 = time.perf_counter(), time.process_time()
            if run:
                for column, value in zip(samples[old], (t1 - t0, c1 - c0, t2 - t1, c2 - c1)):
                    column.append(value)
            accuracy[old] = float((res.index == truth).float().mean())
    if baseline:
        use_baseline(False)
    rows = [
        tuple(statistics.median(c) for c in samples[old]) + (accuracy[old],) for old in modes
    ]
    return rows[0], (rows[1] if baseline else None)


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
                today, before = time_setting(B, device, ARGS.repeats, ARGS.baseline)
                for label, row in ((device, today), (f"{device}, earlier paths", before)):
                    if row is None:
                        continue
                    fwd, fwd_cpu, both, both_cpu, acc = row
                    print(
                        f"| {label} | {B} | {fwd:.3f} | {fwd_cpu:.3f} | {both:.3f} "
                        f"| {both_cpu:.3f} | {both / fwd:.2f} | {acc:.3f} |",
                        flush=True,
                    )
                if before is not None:
                    print(
                        f"today / earlier at B = {B}: forward {today[0] / before[0]:.2f}, "
                        f"fwd+bwd {today[2] / before[2]:.2f}",
                        flush=True,
                    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
