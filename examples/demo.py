"""Demo: match the embedded synthetic pair (or two files) and draw the result.

    python examples/demo.py [--source S.off --target T.off] [--output DIR] [--preset paper]

Writes ``DIR/matches.png`` (both shapes, matched samples in the same colour, unmatched as
crosses) and, with ground truth (synthetic pair, or ``--ground-truth identity``),
``DIR/matches_curves.png`` with the cumulative error curves.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "2")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from unispec_torch.matcher import ShapeMatcher  # noqa: E402
from unispec_torch.mesh import load_mesh  # noqa: E402
from unispec_torch.pairs import evaluate_match, ground_truth_on_meshes  # noqa: E402
from unispec_torch.viz import plot_correspondence, plot_error_curves  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--source")
    parser.add_argument("--target")
    parser.add_argument("--ground-truth", default=None)
    parser.add_argument("--symmetry", default=None)
    parser.add_argument("--output", default="demo_output")
    parser.add_argument("--num-samples", type=int, default=200)
    parser.add_argument("--preset", default="default")
    args = parser.parse_args()
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    if args.source:
        source, target = load_mesh(args.source), load_mesh(args.target)
        gt = sym = None
        if args.ground_truth:
            gt, sym = ground_truth_on_meshes(source, target, args.ground_truth, args.symmetry)
    else:
        from unispec_torch.mesh.synthetic import symmetry_map, synthetic_pair

        source, target = synthetic_pair(0)
        gt, sym = np.arange(source.num_vertices), symmetry_map()
    result = ShapeMatcher(args.preset, num_samples=args.num_samples).match(source, target)
    print(result.summary())
    title = f"{source.name} -> {target.name} ({args.preset})"
    plot_correspondence(
        source, target, result.source_samples, result.matches, out / "matches.png", title=title
    )
    print(f"wrote {out / 'matches.png'}")
    if gt is not None:
        summary = evaluate_match(result, gt, sym)
        print(
            f"D_avg {summary['D_avg']:.4f}  D_max {summary['D_max']:.4f} (/diameter), "
            f"matched {summary['matched_fraction']:.3f}, floor {summary['floor_D_avg']:.4f}, "
            f"flip rate {summary['flip_rate']:.3f}"
        )
        plot_error_curves(
            summary["curves"],
            out / "matches_curves.png",
            title=title,
            xlabel="geodesic error / diameter",
        )
        print(f"wrote {out / 'matches_curves.png'}")


if __name__ == "__main__":
    main()
