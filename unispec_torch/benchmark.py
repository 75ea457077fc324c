"""Whole-collection benchmark: every pair of a :class:`~unispec_torch.data.ShapeCollection`
through the matcher, scored as the field scores (``python -m unispec_torch benchmark``).

Per pair: :meth:`ShapeMatcher.match <unispec_torch.matcher.ShapeMatcher.match>`, the dense map
(:func:`~unispec_torch.dense.dense_from_match`, unless ``dense=False``), and
:func:`~unispec_torch.metrics.template_point_errors` on the collection's ground-truth points
(mean geodesic error / sqrt(target area), PCK curve over 0-0.25 and its AUC, symmetric-flip
rate from the mirror lists). One CSV row per pair is appended as soon as the pair is done,
so an interrupted run resumes where it stopped (pairs already in the CSV are skipped).
Pairs run in ``workers`` processes, each with one BLAS / torch thread (two threads per
process on two cores cost 3-15x here), each keeping the prepared shapes it has seen.

A pair is *catastrophic* when its mean error exceeds :data:`CATASTROPHIC` (0.10 of
sqrt(area): a whole-body flip or a random map; a good map is about 0.02).
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import time
import warnings
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from unispec_torch.errors import ConfigError, UnispecError, UnispecWarning

__all__ = [
    "CATASTROPHIC",
    "CSV_FIELDS",
    "PairScore",
    "score_pair",
    "run_benchmark",
    "read_results",
    "summarize_results",
    "format_summary",
    "plot_pck",
    "curves_of",
]

CATASTROPHIC = 0.10


@dataclass
class PairScore:
    """One pair's row of the benchmark CSV, plus its PCK curve (not written to the CSV).

    ``mean_error``: mean over the ground-truth points of ``d_T / sqrt(area_T)``;
    ``coarse_error``: the same for the sample-level map (:func:`~unispec_torch.dense.
    coarse_from_match`; dense runs only), which the dense map should not exceed;
    ``twin_margin``, ``curvature_agreement``, ``orientation``, ``doubtful``: the matcher's
    ground-truth-free quality signals (:class:`~unispec_torch.matching.quality.MatchQuality`);
    ``dense_stray``: how far the dense map strays from the sample-level map, in target sample
    spacings (:func:`~unispec_torch.dense.dense_map_doubts`, whose reasons also make the row
    ``doubtful``);
    ``relandmarked``: samples whose matches the dense step released because the map reversed
    the orientation around them, when the map computed without them was kept
    (:func:`~unispec_torch.dense.reversed_regions.relandmark_reversed`; 0 when none were);
    ``family``: the anchor search's message.
    """

    source: str
    target: str
    mean_error: float = math.nan
    coarse_error: float = math.nan
    median_error: float = math.nan
    auc: float = math.nan
    flip_rate: float = math.nan
    matched: float = math.nan
    twin_margin: float = math.nan
    curvature_agreement: float = math.nan
    orientation: float = math.nan
    dense_stray: float = math.nan
    relandmarked: int = 0
    doubtful: bool = False
    family: str = ""
    seconds: float = math.nan
    status: str = "ok"
    curve: np.ndarray | None = field(default=None, repr=False)

    def row(self) -> dict:
        row = {name: getattr(self, name) for name in CSV_FIELDS if name != "pck"}
        # the PCK curve as text, so that a resumed run can still draw every pair's curve
        curve = self.curve if self.curve is not None else []
        row["pck"] = " ".join(f"{value:.4f}" for value in curve)
        return row


# the CSV's columns are the PairScore fields, the curve stored as text ("pck")
CSV_FIELDS = tuple(f.name for f in fields(PairScore) if f.name != "curve") + ("pck",)
NUMERIC_FIELDS = tuple(f.name for f in fields(PairScore) if f.type == "float")


def score_pair(
    matcher, pair, prepare: Callable, *, dense: bool = True, num_points: int | None = None
) -> PairScore:
    """Match one :class:`~unispec_torch.data.CollectionPair` and score it.

    ``prepare(name, path)`` returns the :class:`~unispec_torch.matcher.PreparedShape` of a mesh
    (a cache of them across pairs). ``num_points``: score this many of the ground-truth
    points, the same seeded subset for every pair of a template (one geodesic solve per
    distinct image costs more than the match on FAUST_r), or all (None). Library errors become
    ``status = "error: ..."``.
    """
    from unispec_torch.dense import coarse_from_match, dense_match
    from unispec_torch.mesh import GeodesicSolver
    from unispec_torch.metrics import (
        auc,
        dense_point_predictions,
        error_curve,
        sparse_point_predictions,
        template_point_errors,
    )

    score = PairScore(pair.source, pair.target)
    start = time.perf_counter()
    try:
        result = matcher.match(
            prepare(pair.source, pair.source_path), prepare(pair.target, pair.target_path)
        )
        points = np.arange(pair.num_points)
        if num_points is not None and num_points < pair.num_points:
            rng = np.random.default_rng(0)
            points = np.sort(rng.choice(pair.num_points, num_points, replace=False))
        to_mesh_s = result.source_mesh.from_input(pair.gt_source[points])
        to_mesh_t = result.target_mesh.from_input(pair.gt_target[points])
        dense_reasons = []
        if dense:
            outcome = dense_match(result, warn=True)
            point_map = outcome.point_map
            score.dense_stray, dense_reasons = outcome.stray, outcome.reasons
            score.relandmarked = outcome.relandmarked
            predicted = dense_point_predictions(to_mesh_s, point_map)
        else:
            predicted = sparse_point_predictions(to_mesh_s, result.source_samples, result.matches)
        sym = None
        if pair.sym_target is not None:
            sym = result.target_mesh.from_input(pair.sym_target[points])
        score.seconds = time.perf_counter() - start
        solver = GeodesicSolver(result.target_mesh)
        errors = template_point_errors(solver, predicted, to_mesh_t, sym_target=sym)
        if dense:  # the sample-level map's error: what the dense step should not exceed
            with contextlib.suppress(ConfigError):  # no matched sample: NaN, the row stays
                coarse = dense_point_predictions(to_mesh_s, coarse_from_match(result))
                score.coarse_error = template_point_errors(solver, coarse, to_mesh_t).mean
    except UnispecError as exc:
        score.status = f"error: {type(exc).__name__}: {exc}"
        score.seconds = time.perf_counter() - start
        return score
    finite = errors.errors[np.isfinite(errors.errors)]
    score.mean_error = errors.mean
    score.median_error = float(np.median(finite)) if len(finite) else math.nan
    thresholds, fraction = error_curve(errors.errors[to_mesh_t >= 0])
    score.curve = np.asarray(fraction)
    score.auc = float(auc(thresholds, fraction))
    score.flip_rate = errors.flip_rate
    score.matched = float(result.matched_fraction)
    if result.quality is not None:
        score.twin_margin = result.quality.twin_margin
        score.curvature_agreement = result.quality.descriptor_agreement
        score.orientation = result.quality.orientation
    score.doubtful = result.doubtful or bool(dense_reasons)
    score.family = "; ".join(result.anchors.messages)
    return score


# ----------------------------------------------------------------------------- workers
_WORKER: dict = {}


def _init_worker(preset: str, overrides: dict, cache_size: int) -> None:
    import torch

    from unispec_torch._threads import single_blas_thread
    from unispec_torch.matcher import ShapeMatcher

    torch.set_num_threads(1)
    _WORKER["blas"] = single_blas_thread()
    _WORKER["blas"].__enter__()
    _WORKER["matcher"] = ShapeMatcher(preset, **overrides)
    _WORKER["prepared"] = OrderedDict()
    _WORKER["cache_size"] = cache_size


def _prepare_cached(name: str, path) -> object:
    prepared = _WORKER["prepared"]
    if name not in prepared:
        prepared[name] = _WORKER["matcher"].prepare(path)
        while len(prepared) > _WORKER["cache_size"]:
            prepared.popitem(last=False)
    prepared.move_to_end(name)
    return prepared[name]


def _score_in_worker(args) -> list[PairScore]:
    pairs, dense, num_points = args
    return [
        score_pair(_WORKER["matcher"], pair, _prepare_cached, dense=dense, num_points=num_points)
        for pair in pairs
    ]


# ----------------------------------------------------------------------------- runner
def read_results(path: str | os.PathLike) -> list[dict]:
    """Rows of a benchmark CSV (numbers as floats, ``relandmarked`` as int, ``doubtful`` as
    bool)."""
    path = Path(path)
    if not path.is_file():
        return []
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        for key in NUMERIC_FIELDS:
            try:
                row[key] = float(row.get(key, "nan"))
            except ValueError:
                row[key] = math.nan
        row["doubtful"] = str(row.get("doubtful")) == "True"
        try:  # an older file has no such column: 0
            row["relandmarked"] = int(row.get("relandmarked") or 0)
        except ValueError:
            row["relandmarked"] = 0
        text = row.get("pck") or ""
        row["pck"] = np.array([float(v) for v in text.split()]) if text.strip() else None
    return rows


def curves_of(rows: Iterable[dict]) -> dict[str, np.ndarray]:
    """The PCK curves stored in benchmark rows (:func:`read_results`), keyed ``"s->t"``."""
    return {
        f"{row['source']}->{row['target']}": row["pck"]
        for row in rows
        if row.get("pck") is not None and len(row["pck"])
    }


def run_benchmark(
    collection,
    output: str | os.PathLike,
    *,
    preset: str = "default",
    overrides: dict | None = None,
    dense: bool = True,
    num_points: int | None = None,
    workers: int = 1,
    progress: bool = True,
    cache_size: int = 16,
    on_score: Callable[[PairScore], None] | None = None,
) -> tuple[list[dict], dict[str, np.ndarray]]:
    """Run every pair of ``collection`` not yet in ``output`` (CSV) and append its row.

    ``num_points``: ground-truth points scored per pair (:func:`score_pair`; None = all).
    Returns ``(rows, curves)``: every row of the CSV (old and new) and the PCK curve
    (fraction ``[101]`` over 0-0.25) of each pair scored in this run, keyed ``"s->t"``.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from tqdm.auto import tqdm

    if not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be a positive integer, got {workers!r}")
    overrides = dict(overrides or {})
    output = Path(output)
    done = {(row["source"], row["target"]) for row in read_results(output)}
    todo = [pair for pair in collection if (pair.source, pair.target) not in done]
    todo.sort(key=lambda pair: (pair.source, pair.target))
    output.parent.mkdir(parents=True, exist_ok=True)
    new_file = not output.exists() or output.stat().st_size == 0
    curves = {}
    bar = tqdm(total=len(todo), desc="pairs", disable=not progress, unit="pair")
    fields = list(CSV_FIELDS)
    if not new_file:  # resume in the file's own columns (an older file may lack some)
        with open(output, newline="") as handle:
            fields = next(csv.reader(handle), fields)
        missing = [name for name in CSV_FIELDS if name not in fields]
        if missing:
            warnings.warn(
                f"{output} has no column {', '.join(missing)} (an older benchmark's file): "
                f"its new rows are written without them; start a new file to have them",
                UnispecWarning,
                stacklevel=2,
            )
    with open(output, "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields, extrasaction="ignore")
        if new_file:
            writer.writeheader()

        def record(score: PairScore) -> None:
            writer.writerow(score.row())
            handle.flush()
            if score.curve is not None:
                curves[f"{score.source}->{score.target}"] = score.curve
            bar.update(1)
            bar.set_postfix_str(f"{score.source}->{score.target} {score.mean_error:.4f}")
            if on_score is not None:
                on_score(score)

        # one job per source shape: its pairs share the prepared source (and the results
        # still arrive a few pairs at a time, for the bar and the resumable CSV)
        groups: dict[str, list] = {}
        for pair in todo:
            groups.setdefault(pair.source, []).append(pair)
        jobs = [(group, dense, num_points) for group in groups.values()]
        if workers == 1:
            _init_worker(preset, overrides, cache_size)
            for job in jobs:
                for score in _score_in_worker(job):
                    record(score)
        else:
            from concurrent.futures import as_completed

            context = multiprocessing.get_context("spawn")
            for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
                os.environ[name] = "1"
            with ProcessPoolExecutor(
                workers,
                mp_context=context,
                initializer=_init_worker,
                initargs=(preset, overrides, cache_size),
            ) as pool:
                futures = [pool.submit(_score_in_worker, job) for job in jobs]
                for future in as_completed(futures):
                    for score in future.result():
                        record(score)
    bar.close()
    return read_results(output), curves


def summarize_results(rows: Iterable[dict]) -> dict:
    """Collection summary: ``pairs``, ``failed``, ``mean``, ``median``, ``worst`` (name,
    error), ``catastrophic`` (count above :data:`CATASTROPHIC`), ``flip_rate`` (mean),
    ``auc`` (mean), ``doubtful`` (count) and how many of the catastrophic pairs were flagged
    doubtful, ``coarse`` (mean sample-level error, dense runs) and ``worse_than_coarse``
    (pairs whose dense map scored worse than it), ``relandmarked`` (pairs whose dense map was
    recomputed without the matches of reversed regions), ``seconds`` (sum)."""
    rows = list(rows)
    ok = [
        row for row in rows if row.get("status", "ok") == "ok" and math.isfinite(row["mean_error"])
    ]
    errors = np.array([row["mean_error"] for row in ok])
    bad = [row for row in ok if row["mean_error"] > CATASTROPHIC]
    worst = max(ok, key=lambda row: row["mean_error"]) if ok else None

    def mean(key):
        values = [row[key] for row in ok if math.isfinite(row[key])]
        return float(np.mean(values)) if values else math.nan

    return {
        "pairs": len(rows),
        "failed": len(rows) - len(ok),
        "mean": float(errors.mean()) if len(errors) else math.nan,
        "median": float(np.median(errors)) if len(errors) else math.nan,
        "worst": (f"{worst['source']}->{worst['target']}", worst["mean_error"]) if worst else None,
        "catastrophic": len(bad),
        "catastrophic_flagged": sum(bool(row["doubtful"]) for row in bad),
        "doubtful": sum(bool(row["doubtful"]) for row in ok),
        "coarse": mean("coarse_error"),
        "worse_than_coarse": sum(
            row["mean_error"] > row["coarse_error"]
            for row in ok
            if math.isfinite(row.get("coarse_error", math.nan))
        ),
        "relandmarked": sum(int(row.get("relandmarked", 0)) > 0 for row in ok),
        "flip_rate": mean("flip_rate"),
        "auc": mean("auc"),
        "seconds": float(sum(row["seconds"] for row in rows if math.isfinite(row["seconds"]))),
    }


def format_summary(summary: dict, label: str = "") -> str:
    """One readable block (errors x100, as the field's tables print them)."""
    worst = summary["worst"]
    worst_text = f"{worst[0]} {100 * worst[1]:.2f}" if worst else "-"
    coarse = summary.get("coarse", math.nan)
    coarse_text = (
        f"sample-level map {100 * coarse:.2f} (dense map worse on "
        f"{summary['worse_than_coarse']}; recomputed without reversed regions' matches on "
        f"{summary.get('relandmarked', 0)}); "
        if math.isfinite(coarse)
        else ""
    )
    return (
        f"{label}{summary['pairs']} pairs ({summary['failed']} failed): mean "
        f"{100 * summary['mean']:.2f}, median {100 * summary['median']:.2f}, worst "
        f"{worst_text} (x100, geodesic error / sqrt(area)); catastrophic (> "
        f"{100 * CATASTROPHIC:.0f}): {summary['catastrophic']} "
        f"({summary['catastrophic_flagged']} flagged doubtful); doubtful {summary['doubtful']}; "
        f"{coarse_text}flip rate {summary['flip_rate']:.3f}; AUC {summary['auc']:.3f}; "
        f"{summary['seconds']:.0f} s of pair time"
    )


def plot_pck(curves: dict[str, np.ndarray], path, *, title: str | None = None):
    """PCK picture of a run: the mean curve over the pairs and the worst pair's curve
    (fraction of points with error <= r, r over 0-0.25 of sqrt(area)). Returns the path."""
    from unispec_torch.metrics import PRINCETON_THRESHOLDS, auc
    from unispec_torch.viz import plot_error_curves

    if not curves:
        raise ConfigError("no curves to plot (every pair was already in the CSV?)")
    thresholds = np.asarray(PRINCETON_THRESHOLDS)
    stacked = np.stack([np.asarray(c) for c in curves.values()])
    worst = min(curves, key=lambda name: auc(thresholds, np.asarray(curves[name])))
    lines = {f"mean of {len(curves)} pairs": (thresholds, stacked.mean(0))}
    if len(curves) > 1:
        lines[f"worst pair {worst}"] = (thresholds, np.asarray(curves[worst]))
    return plot_error_curves(lines, path, title=title)


# ----------------------------------------------------------------------------- command line
def add_arguments(sub) -> None:
    """Register ``benchmark`` on an ``argparse`` sub-parser collection."""
    b = sub.add_parser("benchmark", help="match every pair of a collection and score it")
    b.add_argument("folder", help="collection folder (meshes, corres/*.vts, pairs.txt)")
    b.add_argument(
        "--pairs",
        default=None,
        help="pair list file (default FOLDER/pairs.txt, "
        "else every pair that shares a ground truth)",
    )
    b.add_argument("--preset", default="default", choices=["default", "paper", "learned"])
    b.add_argument(
        "--weights",
        default=None,
        help="learned-feature checkpoint (--preset learned, and the dense step of every preset "
        "but paper)",
    )
    b.add_argument(
        "--spectral-dense",
        action="store_true",
        help="the dense step on the spectral coordinates only (dense_descriptors=None)",
    )
    b.add_argument("--every", type=int, default=1, help="keep every K-th pair")
    b.add_argument("--workers", type=int, default=1, help="processes (one thread each)")
    b.add_argument("--output", "-o", default="results.csv", help="per-pair CSV (resumable)")
    b.add_argument("--plot", default=None, help="PCK picture of every pair in the CSV")
    b.add_argument("--sparse", action="store_true", help="score the sparse matches, no dense map")
    b.add_argument("--num-samples", type=int, default=None)
    b.add_argument(
        "--points",
        type=int,
        default=None,
        help="score this many ground-truth points per pair (a fixed seeded subset; default all)",
    )
    b.add_argument("--no-progress", action="store_true")


def run_command(args) -> int:
    """The ``benchmark`` command: run, append to the CSV, print the summary, plot."""
    from unispec_torch.data.collection import ShapeCollection

    collection = ShapeCollection(args.folder, pairs=args.pairs, every=args.every)
    overrides = {} if args.num_samples is None else {"num_samples": args.num_samples}
    if args.weights is not None:
        overrides["weights"] = str(args.weights)
    if args.spectral_dense:
        overrides["dense_descriptors"] = None
    rows, curves = run_benchmark(
        collection,
        args.output,
        preset=args.preset,
        overrides=overrides,
        dense=not args.sparse,
        num_points=args.points,
        workers=args.workers,
        progress=not args.no_progress,
    )
    wanted = set(collection.pairs)
    rows = [row for row in rows if (row["source"], row["target"]) in wanted]
    print(format_summary(summarize_results(rows), f"{collection.root.name}: "))
    worst = sorted(
        (row for row in rows if math.isfinite(row["mean_error"])),
        key=lambda row: -row["mean_error"],
    )[:5]
    for row in worst:
        print(
            f"  {row['source']} -> {row['target']}: {100 * row['mean_error']:.2f}, flips "
            f"{row['flip_rate']:.2f}{'  DOUBTFUL' if row['doubtful'] else ''}  {row['family']}"
        )
    curves = {**curves_of(rows), **curves}  # every pair in the CSV, not only this run's
    if args.plot and curves:
        print(f"wrote {plot_pck(curves, args.plot, title=collection.root.name)}")
    print(f"wrote {args.output}")
    return 0
