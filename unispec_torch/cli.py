"""Command line: ``python -m unispec_torch match SOURCE TARGET ...``, ``... benchmark DIR`` and
``... demo``.

``benchmark`` runs every pair of a collection folder (:mod:`unispec_torch.benchmark`):
a per-pair CSV (resumable), a summary and the worst pairs, an optional PCK picture.

``match`` writes an ``.npz`` with ``source_samples`` (int64 ``[n]``), ``target_samples``
(int64 ``[m]``), ``matches`` (int64 ``[n]``, target vertex per source sample, -1 unmatched),
``soft`` (float32 ``[n, m]``), ``hard`` (int64 ``[n]`` target sample per source sample),
``anchors`` (int64 ``[k, 2]`` source / target vertices), ``source_vertex_map`` /
``target_vertex_map`` (int64: the file vertex of each vertex of the repaired mesh that was
matched) and, with ``--dense``, ``dense`` (int64 ``[N_s]``, -1 for a vertex the repair
removed). Every vertex index refers to the *file* the user gave (repairs such as welding or
removing unused vertices are mapped back). It prints a short summary, with errors when
ground truth is given; library warnings go to stderr as ``warning: ...``.

The output must not resolve (symlinks, hard links) to any input; optional extras
(``--plot``, ``demo``: matplotlib) and ``--device`` / ``--threads`` are checked before any
work.

Exit codes: 0 success, 2 bad input (the message goes to stderr), 1 unexpected failure.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from unispec_torch._format import format_quantity
from unispec_torch.errors import UnispecError, UnispecWarning

__all__ = ["main", "build_parser"]


class _ArgumentError(UnispecError):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse exits 2 itself; keep one path for messages
        raise _ArgumentError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m unispec_torch", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    m = sub.add_parser("match", help="match two mesh files")
    m.add_argument("source", help="source mesh (OFF/OBJ/PLY/STL)")
    m.add_argument("target", help="target mesh")
    m.add_argument("--num-samples", type=int, default=200)
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--output", "-o", required=True, help="output .npz")
    m.add_argument("--preset", default="default", choices=["default", "paper", "learned"])
    m.add_argument(
        "--weights",
        default=None,
        help="checkpoint of the learned features (--preset learned, and the dense step of "
        "every preset but paper; default the shipped FAUST_r DiffusionNet)",
    )
    m.add_argument("--device", default="cpu")
    m.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (default 1: the layers work on a few hundred samples, too small "
        "to share; on a busy 2-core machine a second thread made that stage 50x slower)",
    )
    m.add_argument(
        "--ground-truth",
        default=None,
        help="'identity' or a file with the target vertex of every source vertex",
    )
    m.add_argument(
        "--symmetry",
        default=None,
        help="file with the mirror vertex of every *target* vertex (e.g. TOSCA .sym)",
    )
    m.add_argument("--plot", default=None, help="picture of the matches (+ *_curves.png)")
    m.add_argument("--dense", action="store_true", help="also write a dense vertex map")
    m.add_argument(
        "--spectral-dense",
        action="store_true",
        help="the dense map on the spectral coordinates only (dense_descriptors=None)",
    )
    m.add_argument(
        "--dense-threads",
        type=int,
        default=None,
        help="torch threads of the dense step (default: every core; its nearest-neighbour "
        "searches are large matrix products, about 2x faster on two threads)",
    )
    d = sub.add_parser("demo", help="match the embedded synthetic pair and draw it")
    d.add_argument("--output", "-o", default="unispec_demo", help="output folder")
    d.add_argument("--num-samples", type=int, default=120)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--preset", default="default", choices=["default", "paper"])
    from unispec_torch.benchmark import add_arguments

    add_arguments(sub)
    return parser


def _print_errors(summary: dict, label: str = "") -> None:
    def f(key):
        return format_quantity(summary.get(key))

    print(
        f"{label}D_avg {f('D_avg')}  D_max {f('D_max')} (/diameter)  "
        f"D_avg {f('D_avg_sqrt_area')} (/sqrt(area))  matched {f('matched_fraction')}  "
        f"floor {f('floor_D_avg')}/{f('floor_D_max')}  flip rate {f('flip_rate')}"
    )


def _require_matplotlib(what: str) -> None:
    """Fail before any work when an optional extra is missing (not after the npz)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        raise _ArgumentError(
            f"{what} needs matplotlib, which is not installed ({exc}); install it with "
            "pip install 'unispec-torch[viz]' (or pip install matplotlib)"
        ) from None


