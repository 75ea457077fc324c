"""Reproduce the paper's Table 1: brute-force ``2^k k!`` alignment time, next to the unified
embedding's time on the same samples.

Samples: geodesic farthest-point samples (heat method) on two real meshes, by default the
independently remeshed camel frames 01 and 02 of ``../shared/data`` (about 5K vertices each;
the first ``n`` FPS samples are an FPS set of ``n``). Per shape the Jain-Zhang embedding is
the top-``k`` eigenvectors of the samples' geodesic affinity
(:func:`unispec_torch.baselines.geodesic_affinity_embedding`, float32).

What each timed column includes:

- Table 1 cells (what the paper's Table 1 times): the alignment search alone,
  :func:`unispec_torch.baselines.brute_force_alignment` on the two float32 embeddings (all
  ``2^k k!`` candidates scored exactly by the chamfer cost), no embedding, no assignment.
- ``JZ k=4 step``: the whole Jain-Zhang correspondence,
  :func:`unispec_torch.baselines.jain_zhang_correspondence` (both per-shape embeddings, the
  k = 4 search, the cost and the exact linear assignment), float32.
- ``unified step``: :func:`unispec_torch.functional.unified_spectral_correspondence` with
  ``soft=False, hard=True`` (signature bandwidth and Gaussian affinity, SLH, both spatial
  affinities, the unified embedding, the cost and the exact linear assignment; no Sinkhorn,
  no alignment), in float32 (the search's dtype) and float64, HKS + geodesic-field
  signatures (the field uses the first 6 samples as stand-in anchors: the content does not
  change the time). Its breakdown times the same public functions one by one.

Neither side includes the per-mesh preparation (sampling, geodesics, HKS). Every figure is
the median of ``--repeats`` runs (5x as many for cells under 0.2 s) after one untimed
warm-up (which also compiles the fused search kernel), as wall time and as this process's
CPU time (on a shared machine the CPU time is the steadier one); threads are set explicitly
before numpy and torch load. Run::

    python examples/reproduce_table1.py --threads 1 --repeats 5
    python examples/reproduce_table1.py --threads 1 --eigensolver evr   # no Lanczos
"""

from __future__ import annotations

import argparse
import os
import sys

from _threads import set_thread_variables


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
    parser.add_argument(
        "--eigensolver",
        default="auto",
        choices=["auto", "evr"],
        help="forward-only partial eigensolver of both embeddings: auto (Lanczos from "
        "LANCZOS_MIN_NODES rows on, LAPACK syevr below) or evr (syevr at every size)",
    )
    return parser.parse_args()


ARGS = _parse()
set_thread_variables(ARGS.threads)

import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(ARGS.threads)

import unispec_torch.functional.embedding as embedding_module  # noqa: E402
from unispec_torch.baselines import (  # noqa: E402
    brute_force_alignment,
    geodesic_affinity_embedding,
    jain_zhang_correspondence,
    num_alignment_candidates,
)
from unispec_torch.functional import (  # noqa: E402
    combine_signature_pair,
    embedding_cost,
    gaussian_affinity,
    geodesic_field,
    hard_assignment,
    heat_kernel_signature,
    median_nn_bandwidth,
    slh_orthogonalize,
    spatial_affinity,
    unified_spectral_correspondence,
    unified_spectral_embedding,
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


def median_time(fn, repeats: int) -> tuple[float, float]:
    """Median (wall, CPU) seconds; cells under 0.2 s get 5x the runs (load spikes)."""
    walls, cpus = [], []
    while len(walls) < repeats or (len(walls) < 5 * repeats and np.median(walls) < 0.2):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - start)
        cpus.append(time.process_time() - start_cpu)
    return float(np.median(walls)), float(np.median(cpus))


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


