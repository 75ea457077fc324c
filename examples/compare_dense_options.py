"""Compare dense-step options on a collection: each pair matched once, its dense map per option set.

The sparse match (of `--preset`, `default` unless told) is the same for every option set, so
the differences are the dense step's alone. Each option set is a JSON object of keywords of
:func:`unispec_torch.dense.dense_from_match` (for example ``{"num_subset": 3000}`` or
``{"fine_step": 8, "fine_from": 100}``; ``{}`` is today's default). Scored as the field
scores (mean geodesic error on every ground-truth point / sqrt(target area), x100); the
per-pair rows go to ``--output`` (resumable: pairs already there are skipped), then a table
of means, seconds and better/worse counts against the first option set, over the pairs of
this run that have every set. The dense bases are computed with the prepared shapes, so the
seconds are the dense step's own (an option set with another ``eigenpairs`` than the
default's also pays its eigensolve).

Usage::

    python examples/compare_dense_options.py ../shared/data/tosca_r --pairs PAIRS.txt \\
        --options '{}' '{"num_subset": 3000}' --output dense_options.csv
    python examples/compare_dense_options.py ../shared/data/faust_r --pairs PAIRS.txt \\
        --preset learned --options '{}' '{"descriptor_weight": 4}'
"""

from __future__ import annotations

import argparse

from _threads import set_thread_variables  # noqa: E402  (before numpy)

set_thread_variables()

import csv  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402


def _parse() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="collection folder (meshes + corres/)")
    parser.add_argument("--pairs", type=Path, default=None, help="pair list (default pairs.txt)")
    parser.add_argument("--options", nargs="+", default=["{}"], help="JSON option sets")
    parser.add_argument("--output", type=Path, default=Path("dense_options.csv"))
    parser.add_argument("--limit", type=int, default=None, help="first N pairs only")
    parser.add_argument("--preset", default="default", help="matcher preset of the matches")
    parser.add_argument("--weights", default=None, help="checkpoint of --preset learned")
    return parser.parse_args()


def main() -> int:
    args = _parse()
    from unispec_torch.data.collection import ShapeCollection
    from unispec_torch.dense import dense_from_match
    from unispec_torch.matching import ShapeMatcher
    from unispec_torch.mesh import GeodesicSolver, load_mesh
    from unispec_torch.metrics import dense_point_predictions, template_point_errors

    torch.set_num_threads(1)
    option_sets = [json.loads(text) for text in args.options]
    names = [json.dumps(o, sort_keys=True) for o in option_sets]
    collection = ShapeCollection(args.folder, pairs=args.pairs)
    pairs = list(collection)[: args.limit]
    wanted = {(p.source, p.target) for p in pairs}
    rows = []
    new_file = not args.output.exists() or args.output.stat().st_size == 0
    if not new_file:
        with open(args.output, newline="") as f:
            rows = [
                r for r in csv.DictReader(f)
                if r["options"] in names and (r["source"], r["target"]) in wanted
            ]
    done = {(r["source"], r["target"], r["options"]) for r in rows}
    # the dense bases come with the prepared shapes (once per mesh), outside the timings
    extra = {"weights": args.weights} if args.weights else {}
    matcher = ShapeMatcher(args.preset, prepare_dense=True, **extra)
    prepared = {}

    def prepare(name, path):
        if name not in prepared:
            prepared[name] = matcher.prepare(load_mesh(path))
        return prepared[name]

    with open(args.output, "w" if new_file else "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["source", "target", "options", "error", "seconds"])
        if new_file:
            writer.writeheader()
            f.flush()
        for number, pair in enumerate(pairs, 1):
            todo = [
                (options, name)
                for options, name in zip(option_sets, names)
                if (pair.source, pair.target, name) not in done
            ]
            if not todo:
                continue
            result = matcher.match(
                prepare(pair.source, pair.source_path), prepare(pair.target, pair.target_path)
            )
            gt_source = result.source_mesh.from_input(pair.gt_source)
            gt_target = result.target_mesh.from_input(pair.gt_target)
            solver = GeodesicSolver(result.target_mesh)
            for options, name in todo:
                clock = time.perf_counter()
                point_map = dense_from_match(result, **options)
                seconds = time.perf_counter() - clock
                predicted = dense_point_predictions(gt_source, point_map)
                error = template_point_errors(solver, predicted, gt_target).mean
                row = dict(source=pair.source, target=pair.target, options=name,
                           error=f"{100 * error:.4f}", seconds=f"{seconds:.2f}")
                writer.writerow(row)
                f.flush()
                rows.append(row)
            print(f"[{number}/{len(pairs)}] {pair.source} -> {pair.target}", flush=True)
    _print_table(rows, names)
    return 0


def _print_table(rows, names) -> None:
    by = {(r["source"], r["target"], r["options"]): r for r in rows}
    keys = sorted({(r["source"], r["target"]) for r in rows})
    complete = [k for k in keys if all((*k, n) in by for n in names)]
    print(f"{len(complete)} pairs with every option set; x100 mean error / sqrt(area)")
    print("| options | mean | median seconds | better / worse than the first |")
    print("|---|---|---|---|")
    first = [float(by[(*k, names[0])]["error"]) for k in complete]
    for name in names:
        errors = [float(by[(*k, name)]["error"]) for k in complete]
        seconds = [float(by[(*k, name)]["seconds"]) for k in complete]
        better = sum(e < f for e, f in zip(errors, first))
        worse = sum(e > f for e, f in zip(errors, first))
        mean = statistics.fmean(errors) if errors else float("nan")
        median = statistics.median(seconds) if seconds else float("nan")
        print(f"| `{name}` | {mean:.3f} | {median:.2f} | {better} / {worse} |")


if __name__ == "__main__":
    raise SystemExit(main())