def _same_file(a: str | Path, b: str | Path) -> bool:
    """True when two paths name one file: same real path (symlinks) or inode (hard links)."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one does not exist yet
        return False


def _refuse_clobbering(outputs: list[str], inputs: list[str]) -> None:
    for out in outputs:
        for path in inputs:
            if _same_file(out, path):
                raise _ArgumentError(
                    f"output {out} resolves to the input {path} "
                    f"({os.path.realpath(out)}); refusing to overwrite an input"
                )
    for i, out in enumerate(outputs):
        for other in outputs[i + 1 :]:
            if _same_file(out, other):
                raise _ArgumentError(f"outputs {out} and {other} are the same file")


def _plot_paths(path: str) -> list[str]:
    """The picture and its error-curve companion (written with ground truth)."""
    return [path, str(Path(path).with_name(Path(path).stem + "_curves.png"))]


def _save_npz(out: Path, arrays: dict) -> None:
    """Write through a temporary file and rename: a symlink at ``out`` is replaced, never
    written through, and a failed write leaves no truncated file."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp.npz")
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()


def _file_indices(result, dense=None) -> dict:
    """The result's vertex indices translated to the files' vertex numbering."""
    src, tgt = result.source_mesh, result.target_mesh
    anchors = np.asarray(result.anchor_vertices, dtype=np.int64).reshape(-1, 2)
    arrays = {
        "source_samples": src.to_input(result.source_samples),
        "target_samples": tgt.to_input(result.target_samples),
        "matches": tgt.to_input(result.matches),
        "anchors": np.stack([src.to_input(anchors[:, 0]), tgt.to_input(anchors[:, 1])], 1),
        "source_vertex_map": src.vertex_map.astype(np.int64),
        "target_vertex_map": tgt.vertex_map.astype(np.int64),
    }
    if dense is not None:
        dense = np.asarray(dense, dtype=np.int64)
        mesh_vertex = src.input_map  # file vertex -> mesh vertex (-1: removed)
        on_file = np.full(len(mesh_vertex), -1, dtype=np.int64)
        kept = mesh_vertex >= 0
        on_file[kept] = tgt.to_input(dense[mesh_vertex[kept]])
        arrays["dense"] = on_file
    return arrays


def _plot(result, path: str, summary: dict | None, title: str) -> list[str]:
    from unispec_torch.viz import plot_correspondence, plot_error_curves

    written = [
        str(
            plot_correspondence(
                result.source_mesh,
                result.target_mesh,
                result.source_samples,
                result.matches,
                path,
                title=title,
            )
        )
    ]
    if summary is not None and "curves" in summary:
        curve_path = str(Path(path).with_name(Path(path).stem + "_curves.png"))
        plot_error_curves(
            summary["curves"], curve_path, title=title, xlabel="geodesic error / diameter"
        )
        written.append(curve_path)
    return written


def match_execution(dense: bool) -> dict:
    """The ``MatcherConfig`` execution options of ``match`` (one pair, nothing else running:
    every core is the pair's); ``examples/benchmark_pipeline.py`` times the same."""
    from unispec_torch._threads import usable_cores

    cores = usable_cores()
    return {
        # the two meshes prepared on two cores at once (michael1 -> michael2: 36 -> 29 s,
        # docs/results.md, "Speed"), and the dense basis there too
        "prepare_workers": 2 if cores >= 2 else 1,
        "prepare_dense": dense,
        "anchor_threads": cores,  # the anchor polish's moves scored on every core
        # the relaxed anchor search on the second core while stages 3-4 run (michael1 ->
        # michael2: the stages after the anchors 7.5 -> 5.5 s, the same match)
        "speculate_relaxed": cores >= 2,
    }