def unified_breakdown(f_s, f_t, d_s, d_t) -> dict[str, tuple[float, float]]:
    """The unified step's stages, each timed alone (the same calls, in the same order, as
    :func:`unified_spectral_correspondence` with ``soft=False``)."""
    sigma = median_nn_bandwidth(f_s, f_t)
    r_tilde = gaussian_affinity(f_s, f_t, sigma)
    r = slh_orthogonalize(r_tilde)
    p, q = spatial_affinity(d_s, 0.05), spatial_affinity(d_t, 0.05)
    u_s, u_t, _ = unified_spectral_embedding(p, q, r, dim=ARGS.dim)
    cost = embedding_cost(u_s, u_t)
    stages = {
        "signature affinity": lambda: gaussian_affinity(f_s, f_t, median_nn_bandwidth(f_s, f_t)),
        "SLH (SVD)": lambda: slh_orthogonalize(r_tilde),
        "spatial P, Q": lambda: (spatial_affinity(d_s, 0.05), spatial_affinity(d_t, 0.05)),
        "embedding (2n x 2n)": lambda: unified_spectral_embedding(p, q, r, dim=ARGS.dim),
        "cost + LAP": lambda: hard_assignment(embedding_cost(u_s, u_t)),
    }
    del cost
    for fn in stages.values():
        fn()  # warm-up
    return {name: median_time(fn, ARGS.repeats) for name, fn in stages.items()}


def ms(t: tuple[float, float]) -> str:
    """``CPU ms (wall ms)``."""
    return f"{1e3 * t[1]:.1f} ({1e3 * t[0]:.1f})"


