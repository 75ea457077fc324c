"""Time the batched layers of this checkout against an earlier commit's, in one process.

Separate processes cannot resolve a 10-20% change on the shared machine (docs/results.md,
"Layers"). This script extracts ``unispec_torch/`` of ``--against REV`` with ``git archive``
into a temporary folder and renames the package there, its absolute imports included, so
that both versions load side by side. On the batch of ``benchmark_layers.py`` it checks the
hard assignments of both and reports the largest soft-plan difference. Then it times their
forwards (soft + hard, no gradient) alternately and prints medians and the ratio.

    python examples/compare_layers_versions.py --against cb0a217 --batches 8 32 --repeats 21
"""

from __future__ import annotations

import argparse
import importlib
import io
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from _threads import set_thread_variables

ROOT = Path(__file__).resolve().parents[1]
OLD_NAME = "unispec_earlier"


def _parse() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", required=True, help="git revision to compare with")
    parser.add_argument("--batches", type=int, nargs="+", default=[8, 32])
    parser.add_argument("--repeats", type=int, default=21, help="timed runs of each version")
    parser.add_argument("--threads", type=int, default=1, help="torch and BLAS threads")
    parser.add_argument("--samples", type=int, default=200, help="samples per shape")
    parser.add_argument("--dim", type=int, default=10)
    return parser.parse_args()


def extract_earlier(revision: str, folder: Path) -> None:
    """``unispec_torch/`` of ``revision`` as package ``OLD_NAME`` under ``folder``."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", revision, "unispec_torch"],
        capture_output=True, check=True,
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        if hasattr(tarfile, "data_filter"):  # Python >= 3.10.12 / 3.11.4
            tar.extractall(folder, filter="data")
        else:  # our own repository's archive
            tar.extractall(folder)
    (folder / "unispec_torch").rename(folder / OLD_NAME)
    for path in (folder / OLD_NAME).rglob("*.py"):
        path.write_text(path.read_text().replace("unispec_torch", OLD_NAME))


def main() -> int:
    args = _parse()
    set_thread_variables(args.threads)  # before numpy / torch load their BLAS
    import torch

    torch.set_num_threads(args.threads)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from benchmark_layers import make_batch

    from unispec_torch.nn import UnifiedSpectralCorrespondence as Now

    with tempfile.TemporaryDirectory() as tmp:
        extract_earlier(args.against, Path(tmp))
        sys.path.insert(0, tmp)
        Earlier = importlib.import_module(f"{OLD_NAME}.nn").UnifiedSpectralCorrespondence
        print(f"{args.against} against this checkout, threads {args.threads}, {args.samples} "
              f"samples, d = {args.dim}, float32 forward, medians of {args.repeats}")
        print("| B | earlier (s) | now (s) | now / earlier | hard identical | soft max diff |")
        print("|---|---|---|---|---|---|")
        for B in args.batches:
            (fs, ft, ds, dt), _ = make_batch(B, args.samples, "cpu")
            layers = {"earlier": Earlier(dim=args.dim), "now": Now(dim=args.dim)}
            out = {name: layer(fs, ft, ds, dt) for name, layer in layers.items()}
            same = torch.equal(out["earlier"].index, out["now"].index)
            diff = float((out["earlier"].soft - out["now"].soft).abs().max())
            times = {name: [] for name in layers}
            for i in range(args.repeats):
                for name in (("now", "earlier") if i % 2 else ("earlier", "now")):
                    start = time.perf_counter()
                    layers[name](fs, ft, ds, dt)
                    times[name].append(time.perf_counter() - start)
            old, new = (statistics.median(times[k]) for k in ("earlier", "now"))
            print(f"| {B} | {old:.3f} | {new:.3f} | {new / old:.3f} | {same} | {diff:.2g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