def _run_match(args) -> int:
    from unispec_torch._checks import check_device
    from unispec_torch._threads import torch_threads, usable_cores
    from unispec_torch.matching import ShapeMatcher
    from unispec_torch.mesh import load_mesh
    from unispec_torch.pairs import evaluate_match, ground_truth_on_meshes

    for path in (args.source, args.target):
        if not Path(path).is_file():
            raise _ArgumentError(f"mesh file not found: {path}")
    if args.num_samples < 3:
        raise _ArgumentError(f"--num-samples must be >= 3, got {args.num_samples}")
    if args.threads < 1:
        raise _ArgumentError(f"--threads must be >= 1, got {args.threads}")
    if args.dense_threads is not None and args.dense_threads < 1:
        raise _ArgumentError(f"--dense-threads must be >= 1, got {args.dense_threads}")
    if args.dense_threads is not None and not args.dense:
        raise _ArgumentError("--dense-threads needs --dense")
    check_device(args.device)
    out = Path(args.output)
    if out.suffix != ".npz":
        raise _ArgumentError(f"--output must end in .npz, got {args.output}")
    inputs = [args.source, args.target]
    inputs += [p for p in (args.ground_truth, args.symmetry) if p and Path(p).exists()]
    outputs = [args.output] + (_plot_paths(args.plot) if args.plot else [])
    _refuse_clobbering(outputs, inputs)
    if args.plot:
        _require_matplotlib("--plot")
    if args.dense:
        try:
            from unispec_torch.dense import dense_match
        except ImportError as exc:
            raise _ArgumentError(f"--dense is unavailable: {exc}") from exc
    matcher = ShapeMatcher(
        args.preset,
        num_samples=args.num_samples,
        seed=args.seed,
        device=args.device,
        num_threads=args.threads,
        **match_execution(bool(args.dense)),
        **({"weights": args.weights} if args.weights is not None else {}),
        **({"dense_descriptors": None} if args.spectral_dense else {}),
    )
    source = load_mesh(args.source)
    target = load_mesh(args.target)
    for mesh in (source, target):
        if mesh.report.repaired or mesh.report.flipped_faces:
            print(f"{mesh.name}: {mesh.report.summary()}")
    gt = sym = None
    if args.ground_truth is not None:
        gt, sym = ground_truth_on_meshes(source, target, args.ground_truth, args.symmetry)
    elif args.symmetry is not None:
        raise _ArgumentError("--symmetry needs --ground-truth")
    result = matcher.match(source, target)
    dense = dense_line = None
    if args.dense:
        with torch_threads(args.dense_threads or usable_cores()):
            outcome = dense_match(result, warn=True)
        dense = outcome.point_map
        if math.isfinite(outcome.stray):  # no sample distances: no line
            dense_line = (f"dense map: {outcome.stray:.2f} target sample spacings from the "
                          "sample-level map")
            dense_line += " (DOUBTFUL: see the warning)" if outcome.reasons else ""
        if outcome.relandmarked:
            dense_line = (dense_line or "dense map") + (
                f"; the matches of {outcome.relandmarked} samples where it reversed the "
                "surface's orientation were released and the map recomputed without them")
    arrays = _file_indices(result, dense)
    arrays["soft"] = result.soft.astype(np.float32)
    arrays["hard"] = result.hard.astype(np.int64)
    _save_npz(out, arrays)
    print(result.summary())
    if dense_line is not None:
        print(dense_line)
    times = ", ".join(f"{k} {v:.2f}" for k, v in result.timings.items())
    print(f"timings (s): {times}")
    summary = None
    if gt is not None:
        summary = evaluate_match(result, gt, sym)
        _print_errors(summary)
    if args.plot:
        for path in _plot(result, args.plot, summary, f"{source.name} -> {target.name}"):
            print(f"wrote {path}")
    print(f"wrote {out}")
    return 0


def _run_demo(args) -> int:
    _require_matplotlib("demo")
    from unispec_torch.matching import ShapeMatcher
    from unispec_torch.mesh.synthetic import symmetry_map, synthetic_pair
    from unispec_torch.pairs import evaluate_match

    folder = Path(args.output)
    folder.mkdir(parents=True, exist_ok=True)
    source, target = synthetic_pair(seed=args.seed)
    result = ShapeMatcher(args.preset, num_samples=args.num_samples).match(source, target)
    gt = np.arange(source.num_vertices, dtype=np.int64)
    summary = evaluate_match(result, gt, symmetry_map())
    print(result.summary())
    _print_errors(summary, "synthetic pair: ")
    _save_npz(
        folder / "demo.npz",
        dict(
            source_samples=result.source_samples,
            target_samples=result.target_samples,
            matches=result.matches,
            soft=result.soft.astype(np.float32),
        ),
    )
    for path in _plot(result, str(folder / "demo.png"), summary, "synthetic pair"):
        print(f"wrote {path}")
    return 0


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Library warnings as one ``warning: ...`` line on stderr (no source excerpt)."""
    if issubclass(category, UnispecWarning):
        print(f"warning: {message}", file=sys.stderr)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


_default_showwarning = warnings.showwarning


def _run_benchmark(args) -> int:
    from unispec_torch.benchmark import run_command

    if args.plot:
        _require_matplotlib("--plot")
    # the folder holds the inputs (meshes, .vts, pairs.txt): never write over one of them
    if Path(args.output).suffix.lower() != ".csv":
        raise _ArgumentError(f"--output must end in .csv, got {args.output}")
    if args.plot is not None and Path(args.plot).suffix.lower() not in (".png", ".pdf", ".svg"):
        raise _ArgumentError(f"--plot must end in .png, .pdf or .svg, got {args.plot}")
    return run_command(args)


def main(argv=None) -> int:
    """Entry point; returns the exit code (0 ok, 2 bad input, 1 unexpected error)."""
    try:
        args = build_parser().parse_args(argv)
    except _ArgumentError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            if args.command == "match":
                return _run_match(args)
            if args.command == "benchmark":
                return _run_benchmark(args)
            return _run_demo(args)
    except UnispecError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