def main() -> int:
    source = Path(ARGS.source) if ARGS.source else SHARED / "camel_gallop" / "camel-gallop-01.off"
    target = Path(ARGS.target) if ARGS.target else SHARED / "camel_gallop" / "camel-gallop-02.off"
    if not source.exists() or not target.exists():
        print(f"meshes not found: {source}, {target}", file=sys.stderr)
        return 1
    if ARGS.eigensolver == "evr":  # read at call time by both embeddings' partial solver
        embedding_module.LANCZOS_MIN_NODES = 1 << 62
    n_max = max(ARGS.sizes)
    t0 = time.perf_counter()
    shape_s, shape_t = prepare(source, n_max), prepare(target, n_max)
    print(
        f"samples: geodesic FPS on {shape_s['name']} ({shape_s['vertices']} vertices) and "
        f"{shape_t['name']} ({shape_t['vertices']} vertices), prepared in "
        f"{time.perf_counter() - t0:.1f} s"
    )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"torch {torch.__version__}, {ARGS.threads} thread(s), backend={ARGS.backend}, "
        f"eigensolver={ARGS.eigensolver} (Lanczos from "
        f"{embedding_module.LANCZOS_MIN_NODES} rows), median of {ARGS.repeats} runs; "
        f"CPU: {os.cpu_count()} logical cores, load average {load:.1f} at start"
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

    jz_step, unified, unified32, breakdown = {}, {}, {}, {}
    for n in ARGS.sizes:
        d_s = shape_s["dist"][:n, :n][None].float()
        d_t = shape_t["dist"][:n, :n][None].float()
        backend = backend_for(n, n, 4)
        run_jz = lambda d_s=d_s, d_t=d_t, b=backend: (  # noqa: E731
            jain_zhang_correspondence(d_s, d_t, k=4, backend=b)
        )
        run_jz()  # warm-up
        jz_step[n] = median_time(run_jz, ARGS.repeats)
        inputs = unified_inputs(shape_s, shape_t, n)
        for table, dtype in ((unified, torch.float64), (unified32, torch.float32)):
            cast = tuple(t.to(dtype) for t in inputs)
            run = lambda x=cast: (  # noqa: E731
                unified_spectral_correspondence(*x, dim=ARGS.dim, soft=False, hard=True)
            )
            run()  # warm-up
            table[n] = median_time(run, ARGS.repeats)
            breakdown[n, dtype] = unified_breakdown(*cast)

    print()
    print("Table 1: brute-force alignment search, wall seconds (ours | paper | paper / ours)")
    print("| #f | " + " | ".join(f"k={k} ({num_alignment_candidates(k)})" for k in ARGS.ks) + " |")
    print("|---" * (len(ARGS.ks) + 1) + "|")
    ok_bf = True
    for n in ARGS.sizes:
        cells = []
        for k in ARGS.ks:
            paper = PAPER.get(n, {}).get(k)
            if paper is None:
                cells.append(f"{ours[n, k][0]:.4f}")
                continue
            ratio = paper / ours[n, k][0]
            ok_bf &= ratio >= 10
            cells.append(f"{ours[n, k][0]:.4f} \\| {paper:g} \\| {ratio:.0f}x")
        print(f"| {n} | " + " | ".join(cells) + " |")
    print()
    print(
        "Same cells, CPU ms of this process (wall ms): "
        + "; ".join(f"{n}/k={k}: {ms(ours[n, k])}" for n in ARGS.sizes for k in ARGS.ks)
    )

    print()
    print(
        "Table 1b: the unified step against the k=4 search, CPU ms (wall ms), medians; "
        "ratios of CPU times in this process"
    )
    print(
        "| #f | k=4 search (f32) | JZ k=4 step (f32) | unified step f32 | unified step f64 "
        "| unified f32 / k=4 search | unified f32 / JZ k=4 step | unified f64 / paper k=4 |"
    )
    print("|---" * 8 + "|")
    met_paper, met_search, met_step = [], [], []
    for n in ARGS.sizes:
        search = ours.get((n, 4))
        paper_k4 = PAPER.get(n, {}).get(4)
        vs_search = unified32[n][1] / search[1] if search else float("nan")
        vs_step = unified32[n][1] / jz_step[n][1]
        vs_paper = unified[n][0] / paper_k4 if paper_k4 else float("nan")
        met_search.append((n, vs_search))
        met_step.append((n, vs_step))
        if paper_k4:
            met_paper.append((n, vs_paper))
        print(
            f"| {n} | {ms(search) if search else '-'} | {ms(jz_step[n])} | {ms(unified32[n])} "
            f"| {ms(unified[n])} | {vs_search:.2f} | {vs_step:.2f} | {vs_paper:.3f} |"
        )

    print()
    print("Table 1c: the unified step's stages, each timed alone, CPU ms (wall ms)")
    names = list(next(iter(breakdown.values())))
    print("| #f | dtype | " + " | ".join(names) + " | sum of stages | whole step |")
    print("|---" * (len(names) + 4) + "|")
    for (n, dtype), stages in breakdown.items():
        total = unified[n] if dtype == torch.float64 else unified32[n]
        stage_sum = sum(t[1] for t in stages.values())
        print(
            f"| {n} | {str(dtype).removeprefix('torch.')} | "
            + " | ".join(ms(stages[name]) for name in names)
            + f" | {1e3 * stage_sum:.1f} | {ms(total)} |"
        )
    print()
    print(
        "embedding time (top-k eigenvectors of one shape's geodesic affinity, CPU ms (wall)): "
        + ", ".join(f"n={n}: {ms(embed_times[n, max(ARGS.ks)])}" for n in ARGS.sizes)
    )
    print("backend per cell: " + ", ".join(f"{n}/k={k}: {b}" for (n, k), b in used.items()))
    print(
        "warm-up (first call per k, includes compiling): "
        + ", ".join(f"k={k}: {t:.1f} s" for k, t in warmups.items())
    )

    def verdict(pairs):
        measured = [(n, r) for n, r in pairs if np.isfinite(r)]
        if not measured:
            return "not measured (run with k = 4 in --ks)"
        bad = [f"n={n}: {r:.2f}x" for n, r in measured if not r < 1]
        return "met" if not bad else "NOT met (" + ", ".join(bad) + ")"

    print(f"target: every cell >= 10x faster than the paper: {'met' if ok_bf else 'NOT met'}")
    print(
        f"target: unified step (f64, wall) faster than the paper's k=4 cell: {verdict(met_paper)}"
    )
    # the reading: the unified *embedding* replaces the alignment search
    met_embedding = [
        (n, breakdown[n, torch.float32]["embedding (2n x 2n)"][1] / ours[n, 4][1])
        for n in ARGS.sizes
        if (n, 4) in ours
    ]
    ratios = ", ".join(f"n={n}: {r:.2f}x" for n, r in met_embedding)
    print(
        "target: unified embedding (f32, CPU) faster than our k=4 search at every size: "
        f"{verdict(met_embedding)} [{ratios}]"
    )
    print(f"        unified step (f32, CPU) faster than our k=4 search: {verdict(met_search)}")
    print(f"        unified step (f32, CPU) faster than our whole JZ k=4 step: {verdict(met_step)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
