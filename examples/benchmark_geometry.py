"""Benchmark of the per-mesh geometry core: load, Laplacian, eigenpairs, geodesics, FPS.

Every mesh runs in its own subprocess (so peak memory is per mesh) with the thread counts set
before numpy is imported. Each stage is timed ``--runs`` times and the median is printed;
peak memory is measured in one extra run: ``tracemalloc`` (numpy / Python allocations) and
the subprocess's ``ru_maxrss`` (everything, including the interpreter and imported libraries).

Stages (seconds):

- ``load``: :func:`load_mesh` (read, validate, repair, orient).
- ``laplacian``: robust Laplacian + lumped mass.
- ``eig``: ``--k`` eigenpairs (shift-invert Lanczos, mixed precision: the default).
- ``eig64``: the same in float64 throughout (``precision="double"``): the baseline of
  ``eig`` in the same process; not part of ``pipeline`` or ``all``.
- ``solver``: :class:`GeodesicSolver` precomputation (heat method).
- ``geod``: distances from ``--samples`` random sources (``solver.distances``).
- ``fps``: ``--samples``-point farthest-point sampling from the extremity; it returns the
  distances from its samples, i.e. the same amount of geodesic work as ``geod``.
- ``pipeline``: load + laplacian + eig + solver + fps, what a caller needing operators,
  samples and the samples' distance fields pays (``geod`` is then not needed).

Every stage is single-threaded (ARPACK runs with one BLAS thread anyway), so the default is
``--threads 1``: on the shared 2-core machine two BLAS threads only added spinning
(michael1 pipeline 17.0 CPU-s with 2 threads vs 15.0 with 1).

Run::

    python examples/benchmark_geometry.py                # the three shared meshes, 3 runs
    python examples/benchmark_geometry.py --runs 5 --threads 2 path/to/mesh.off
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from _threads import thread_environment

REPO = Path(__file__).resolve().parents[1]
DEFAULT_MESHES = [
    "camel_gallop/camel-gallop-01.off",
    "tosca/cat0.off",
    "tosca/michael1.off",
]
STAGES = ["load", "laplacian", "eig", "eig64", "solver", "geod", "fps"]


def _worker(path: str, runs: int, k: int, samples: int, threads: int) -> dict:
    import resource
    import statistics
    import time
    import tracemalloc
    import warnings

    import numpy as np
    import torch

    torch.set_num_threads(threads)
    sys.path.insert(0, str(REPO))
    import trimesh  # noqa: F401  (imported once up front: not part of the load timing)

    from unispec_torch.mesh import (
        GeodesicSolver,
        MeshRepairWarning,
        connected_components,
        farthest_point_sampling,
        laplacian,
        laplacian_eigenpairs,
        load_mesh,
    )

    warnings.simplefilter("ignore", MeshRepairWarning)

    def one_run() -> tuple[dict, dict, object]:
        wall, cpu = {}, {}

        def timed(stage, fn):
            w, c = time.perf_counter(), time.process_time()
            out = fn()
            wall[stage] = time.perf_counter() - w
            cpu[stage] = time.process_time() - c
            return out

        mesh = timed("load", lambda: load_mesh(path))
        L, mass = timed("laplacian", lambda: laplacian(mesh, method="robust"))
        _, labels = connected_components(mesh)
        evals, evecs = timed(
            "eig", lambda: laplacian_eigenpairs(L, mass, k, component_labels=labels)
        )
        timed(
            "eig64",
            lambda: laplacian_eigenpairs(L, mass, k, component_labels=labels, precision="double"),
        )
        solver = timed("solver", lambda: GeodesicSolver(mesh))
        sources = np.random.default_rng(0).choice(mesh.num_vertices, samples, replace=False)
        dist = timed("geod", lambda: solver.distances(sources))
        del dist
        _, fps_dist = timed("fps", lambda: farthest_point_sampling(mesh, samples, solver=solver))
        assert np.isfinite(fps_dist).all() and np.isfinite(evecs).all()
        return wall, cpu, mesh

    walls, cpus = [], []
    load_before = os.getloadavg()[0]
    for _ in range(runs):
        wall, cpu, mesh = one_run()
        walls.append(wall)
        cpus.append(cpu)
    tracemalloc.start()
    one_run()
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()

    def medians(records):
        med = {stage: statistics.median(r[stage] for r in records) for stage in STAGES}
        med["pipeline"] = sum(med[s] for s in ("load", "laplacian", "eig", "solver", "fps"))
        med["all"] = sum(med[s] for s in STAGES if s != "eig64")
        return med

    median, median_cpu = medians(walls), medians(cpus)
    all_times = walls
    return {
        "mesh": Path(path).stem,
        "vertices": mesh.num_vertices,
        "faces": mesh.num_faces,
        "median": median,
        "median_cpu": median_cpu,
        "load_average": [load_before, os.getloadavg()[0]],
        "spread": {
            stage: [min(t[stage] for t in all_times), max(t[stage] for t in all_times)]
            for stage in STAGES
        },
        "tracemalloc_peak_mib": traced_peak / 2**20,
        "maxrss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "backend": GeodesicSolver(mesh).backend,
    }


def _run_subprocess(path: Path, args) -> dict:
    env = thread_environment(args.threads)
    command = [
        sys.executable,
        __file__,
        "--worker",
        str(path),
        "--runs",
        str(args.runs),
        "--k",
        str(args.k),
        "--samples",
        str(args.samples),
        "--threads",
        str(args.threads),
    ]
    out = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("meshes", nargs="*", help="mesh files (default: the shared meshes)")
    parser.add_argument("--data", default=str(REPO.parent / "shared" / "data"))
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--k", type=int, default=100)
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", action="store_true", help="also print the raw results")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(_worker(args.worker, args.runs, args.k, args.samples, args.threads)))
        return
    paths = [Path(p) for p in args.meshes] or [Path(args.data) / m for m in DEFAULT_MESHES]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        sys.exit(f"missing mesh files: {missing}")
    print(
        f"geometry benchmark: medians of {args.runs} runs, k={args.k}, {args.samples} samples, "
        f"{args.threads} threads (seconds; memory in MiB)"
    )
    header = ["mesh", "N"] + STAGES + ["pipeline", "all", "tracemalloc", "maxrss"]
    results = [_run_subprocess(path, args) for path in paths]
    for title, key in (("wall-clock", "median"), ("CPU time of the process", "median_cpu")):
        print(f"\n{title} (s):")
        print("| " + " | ".join(header) + " |")
        print("|" + "---|" * len(header))
        for r in results:
            m = r[key]
            row = [r["mesh"], f"{r['vertices']:,}"] + [f"{m[s]:.2f}" for s in STAGES]
            row += [f"{m['pipeline']:.2f}", f"{m['all']:.2f}"]
            row += [f"{r['tracemalloc_peak_mib']:.0f}", f"{r['maxrss_mib']:.0f}"]
            print("| " + " | ".join(row) + " |", flush=True)
    print(
        "load average (1 min) before/after each mesh: "
        + ", ".join(
            f"{r['mesh']}={r['load_average'][0]:.1f}/{r['load_average'][1]:.1f}" for r in results
        )
    )
    print(
        "eig / eig64 (CPU): "
        + ", ".join(
            f"{r['mesh']}={r['median_cpu']['eig'] / r['median_cpu']['eig64']:.2f}" for r in results
        )
    )
    print("heat backends: " + ", ".join(f"{r['mesh']}={r['backend']}" for r in results))
    if args.json:
        print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
