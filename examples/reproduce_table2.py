"""Reproduce the paper's Table 2 (matching distortion) on real TOSCA pairs.

For each pair (``cat0 -> cat1`` and ``michael1 -> michael2`` from ``../shared/data`` when
present, plus ``--pair SOURCE TARGET`` pairs sharing vertex order) it matches

- the target with its vertex order shuffled, and
- the target remeshed to about ``--remesh`` vertices (geodesic Voronoi clustering,
  :func:`unispec_torch.pairs.remeshed_pair_target`; ground truth by nearest original vertex)
  and shuffled,

with 200 samples, and prints D_avg, D_max (geodesic error / target diameter, over the matched
samples), the matched fraction, the sampling floor, the flip rate and the time per pair, next
to the published figures, for both presets and the ablations (assignment on the signatures,
on the SLH affinity only, on the unified embedding; the refinement without its spectral
restart and consensus; anchors without orientation).

The first (``default``) run of each pair is end to end with nothing cached and is the timed
one (wall and CPU seconds); the other rows reuse that run's per-mesh preprocessing
(operators, samples, distance fields), so their time column is the pair stage only.

Usage::

    python examples/reproduce_table2.py [--pair S.off T.off] [--quick] [--reverse]
        [--geodesics batched]
"""

from __future__ import annotations

import argparse

from _threads import set_thread_variables  # noqa: E402  (before numpy)

set_thread_variables()

import time  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402

from unispec_torch.matching import ShapeMatcher  # noqa: E402
from unispec_torch.mesh import GeodesicSolver, geodesic_diameter, load_mesh  # noqa: E402
from unispec_torch.metrics import load_symmetry_map  # noqa: E402
from unispec_torch.pairs import (  # noqa: E402
    evaluate_match,
    remeshed_pair_target,
    shuffle_vertices,
)

PUBLISHED = {  # Table 2: (Sahillioglu & Yemez D_avg, D_max), (paper D_avg, D_max)
    "cat": ((0.032, 0.117), (0.024, 0.167)),
    "michael": ((0.031, 0.119), (0.035, 0.165)),
}

VARIANTS = [
    ("default", "default", {}),
    ("paper", "paper", {}),
    ("ablation: LAP on signatures", "default", {"assignment": "signatures", "refine": False}),
    ("ablation: LAP on SLH only", "default", {"assignment": "slh", "refine": False}),
    ("ablation: LAP on embedding", "default", {"refine": False}),
    ("ablation: signatures + refine", "default", {"assignment": "signatures"}),
    ("ablation: no spectral consensus", "default", {"spectral_refine": False}),
    ("ablation: no orientation", "default", {"use_orientation": False}),
    ("ablation: no curvature twin test", "default", {"family_curvature_scale": None}),
]


def shared_pairs(reverse: bool = False):
    """The shared TOSCA pairs; with ``reverse`` also each pair the other way round (target ->
    source: never used to choose a constant). One ``.sym`` serves both poses of a class."""
    root = Path(__file__).resolve().parents[2] / "shared" / "data" / "tosca"
    out = []
    for name, (a, b) in {"cat": ("cat0", "cat1"), "michael": ("michael1", "michael2")}.items():
        if (root / f"{a}.off").is_file():
            sym = root / f"{name}.sym"
            sym = sym if sym.is_file() else None
            out.append((name, root / f"{a}.off", root / f"{b}.off", sym))
            if reverse:
                out.append((f"{name} reversed", root / f"{b}.off", root / f"{a}.off", sym))
    return out


def targets(target, remesh_vertices, seed):
    """(label, target mesh, gt [N_target_input] -> new vertex, mirror map on new target)."""
    shuffled, new_index = shuffle_vertices(target, seed=seed)
    yield "shuffled", shuffled, new_index
    coarse, gt = remeshed_pair_target(target, remesh_vertices, seed=seed)
    yield f"remeshed {coarse.num_vertices}", coarse, gt


def mirror_on(new_target, original, gt, sym):
    if sym is None:
        return None
    from scipy.spatial import cKDTree

    # the original vertex of each new vertex (exact: new vertices are original vertices)
    orig = cKDTree(original.vertices).query(new_target.vertices)[1]
    return gt[sym[orig]]


def row(label, summary, seconds, cpu=None):
    cpu_s = f"{cpu:6.1f}" if cpu is not None else "     -"
    return (
        f"  {label:32s} {summary['D_avg']:.4f} {summary['D_max']:.4f}  "
        f"{summary['matched_fraction']:.3f}  {summary['floor_D_avg']:.4f}/"
        f"{summary['floor_D_max']:.4f}  {summary['flip_rate']:.3f}  {seconds:6.1f} {cpu_s}"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pair", nargs=2, action="append", default=[], metavar=("S", "T"))
    parser.add_argument("--num-samples", type=int, default=200)
    parser.add_argument("--remesh", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=1)
    # one thread: the per-sample work is too small to share, and on the busy 2-core machine a
    # second torch thread made the correspondence stage 3.0 s instead of 0.06 s
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="default and paper presets only")
    parser.add_argument("--geodesics", choices=["sequential", "batched"], default="sequential",
                        help="MatcherConfig.geodesics of every row")
    parser.add_argument(
        "--reverse", action="store_true", help="also each shared pair the other way round"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    pairs = shared_pairs(args.reverse) + [
        (Path(s).stem, Path(s), Path(t), None) for s, t in args.pair
    ]
    variants = VARIANTS[:2] if args.quick else VARIANTS
    header = f"  {'variant':32s} D_avg  D_max   matched floor(avg/max)  flips  wall_s  cpu_s"
    for name, source_path, target_path, sym_path in pairs:
        source = load_mesh(source_path)
        target_in = load_mesh(target_path)
        print(
            f"\n== {name}: {source_path.name} ({source.num_vertices} v) -> {target_path.name} "
            f"({target_in.num_vertices} v); winding repair: source "
            f"{source.report.flipped_faces} faces, target {target_in.report.flipped_faces}"
        )
        if name in PUBLISHED:
            (sy_avg, sy_max), (p_avg, p_max) = PUBLISHED[name]
            print(f"  published: Sahillioglu-Yemez {sy_avg}/{sy_max}, paper {p_avg}/{p_max}")
        sym = load_symmetry_map(sym_path, target_in.num_vertices) if sym_path else None
        for label, target, gt in targets(target_in, args.remesh, args.seed):
            solver = GeodesicSolver(target)
            diameter = geodesic_diameter(solver)
            sym_t = mirror_on(target, target_in, gt, sym)
            print(f" -- target {label} (vertex order shuffled)")
            print(header)
            prepared = None
            for vlabel, preset, overrides in variants:
                matcher = ShapeMatcher(preset, num_samples=args.num_samples,
                                       geodesics=args.geodesics, **overrides)
                wall0, cpu0 = time.perf_counter(), time.process_time()
                if prepared is None:
                    result = matcher.match(source, target)  # end to end, nothing cached
                    prepared = (result.source, result.target)
                    cpu = time.process_time() - cpu0
                else:
                    result = matcher.match(*prepared)
                    cpu = None
                wall = time.perf_counter() - wall0
                summary = evaluate_match(result, gt, sym_t, solver=solver, diameter=diameter)
                print(row(vlabel, summary, wall, cpu), flush=True)
                if preset == "default" and not overrides:
                    stages = ", ".join(f"{k} {v:.1f}" for k, v in result.timings.items())
                    print(f"    [{result.summary()}]\n    [stages (s): {stages}]")


if __name__ == "__main__":
    main()
