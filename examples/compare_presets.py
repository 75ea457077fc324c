"""Match mesh pairs with several presets: quality signals and texture pictures, no ground truth.

For pairs without ground truth (the camel gallop frames of ``../shared/data``, each remeshed on
its own) the comparison is what a user sees: the match's own quality signal (orientation
agreement of the final sample map, curvature rank agreement, the twin margin, doubtful or
not; :class:`unispec_torch.matching.MatchQuality`) and a picture per preset and pair: every
source vertex coloured by its position, carried to the target through the dense map (a target
vertex that no source vertex reaches stays grey; :func:`unispec_torch.viz.plot_texture_transfer`
with ``direction="source_to_target"``), judged by eye. Prints a Markdown table.

Run::

    python examples/compare_presets.py --presets default learned \\
        --plot-dir docs/images --pairs camel-gallop-01:camel-gallop-06
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from _threads import set_thread_variables  # noqa: E402

set_thread_variables()

import torch  # noqa: E402

from unispec_torch.dense import dense_from_match  # noqa: E402
from unispec_torch.matching import ShapeMatcher  # noqa: E402
from unispec_torch.mesh import load_mesh  # noqa: E402

CAMEL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "camel_gallop"
DEFAULT_PAIRS = [f"camel-gallop-01:camel-gallop-{k:02d}" for k in (3, 6, 9)]


def _parse(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["default", "learned"])
    parser.add_argument("--pairs", nargs="+", default=DEFAULT_PAIRS,
                        help="SOURCE:TARGET mesh names in --folder (or paths)")
    parser.add_argument("--folder", type=Path, default=CAMEL)
    parser.add_argument("--plot-dir", type=Path, default=None,
                        help="write PRESET_SOURCE_TARGET.png texture pictures here")
    return parser.parse_args(argv)


def _mesh_path(folder: Path, name: str) -> Path:
    path = Path(name)
    return path if path.suffix else folder / f"{name}.off"


def main(argv=None) -> None:
    args = _parse(argv)
    bad = [spec for spec in args.pairs if spec.count(":") != 1]
    if bad:
        raise SystemExit(f"--pairs takes SOURCE:TARGET, got {bad}")
    torch.set_num_threads(1)
    print("| pair | preset | orientation | curvature agreement | twin margin | doubtful | s |")
    print("|---|---|---|---|---|---|---|")
    for spec in args.pairs:
        source_name, target_name = spec.split(":")
        source = load_mesh(_mesh_path(args.folder, source_name))
        target = load_mesh(_mesh_path(args.folder, target_name))
        for preset in args.presets:
            start = time.perf_counter()
            result = ShapeMatcher(preset).match(source, target)
            point_map = dense_from_match(result)
            seconds = time.perf_counter() - start
            q = result.quality
            margin = "single family" if q.twin_margin != q.twin_margin else f"{q.twin_margin:.2f}"
            print(f"| {source_name} -> {target_name} | {preset} | {q.orientation:.3f} | "
                  f"{q.descriptor_agreement:.3f} | {margin} | {result.doubtful} | "
                  f"{seconds:.1f} |", flush=True)
            if args.plot_dir is not None:
                from unispec_torch.viz import plot_texture_transfer

                stems = f"{Path(source_name).stem}_{Path(target_name).stem}"
                path = args.plot_dir / f"{preset}_{stems}.png"
                plot_texture_transfer(result.source_mesh, result.target_mesh, point_map, path,
                                      direction="source_to_target",
                                      title=f"{source_name} -> {target_name}, {preset} preset")


if __name__ == "__main__":
    main()
