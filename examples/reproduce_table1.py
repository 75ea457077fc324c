"""Reproduce the paper's Table 1: brute-force ``2^k k!`` alignment time, next to the unified
embedding's time on the same samples.

Samples: geodesic farthest-point samples (heat method) on two real meshes, by default the
independently remeshed camel frames 01 and 02 of ``../shared/data`` (about 5K vertices each;
the first ``n`` FPS samples are an FPS set of ``n``). Per shape the Jain-Zhang embedding is
the top-``k`` eigenvectors of the samples' geodesic affinity
(:func:`unispec_torch.baselines.geodesic_affinity_embedding`); the timed step is
:func:`unispec_torch.baselines.brute_force_alignment` (all ``2^k k!`` candidates scored by
the chamfer cost, exhaustively). The unified embedding's time is that of
:func:`unispec_torch.functional.unified_spectral_correspondence` on the same samples (SLH
affinity + spatial affinities + embedding + linear assignment, no alignment at all), with
HKS + geodesic-field signatures (the field uses the first 6 samples as stand-in anchors: the
content does not change the time).

Every figure is the median of ``--repeats`` runs after one untimed warm-up per ``k`` (which
also compiles the fused search kernel); threads are set explicitly before numpy and torch
load. Run::

    python examples/reproduce_table1.py --threads 1 --repeats 3
"""

from __future__ import annotations

import argparse
import os
import sys


def _parse() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="intra-op threads (default 1: on a shared 2-core machine more threads spin-wait)",
    )
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per cell (median)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 200, 300, 400])
    parser.add_argument("--ks", type=int, nargs="+", default=[3, 4, 5, 6])
    parser.add_argument(
        "--backend",
        default="per-cell",
        choices=["per-cell", "compiled", "eager", "auto"],
        help="search backend; per-cell (default): eager below 2^22 distance entries "
        "(where the compiled kernel's call overhead dominates), compiled above",
    )
    parser.add_argument("--source", default=None, help="mesh file (default camel frame 01)")
    parser.add_argument("--target", default=None, help="mesh file (default camel frame 02)")
    parser.add_argument("--dim", type=int, default=10, help="unified embedding dimension")
    return parser.parse_args()


ARGS = _parse()
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = str(ARGS.threads)

import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(ARGS.threads)

from unispec_torch.baselines import (  # noqa: E402
    brute_force_alignment,
    geodesic_affinity_embedding,
    num_alignment_candidates,
)
from unispec_torch.functional import (  # noqa: E402
    combine_signature_pair,
    geodesic_field,
    heat_kernel_signature,
    unified_spectral_correspondence,
)
from unispec_torch.mesh import (  # noqa: E402
    GeodesicSolver,
    compute_operators,
    farthest_point_sampling,
    load_mesh,
)

