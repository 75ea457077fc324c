"""Picture the parts a map puts on the wrong side (legs swapped), and what the isometry says.

For collection pairs with ground truth (``.vts`` and ``.sym.vts``), each pair is matched
(``default`` preset, dense map) and drawn on the source mesh: every scored ``.vts`` point
coloured by its error (x100), a red cross on every sample matched nearer the mirror image of
its truth (the sample's nearest ``.vts`` point decides; only where the truth and its mirror lie
more than 3 target sample spacings apart), an orange ring on every matched sample whose
neighbourhood the final dense map reverses (:func:`~unispec_torch.dense.sample_orientation`
below the config's ``dense_reversed_below``). It also prints, per pair, how isometric the found
sample map and the ground truth are on the flipped samples' rows (mean
``|d_S / D_S - d_T / D_T|`` against every matched sample): when the truth is the less
isometric of the two, every geodesic criterion picks the swap.

Run::

    python examples/show_part_flips.py ../shared/data/tosca_r \\
        --pairs horse14:horse7 cat4:cat9 cat3:cat4 horse10:horse14 \\
        --output docs/images/tosca_r_leg_swaps.png
"""

from __future__ import annotations

import argparse
import warnings

from _threads import set_thread_variables  # noqa: E402

set_thread_variables()

import numpy as np  # noqa: E402
import torch  # noqa: E402

from unispec_torch.data import ShapeCollection  # noqa: E402
from unispec_torch.dense import dense_match, sample_orientation  # noqa: E402
from unispec_torch.dense.reversed_regions import nearest_sample_rows  # noqa: E402
from unispec_torch.matching import ShapeMatcher  # noqa: E402
from unispec_torch.mesh import GeodesicSolver  # noqa: E402
from unispec_torch.metrics import dense_point_predictions, template_point_errors  # noqa: E402


def _parse(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("collection", help="a collection folder (meshes, corres/*.vts)")
    parser.add_argument("--pairs", nargs="+", required=True, help="SOURCE:TARGET names")
    parser.add_argument("--points", type=int, default=1000, help="scored .vts points per pair")
    parser.add_argument("--num-samples", type=int, default=None, help="default: the preset's")
    parser.add_argument("--output", default="part_flips.png")
    return parser.parse_args(argv)


def _flipped_samples(result, nearest, points_t, mirror_t) -> np.ndarray:
    """bool ``[n]``: samples matched nearer the mirror of their truth than the truth, where the
    two lie more than 3 target spacings apart (``nearest``: the scored point that stands for
    each sample)."""
    target = result.target
    truth, mirror = points_t[nearest], mirror_t[nearest]
    rows = np.asarray(target.sample_distances)
    at = nearest_sample_rows(target, np.maximum(result.matches, 0))
    apart = rows[nearest_sample_rows(target, truth), mirror] > 3 * target.spacing * target.d_max
    return (rows[at, mirror] < rows[at, truth]) & apart & (result.matches >= 0)


def _row_distortion(result, sample_map, rows) -> float:
    """Mean ``|d_S / D_S - d_T / D_T|`` of ``rows`` against the matched samples (target
    samples ``sample_map``)."""
    source, target = result.source, result.target
    matched = np.flatnonzero(np.asarray(result.matches) >= 0)
    on_s = source.pairwise[np.ix_(rows, matched)] / source.d_max
    on_t = target.pairwise[np.ix_(sample_map[rows], sample_map[matched])] / target.d_max
    return float(np.abs(on_s - on_t).mean())


def main(argv=None) -> int:
    args = _parse(argv)
    pairs = [tuple(p.split(":")) for p in args.pairs]
    collection = ShapeCollection(args.collection, pairs=pairs)
    overrides = {} if args.num_samples is None else {"num_samples": args.num_samples}
    matcher = ShapeMatcher("default", **overrides)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(6 * len(pairs), 11))
    print("| pair | error x100 | flipped samples | reversed (final map) | "
          "distortion of their rows: found / truth |")
    print("|---|---|---|---|---|")
    for column, pair in enumerate(collection):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = matcher.match(pair.source_path, pair.target_path)
            point_map = dense_match(result).point_map
        chosen = np.arange(pair.num_points)
        if args.points < pair.num_points:
            rng = np.random.default_rng(0)
            chosen = np.sort(rng.choice(pair.num_points, args.points, replace=False))
        if pair.sym_target is None:
            raise SystemExit(f"{pair.target}: no mirror ground truth (.sym.vts); it is needed")
        points_s = result.source_mesh.from_input(pair.gt_source[chosen])
        points_t = result.target_mesh.from_input(pair.gt_target[chosen])
        mirror_t = result.target_mesh.from_input(pair.sym_target[chosen])
        known = (points_s >= 0) & (points_t >= 0) & (mirror_t >= 0)  # -1: unknown or removed
        points_s, points_t, mirror_t = points_s[known], points_t[known], mirror_t[known]
        errors = template_point_errors(
            GeodesicSolver(result.target_mesh), dense_point_predictions(points_s, point_map),
            points_t, sym_target=mirror_t,
        )
        nearest = np.argmin(np.asarray(result.source.sample_distances)[:, points_s], axis=1)
        flipped = _flipped_samples(result, nearest, points_t, mirror_t)
        below = result.config.dense_reversed_below  # the default preset's
        reversed_ = (sample_orientation(result, point_map) < below) & (result.matches >= 0)
        found = nearest_sample_rows(result.target, np.maximum(result.matches, 0))
        truth = found.copy()
        truth[flipped] = nearest_sample_rows(result.target, points_t[nearest[flipped]])
        rows = np.flatnonzero(flipped)
        isometry = "-"
        if len(rows):
            isometry = " / ".join(
                f"{_row_distortion(result, which, rows):.4f}" for which in (found, truth)
            )
        print(f"| {pair.source} -> {pair.target} | {100 * errors.mean:.2f} | {flipped.sum()} | "
              f"{reversed_.sum()} | {isometry} |")
        vertices = result.source_mesh.vertices
        samples = vertices[np.asarray(result.source_samples)]
        for row, view in enumerate(((20, -60), (20, 120))):
            axes = figure.add_subplot(2, len(pairs), row * len(pairs) + column + 1,
                                      projection="3d")
            drawn = axes.scatter(*vertices[points_s].T, c=np.clip(100 * errors.errors, 0, 15),
                                 cmap="viridis", s=4, vmin=0, vmax=15)
            axes.scatter(*samples[flipped].T, c="red", s=40, marker="x")
            axes.scatter(*samples[reversed_].T, facecolors="none", edgecolors="orange", s=60)
            axes.view_init(*view)
            axes.set_box_aspect(np.ptp(vertices, axis=0))
            axes.set_axis_off()
            axes.set_title(f"{pair.source} -> {pair.target}: {100 * errors.mean:.2f} x100",
                           fontsize=14)
    figure.colorbar(drawn, ax=figure.axes, shrink=0.5, label="error x100 (clipped at 15)")
    figure.text(0.02, 0.02, "source meshes, two views; colour: the dense map's error on the "
                "scored .vts points; red x: sample matched nearer the mirror of its truth; "
                "orange o: sample whose neighbourhood the dense map reverses",
                fontsize=11)
    figure.savefig(args.output, dpi=70)
    print(f"picture: {args.output}")
    return 0


if __name__ == "__main__":
    torch.set_num_threads(1)
    raise SystemExit(main())
