"""Time the matcher stage by stage against the naive preprocessing floor, in one process.

The floor of a pair is what any method of this kind pays before it matches anything, done
the plain way on both meshes: the robust Laplacian (``robust_laplacian``), scipy ``eigsh``
with k = 50 (shift-invert, float64) and potpourri3d heat-method distances from 200 sources,
one solve each. Each case runs in its own subprocess (so its peak memory is its own), the
floor first and then the pipeline, ``--repeats`` times; the table gives medians of wall
seconds, the stages of ``MatchResult.timings`` (both meshes summed for the per-shape stages),
the dense step when asked, the ratio pipeline / floor and the peak resident memory.

Variants: ``now`` (the defaults), ``batched`` (``geodesics="batched"``: graph-picked FPS and
batched heat fields), ``parallel`` (``prepare_workers=2``: the two meshes prepared in forked
processes at once; the floor stays serial), ``fast`` (both), ``before`` (the dense step's
ZoomOut ``step=2``: the dense path before the speed work of docs/results.md, "Speed"),
``dense100`` (the dense step on 100 eigenpairs, the default before the tenth session),
``subset4000`` (ZoomOut on 4000-vertex subsets, the default before the eleventh), ``noscreen``
(the reversed-region recomputation made in full, without the cheap screen of the fourteenth
session), ``spectral`` (the dense step without the learned features, the default before the
sixteenth session), ``cli``
(what ``match --dense`` runs: ``prepare_workers=2`` and ``prepare_dense``, the dense basis
solved in the two workers, the anchor polish's moves and the dense step on every core,
``--dense-threads``, and the relaxed anchor search started beside stages 3-4,
``speculate_relaxed``) and ``cli1`` (the same with the polish and the dense step on one
thread, and no speculation).

    python examples/benchmark_pipeline.py --repeats 3
    python examples/benchmark_pipeline.py --cases faust --variants now batched before
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from _threads import set_thread_variables

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
CASES = {
    # name: (source, target, dense)
    "faust": ("faust_r/tr_reg_000.off", "faust_r/tr_reg_001.off", True),
    "michael": ("tosca/michael1.off", "tosca/michael2.off", False),
}
STAGES = ("load", "operators", "sampling", "signatures", "dense operators", "dense features",
          "anchors", "correspondence", "refinement", "second_opinion")


def _floor(paths) -> float:
    """Seconds of the naive floor on both meshes (module docstring)."""
    import time

    import numpy as np
    import potpourri3d as pp3d
    import robust_laplacian
    import scipy.sparse.linalg as sla

    from unispec_torch.mesh import load_mesh

    meshes = [load_mesh(p) for p in paths]  # loading is not part of the floor
    start = time.perf_counter()
    for mesh in meshes:
        stiffness, mass = robust_laplacian.mesh_laplacian(mesh.vertices, mesh.faces)
        sla.eigsh(stiffness, k=50, M=mass, sigma=-1e-8, which="LM")
        solver = pp3d.MeshHeatMethodDistanceSolver(mesh.vertices, mesh.faces)
        for source in np.linspace(0, mesh.num_vertices - 1, 200).astype(int):
            solver.compute_distance(int(source))
    return time.perf_counter() - start


def _run_case(case: str, variant: str) -> dict:
    """One floor and one pipeline run (in this process); seconds and peak memory."""
    import resource
    import time
    import warnings

    import torch

    from unispec_torch._threads import torch_threads, usable_cores
    from unispec_torch.cli import match_execution
    from unispec_torch.dense import dense_from_match
    from unispec_torch.matching import ShapeMatcher

    torch.set_num_threads(1)
    source, target, dense = CASES[case]
    paths = [DATA / source, DATA / target]
    row = {"floor": _floor(paths)}
    overrides = {
        "now": {},
        "batched": {"geodesics": "batched"},
        "parallel": {"prepare_workers": 2},
        "fast": {"geodesics": "batched", "prepare_workers": 2},
        "before": {},
        "dense100": {"dense_eigenpairs": 100},
        "cli": match_execution(dense),
        "cli1": {"prepare_workers": 2, "prepare_dense": dense},
        "subset4000": {},
        "noscreen": {"dense_reversed_screen_eigenpairs": None},
        "spectral": {"dense_descriptors": None},
    }[variant]
    # the dense step's options of the variants that time an earlier dense step
    dense_options = {"before": {"step": 2}, "subset4000": {"num_subset": 4000}}.get(variant, {})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # convergence / doubt warnings are not timed here
        start = time.perf_counter()
        result = ShapeMatcher(**overrides).match(*paths)
        if dense:
            clock = time.perf_counter()
            with torch_threads(usable_cores() if variant == "cli" else 1):  # as the CLI
                dense_from_match(result, **dense_options)
            row["dense"] = time.perf_counter() - clock
        row["total"] = time.perf_counter() - start
    for stage in STAGES:
        row[stage] = float(result.timings.get(stage, 0.0))
    row["peak_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    return row


def _parse() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument(
        "--variants",
        nargs="+",
        default=["now"],
        choices=["now", "batched", "parallel", "fast", "before", "dense100", "cli", "cli1",
                 "subset4000", "noscreen", "spectral"],
    )
    parser.add_argument("--repeats", type=int, default=3, help="runs per case and variant")
    parser.add_argument("--threads", type=int, default=1, help="torch and BLAS threads")
    parser.add_argument("--child", nargs=2, metavar=("CASE", "VARIANT"), help=argparse.SUPPRESS)
    return parser.parse_args()


def main() -> int:
    args = _parse()
    set_thread_variables(args.threads)
    if args.child:
        print(json.dumps(_run_case(*args.child)))
        return 0
    if not DATA.is_dir():
        print(f"no shared data at {DATA}", file=sys.stderr)
        return 2
    columns = ["floor", "total", "dense", *STAGES]
    print("| case | variant | " + " | ".join(columns) + " | total / floor | peak GiB |")
    print("|" + "---|" * (len(columns) + 4))
    for case in args.cases:
        for variant in args.variants:
            runs = []
            for _ in range(args.repeats):
                out = subprocess.run(
                    [sys.executable, __file__, "--threads", str(args.threads),
                     "--child", case, variant],
                    capture_output=True, text=True, check=True, env=dict(os.environ),
                )
                runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
                print(f"  {case} {variant}: {runs[-1]['total']:.2f} s", file=sys.stderr)
            med = {k: statistics.median(r.get(k, 0.0) for r in runs) for k in runs[0]}
            ratio = statistics.median(r["total"] / r["floor"] for r in runs)
            cells = [f"{med.get(c, 0.0):.2f}" for c in columns]
            print(f"| {case} | {variant} | " + " | ".join(cells)
                  + f" | {ratio:.2f} | {med['peak_gib']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