#: The paper's Table 1 (seconds; Intel Core 2 Quad, C++).
PAPER = {
    100: {3: 0.11, 4: 0.72, 5: 6.8, 6: 73.2},
    200: {3: 0.21, 4: 1.8, 5: 16.25, 6: 180.0},
    300: {3: 0.38, 4: 2.5, 5: 20.0, 6: 208.0},
    400: {3: 0.42, 4: 2.99, 5: 31.6, 6: 367.8},
}
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def prepare(path: Path, n: int) -> dict:
    """FPS samples, their pairwise geodesics and scaled log-HKS (float64 tensors)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mesh = load_mesh(path)
    solver = GeodesicSolver(mesh)
    idx, dist = farthest_point_sampling(mesh, n, solver=solver)
    pairwise = dist[:, idx]
    pairwise = 0.5 * (pairwise + pairwise.T)
    ops = compute_operators(mesh, k=100).to_torch(dtype=torch.float64)
    hks = heat_kernel_signature(ops["evals"][None], ops["evecs"][None], scaled=True, log=True)
    return {
        "name": mesh.name or path.stem,
        "vertices": mesh.num_vertices,
        "dist": torch.from_numpy(pairwise),
        "hks": hks[0, torch.from_numpy(idx)],
    }


def median_time(fn, repeats: int) -> float:
    """Median wall time; cells under 0.2 s get 5x the runs (load spikes dominate them)."""
    times = []
    while len(times) < repeats or (len(times) < 5 * repeats and np.median(times) < 0.2):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def backend_for(n: int, m: int, k: int) -> str:
    if ARGS.backend != "per-cell":
        return ARGS.backend
    return "eager" if num_alignment_candidates(k) * n * m < (1 << 22) else "compiled"


def unified_inputs(shape_s: dict, shape_t: dict, n: int):
    d_s = shape_s["dist"][:n, :n][None]
    d_t = shape_t["dist"][:n, :n][None]
    field_s = geodesic_field(d_s[:, :, :6], d_s.amax((1, 2)))
    field_t = geodesic_field(d_t[:, :, :6], d_t.amax((1, 2)))
    f_s, f_t = combine_signature_pair(
        shape_s["hks"][:n][None], field_s, shape_t["hks"][:n][None], field_t, 3.0
    )
    return f_s, f_t, d_s, d_t


def main() -> int:
    source = Path(ARGS.source) if ARGS.source else SHARED / "camel_gallop" / "camel-gallop-01.off"
    target = Path(ARGS.target) if ARGS.target else SHARED / "camel_gallop" / "camel-gallop-02.off"
    if not source.exists() or not target.exists():
        print(f"meshes not found: {source}, {target}", file=sys.stderr)
        return 1
    n_max = max(ARGS.sizes)
    t0 = time.perf_counter()
    shape_s, shape_t = prepare(source, n_max), prepare(target, n_max)
    print(
        f"samples: geodesic FPS on {shape_s['name']} ({shape_s['vertices']} vertices) and "
        f"{shape_t['name']} ({shape_t['vertices']} vertices), prepared in "
        f"{time.perf_counter() - t0:.1f} s"
    )
    print(
        f"torch {torch.__version__}, {ARGS.threads} thread(s), backend={ARGS.backend}, "
        f"median of {ARGS.repeats} runs; CPU: {os.cpu_count()} logical cores (shared machine)"
    )

    # embeddings per size and k (not timed in Table 1, reported separately)
    embeddings, embed_times = {}, {}
    for n in ARGS.sizes:
        for k in ARGS.ks:
            d_s = shape_s["dist"][:n, :n][None].float()
            d_t = shape_t["dist"][:n, :n][None].float()
            embed_times[n, k] = median_time(
                lambda d_s=d_s, k=k: geodesic_affinity_embedding(d_s, k), ARGS.repeats
            )
            embeddings[n, k] = (
                geodesic_affinity_embedding(d_s, k)[0],
                geodesic_affinity_embedding(d_t, k)[0],
            )

    warmups = {}
    for k in ARGS.ks:  # one untimed run per k and backend used: compiles the kernel
        start = time.perf_counter()
        for backend in sorted({backend_for(n, n, k) for n in ARGS.sizes}):
            e_s, e_t = embeddings[min(ARGS.sizes), k]
            brute_force_alignment(e_s, e_t, backend=backend)
        warmups[k] = time.perf_counter() - start

    ours, used = {}, {}
    for n in ARGS.sizes:
        for k in ARGS.ks:
            e_s, e_t = embeddings[n, k]
            used[n, k] = backend = backend_for(n, n, k)
            ours[n, k] = median_time(
                lambda e_s=e_s, e_t=e_t, b=backend: brute_force_alignment(e_s, e_t, backend=b),
                ARGS.repeats,
            )

    unified, unified32 = {}, {}
    for n in ARGS.sizes:
        inputs = unified_inputs(shape_s, shape_t, n)
        for table, dtype in ((unified, torch.float64), (unified32, torch.float32)):
            cast = tuple(t.to(dtype) for t in inputs)
            run = lambda x=cast: (  # noqa: E731
                unified_spectral_correspondence(*x, dim=ARGS.dim, soft=False, hard=True)
            )
            run()  # warm-up
            table[n] = median_time(run, ARGS.repeats)

    print()
    print("Table 1: brute-force alignment time in seconds (ours | paper | paper / ours)")
    header = "| #f | " + " | ".join(f"k={k} ({num_alignment_candidates(k)} cases)" for k in ARGS.ks)
    print(
        header + " | unified embedding, float64 (float32) | unified / our k=4 "
        "| unified / paper k=4 |"
    )
    print("|" + "---|" * (len(ARGS.ks) + 4))
    ok_bf, ok_unified, ok_unified_ours = True, True, True
    for n in ARGS.sizes:
        cells = []
        for k in ARGS.ks:
            paper = PAPER.get(n, {}).get(k)
            if paper is None:
                cells.append(f"{ours[n, k]:.4f}")
                continue
            ratio = paper / ours[n, k]
            ok_bf &= ratio >= 10
            cells.append(f"{ours[n, k]:.4f} \\| {paper:g} \\| {ratio:.0f}x")
        row = f"| {n} | " + " | ".join(cells)
        our_k4 = ours.get((n, 4))
        paper_k4 = PAPER.get(n, {}).get(4)
        vs_ours = f"{unified[n] / our_k4:.2f}" if our_k4 else "-"
        vs_paper = f"{unified[n] / paper_k4:.3f}" if paper_k4 else "-"
        if paper_k4:
            ok_unified &= unified[n] < paper_k4
        if our_k4:
            ok_unified_ours &= unified[n] < our_k4
        print(f"{row} | {unified[n]:.4f} ({unified32[n]:.4f}) | {vs_ours} | {vs_paper} |")
    print()
    print(
        "embedding time (top-k eigenvectors of one shape's geodesic affinity, s): "
        + ", ".join(f"n={n}: {embed_times[n, max(ARGS.ks)]:.4f}" for n in ARGS.sizes)
    )
    print("backend per cell: " + ", ".join(f"{n}/k={k}: {b}" for (n, k), b in used.items()))
    print(
        "warm-up (first call per k, includes compiling): "
        + ", ".join(f"k={k}: {t:.1f} s" for k, t in warmups.items())
    )
    print(f"target: every cell >= 10x faster than the paper: {'met' if ok_bf else 'NOT met'}")
    print(
        "target: unified embedding faster than the paper's k=4 cell at every size: "
        f"{'met' if ok_unified else 'NOT met'}; than our own k=4 cell: "
        f"{'met' if ok_unified_ours else 'NOT met'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
