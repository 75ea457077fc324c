"""Train DiffusionNet features for the unified spectral correspondence on FAUST_r.

The network (:class:`unispec_torch.learning.LearnedCorrespondence`: DiffusionNet with its
spatial gradient features, WKS or augmented XYZ input) maps every vertex to learned features.
With ``--layer use`` the features at the farthest-point samples are the signatures of the USE
layer (affinity ``R``, SLH, unified embedding, Sinkhorn) and the loss on its soft
correspondence trains the network through those layers; with ``--layer softmax`` (default)
the loss sees a plain softmax of feature similarities instead.

Split (FAUST_r, shape ``i`` = person ``i // 10``, pose ``i % 10``): training on people 0-6
(shapes 0-69), validation on person 7 (shapes 70-79), never trained on. Each epoch scores
``--val-pairs`` fixed ordered pairs among the validation shapes plus the cross pairs
``tr_reg_{10p+p} -> tr_reg_{70+p}`` (p = 0..6) with the collection metric (mean geodesic
error / sqrt(target area) on the ``.vts`` points, the map being the nearest neighbour in
feature space), next to the HKS read out the same way at epoch 0. ``--final`` scores the best
checkpoint on all 90 ordered pairs among person 7 and the 14 cross pairs (both directions).

Outputs under ``--out``: ``curve.csv`` and ``curve.png`` (loss and validation error per
epoch), ``last.pt`` (resume with ``--resume``), ``best.pt`` (best validation mean),
``final.csv``; ``--export PATH`` writes the best model as a small inference checkpoint.

The shipped model (``unispec_torch/learning/pretrained``, its README has the exact commands)
was trained with the feature softmax: through the USE layer (``--layer use``, optionally
``--auxiliary W`` for a softmax term next to it) the same budget learned nothing (ablation in
``docs/results.md``).

Run (FAUST_r preprocessing is cached under ``--cache``; about 5 s per shape the first time)::

    python examples/train_features.py --epochs 40 --time-limit 24 \\
        --export unispec_torch/learning/pretrained/faust_r_diffusionnet.pt
    python examples/train_features.py --workers 2          # DDP, gloo on the CPU
    python examples/train_features.py --quick              # tiny synthetic run (tests)
"""

from __future__ import annotations

import argparse
import csv
import gc
import os
import socket
import sys
import time
from pathlib import Path

# one BLAS / OpenMP thread unless the shell says otherwise (before numpy and torch load)
from _threads import set_thread_variables  # noqa: E402

set_thread_variables()

import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.distributed as dist  # noqa: E402
import torch.multiprocessing as mp  # noqa: E402
from torch.nn.parallel import DistributedDataParallel  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from unispec_torch.data.collection import ShapeCollection  # noqa: E402
from unispec_torch.learning.evaluation import DistanceTable, scored_points  # noqa: E402
from unispec_torch.learning.model import (  # noqa: E402
    LearnedCorrespondence,
    load_model,
    save_model,
)
from unispec_torch.learning.shapes import prepare_collection  # noqa: E402
from unispec_torch.learning.training import (  # noqa: E402
    LOSSES,
    random_pairs,
    setup_distributed,
    train_step,
    validate,
)
from unispec_torch.mesh.cache import OperatorCache  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CURVE_FIELDS = ("epoch", "steps", "seconds", "loss", "step_seconds", "val_mean", "val_flip",
                "val_sample")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "faust_r")
    p.add_argument("--cache", type=Path, default=Path("/tmp/learn_cache"))
    p.add_argument("--out", type=Path, default=Path("runs/faust_r"))
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--steps-per-epoch", type=int, default=40)
    p.add_argument("--batch-size", type=int, default=1, help="pairs per step and worker")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--loss", choices=LOSSES, default="supervised",
                   help="points: per-vertex soft map of template points (no USE layer)")
    p.add_argument("--points", type=int, default=512,
                   help="template points per pair and direction, --loss points")
    p.add_argument("--point-stride", type=int, default=2,
                   help="--loss points draws among every k-th template point, from")
    p.add_argument("--point-offset", type=int, default=1,
                   help="this one (default: the odd ones, none of the every-10th that the "
                        "per-epoch validation scores)")
    p.add_argument("--init", type=Path, default=None,
                   help="start from this checkpoint's weights and architecture (it overrides "
                        "--input/--width/...; its training minutes count towards --time-limit)")
    p.add_argument("--layer", choices=("use", "softmax"), default="softmax",
                   help="soft map the loss sees (softmax: what trained the shipped model; "
                        "use: through the USE layer, learned nothing in the same budget)")
    p.add_argument("--auxiliary", type=float, default=0.0,
                   help="weight of the same loss on the plain feature softmax")
    p.add_argument("--input", choices=("wks", "xyz"), default="wks")
    p.add_argument("--width", type=int, default=64)
    p.add_argument("--blocks", type=int, default=4)
    p.add_argument("--channels", type=int, default=64, help="output feature channels")
    p.add_argument("--eigenpairs", type=int, default=64, help="used by the network")
    p.add_argument("--samples", type=int, default=200, help="FPS samples per shape")
    p.add_argument("--val-pairs", type=int, default=20, help="pairs among person 7 per epoch")
    p.add_argument("--val-stride", type=int, default=10, help="every k-th .vts point per epoch")
    p.add_argument("--final-stride", type=int, default=1, help="every k-th .vts point, --final")
    p.add_argument("--time-limit", type=float, default=None, help="minutes of training")
    p.add_argument("--device", default="cpu")
    p.add_argument("--workers", type=int, default=1, help="DDP processes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--final", action="store_true", help="score the best model on all pairs")
    p.add_argument("--select", choices=("val_sample", "val_mean"), default="val_mean",
                   help="checkpoint selection: USE sample-level error or the NN dense map")
    p.add_argument("--final-dense", type=int, default=0,
                   help="final pairs also scored through USE + dense_correspondence")
    p.add_argument("--export", type=Path, default=None)
    p.add_argument("--quick", action="store_true", help="tiny synthetic run (tests)")
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


# ---- data -------------------------------------------------------------------------------
def quick_collection(folder: Path) -> ShapeCollection:
    """Four poses of the synthetic animal (shared vertex order: identity ground truth)."""
    from unispec_torch.mesh.synthetic import articulated_shape, random_pose

    folder.mkdir(parents=True, exist_ok=True)
    for i in range(4):
        path = folder / f"animal{i}.off"
        if not path.exists():
            mesh = articulated_shape(random_pose(np.random.default_rng(i)), resolution=0)
            mesh.to_trimesh().export(path)
    return ShapeCollection(folder, ground_truth="identity")


def split(args):
    """``(collection, train names, per-epoch val pairs, final pairs)``."""
    if args.quick:
        collection = quick_collection(args.out / "quick_data")
        names = sorted(collection.meshes)
        val = [(names[3], names[2]), (names[2], names[3])]
        return collection, names[:3], val, val
    collection = ShapeCollection(args.data, pairs=[("tr_reg_070", "tr_reg_071")])
    names = [f"tr_reg_{i:03d}" for i in range(80)]
    train, person7 = names[:70], names[70:]
    among = [(s, t) for s in person7 for t in person7 if s != t]
    cross = [(names[11 * p], person7[p]) for p in range(7)]  # tr_reg_{10p+p} -> tr_reg_{70+p}
    rng = np.random.default_rng(1234)  # a fixed subset, the same every run
    subset = [among[i] for i in sorted(rng.choice(len(among), args.val_pairs, replace=False))]
    final = among + cross + [(t, s) for s, t in cross]
    return collection, train, subset + cross, final


def build_model(args) -> LearnedCorrespondence:
    return LearnedCorrespondence(
        input=args.input, out_channels=args.channels, width=args.width,
        num_blocks=args.blocks, num_eigenpairs=args.eigenpairs, layer=args.layer,
    )


def warm_start(path: Path, device) -> tuple[LearnedCorrespondence, float]:
    """The model of a checkpoint (``save_model`` or this script's) and its training seconds."""
    data = torch.load(path, map_location="cpu", weights_only=False)
    minutes = (data.get("metadata") or {}).get("trained_minutes")
    if minutes is None:  # this script's last.pt / best.pt
        minutes = data.get("elapsed", 0.0) / 60
    return load_model(path, device=device).train(), 60.0 * float(minutes)


def load_records(args, collection, names, rank: int):
    cache = OperatorCache(args.cache)
    return prepare_collection(
        collection, names, cache=cache, num_eigenpairs=max(args.eigenpairs, 16) if args.quick
        else 128, num_samples=40 if args.quick else args.samples,
        progress=rank == 0 and not args.no_progress,
    )


# ---- outputs ----------------------------------------------------------------------------
def write_curve(path: Path, history: list[dict]) -> None:
    with open(path.with_suffix(".csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
        writer.writeheader()
        writer.writerows({k: row.get(k, "") for k in CURVE_FIELDS} for row in history)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [r["epoch"] for r in history]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    trained = [r for r in history if r["epoch"] > 0]
    ax[0].plot([r["epoch"] for r in trained], [r["loss"] for r in trained], "o-")
    ax[0].set(xlabel="epoch", ylabel="training loss (mean of the epoch)", title="loss")
    learned = [100 * r["val_mean"] for r in history]
    ax[1].plot(epochs, learned, "o-", label="learned")
    if history and "hks_mean" in history[0]:
        hks = 100 * history[0]["hks_mean"]
        if hks <= 3 * max(learned):
            ax[1].axhline(hks, color="gray", ls="--", label="HKS (NN)")
        else:  # a fine-tuned curve would be a flat line under it: keep the curve's scale
            ax[1].plot([], [], color="gray", ls="--", label=f"HKS (NN): {hks:.1f}, off the scale")
            ax[1].set_ylim(0, 1.15 * max(learned))
    ax[1].set(xlabel="epoch", ylabel="mean geodesic error / sqrt(area) x100",
              title="validation (person 7)")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(path.with_suffix(".png"), dpi=90)
    plt.close(fig)


def summary(rows, key="mean") -> tuple[float, float]:
    values = np.array([r[key] for r in rows], dtype=float)
    flips = np.array([r[key.replace("mean", "flip_rate")] for r in rows], dtype=float)
    return float(np.nanmean(values)), float(np.nanmean(flips)) if np.isfinite(flips).any() \
        else float("nan")


# ---- one process ------------------------------------------------------------------------
def run(rank: int, world: int, args) -> None:
    torch.set_num_threads(1)
    if world > 1:
        setup_distributed(rank, world)
    device = torch.device(args.device if args.device != "cuda" else f"cuda:{rank}")
    collection, train_names, val_pairs, final_pairs = split(args)
    val_names = sorted({n for pair in val_pairs + (final_pairs if args.final else [])
                        for n in pair})
    if rank == 0:  # fill the cache once, the other workers read it
        records = load_records(args, collection, list(dict.fromkeys(train_names + val_names)),
                               rank)
    if world > 1:
        dist.barrier()
    if rank != 0:
        records = load_records(args, collection, train_names, rank)
    torch.manual_seed(args.seed)
    if args.init is not None:
        model, elapsed = warm_start(args.init, device)
    else:
        model, elapsed = build_model(args).to(device), 0.0
    cache = OperatorCache(args.cache)
    tables, candidates = {}, None
    if args.loss == "points":  # truth distances of the point loss, cached with the records
        if args.point_stride < 1 or not 0 <= args.point_offset < args.point_stride:
            raise SystemExit("--point-stride must be >= 1 and 0 <= --point-offset < it")
        missing = [n for n in train_names if records[n].points is None]
        if missing:
            raise SystemExit(f"--loss points needs template points; none for {missing[:3]}")
        size = min(len(records[n].points) for n in train_names)
        candidates = np.arange(args.point_offset, size, args.point_stride)
        tables = {n: DistanceTable(records[n].mesh, records[n].points[candidates], cache=cache)
                  for n in train_names}
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr)
    history, best, start_epoch = [], float("inf"), 1
    args.out.mkdir(parents=True, exist_ok=True)
    last = args.out / "last.pt"
    if args.resume and last.exists():
        state = torch.load(last, map_location=device, weights_only=False)
        model.load_state_dict(state["model"]["state_dict"])
        optimizer.load_state_dict(state["optimizer"])
        history, best, elapsed = state["history"], state["best"], state["elapsed"]
        start_epoch = state["epoch"] + 1
        if rank == 0:
            print(f"resumed after epoch {state['epoch']} ({elapsed / 60:.1f} min trained)")
    net = DistributedDataParallel(model) if world > 1 else model
    solvers = {}

    def score(pairs, hks=False, scored=model, stride=args.val_stride):
        for _, t in pairs:
            if (t, stride) not in solvers:
                solvers[t, stride] = DistanceTable(
                    records[t].mesh, scored_points(records[t], stride), cache=cache)
        return validate(scored, records, pairs, {t: solvers[t, stride] for _, t in pairs},
                        device=device, hks=hks, stride=stride, progress=not args.no_progress)

    if rank == 0 and not history:  # epoch 0: the untrained network and the HKS
        rows = score(val_pairs, hks=True)
        mean, flip = summary(rows)
        sample = float(np.mean([r["sample_mean"] for r in rows]))
        hks_mean, _ = summary(rows, "hks_mean")
        history.append({"epoch": 0, "steps": 0, "seconds": 0.0, "loss": float("nan"),
                        "step_seconds": float("nan"), "val_mean": mean, "val_flip": flip,
                        "hks_mean": hks_mean, "val_sample": sample})
        start = "untrained" if args.init is None else f"from {args.init.name}"
        print(f"epoch 0: {start} {100 * mean:.2f} (USE samples {100 * sample:.2f}), HKS "
              f"{100 * hks_mean:.2f} (x100)")
    for epoch in range(start_epoch, args.epochs + 1):
        if args.time_limit is not None and elapsed > 60 * args.time_limit:
            break
        rng = np.random.default_rng([args.seed, epoch, rank])
        generator = torch.Generator().manual_seed(int(rng.integers(2**31)))
        losses, seconds = [], []
        bar = tqdm(range(args.steps_per_epoch), desc=f"epoch {epoch}", leave=False,
                   disable=rank != 0 or args.no_progress)
        for _ in bar:
            pairs = random_pairs(train_names, args.batch_size, rng)
            value, sec = train_step(net, optimizer, records, pairs, loss=args.loss,
                                    auxiliary=args.auxiliary, device=device,
                                    generator=generator, tables=tables, num_points=args.points,
                                    candidates=candidates, rng=rng)
            losses.append(value)
            seconds.append(sec)
            bar.set_postfix(loss=f"{value:.4f}", s=f"{sec:.2f}")
        elapsed += sum(seconds)
        if rank == 0:
            rows = score(val_pairs)
            mean, flip = summary(rows)
            sample = float(np.mean([r["sample_mean"] for r in rows]))
            row = {"epoch": epoch, "steps": epoch * args.steps_per_epoch, "seconds": elapsed,
                   "loss": float(np.mean(losses)), "step_seconds": float(np.mean(seconds)),
                   "val_mean": mean, "val_flip": flip, "val_sample": sample}
            history.append(row)
            print(f"epoch {epoch}: loss {row['loss']:.4f}, {row['step_seconds']:.2f} s/step, "
                  f"val {100 * mean:.2f} (flips {flip:.2f}), USE samples {100 * sample:.2f}, "
                  f"{elapsed / 60:.1f} min", flush=True)
            payload = {"config": model.config, "state_dict": model.state_dict()}
            if row[args.select] < best:
                best = row[args.select]
                torch.save({"model": payload, "epoch": epoch, "val_mean": mean,
                            "val_sample": sample, "elapsed": elapsed},
                           args.out / "best.pt")
            torch.save({"model": payload, "optimizer": optimizer.state_dict(),
                        "history": history, "best": best, "elapsed": elapsed, "epoch": epoch},
                       last)
            write_curve(args.out / "curve.csv", history)
        if world > 1:
            dist.barrier()
    if world > 1:  # DDP keeps the replicas identical: check it
        total = torch.stack([p.detach().double().sum() for p in model.parameters()]).sum()
        gathered = [torch.zeros_like(total) for _ in range(world)]
        dist.all_gather(gathered, total)
        if rank == 0:
            agree = all(torch.allclose(g, gathered[0]) for g in gathered)
            print(f"{world} ranks {'agree' if agree else 'DISAGREE'} on the weights")
    if rank == 0:
        finish(args, model, records, score, final_pairs, history, elapsed)
    if world > 1:
        # free DDP's reducer while the process group lives: dropped at interpreter exit, it
        # makes gloo join its worker thread under the GIL that thread may need (a deadlock
        # seen in the test suite, tests/test_distributed.py)
        del net, optimizer
        gc.collect()
        dist.destroy_process_group()


def finish(args, model, records, score, final_pairs, history, elapsed) -> None:
    best_path = args.out / "best.pt"
    if best_path.exists():
        state = torch.load(best_path, map_location="cpu", weights_only=False)
        model.load_state_dict(state["model"]["state_dict"])
        print(f"best: epoch {state['epoch']}, val {100 * state['val_mean']:.2f}, USE samples "
              f"{100 * state.get('val_sample', float('nan')):.2f}")
    if args.export is not None:
        save_model(model.cpu(), args.export, trained_minutes=round(elapsed / 60, 1),
                   command=" ".join(sys.argv), epochs=len(history) - 1,
                   split="train tr_reg_000-069, validation tr_reg_070-079")
        print(f"exported {args.export} ({args.export.stat().st_size / 1e6:.2f} MB)")
    if not args.final:
        return
    stride = args.final_stride
    trained = score(final_pairs, hks=True, stride=stride)
    torch.manual_seed(args.seed)  # the same architecture with its initial weights
    untrained = score(final_pairs, scored=LearnedCorrespondence(**model.config), stride=stride)
    with open(args.out / "final.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["source", "target", "learned", "untrained", "hks", "learned_flip"])
        for row, base in zip(trained, untrained):
            writer.writerow([row["source"], row["target"], row["mean"], base["mean"],
                             row["hks_mean"], row["flip_rate"]])
    groups = {"among person 7": [r for r in range(len(trained))
                                 if trained[r]["source"][-2] == trained[r]["target"][-2] == "7"]}
    groups["cross"] = [r for r in range(len(trained)) if r not in set(groups["among person 7"])]
    for title, idx in groups.items():
        if not idx:
            continue
        learned, base = [trained[i] for i in idx], [untrained[i] for i in idx]
        print(f"{title} ({len(idx)} pairs): learned {100 * summary(learned)[0]:.2f}, "
              f"untrained {100 * summary(base)[0]:.2f}, HKS "
              f"{100 * summary(learned, 'hks_mean')[0]:.2f}, catastrophic (> 10) "
              f"{sum(r['mean'] > 0.10 for r in learned)}")


def main(argv=None) -> None:
    args = parse_args(argv)
    if args.quick:
        args.epochs, args.steps_per_epoch, args.width, args.channels = (
            min(args.epochs, 2), min(args.steps_per_epoch, 3), 16, 16)
        args.blocks, args.eigenpairs = 2, 16
    start = time.perf_counter()
    if args.quick:  # write the synthetic shapes once, before any worker reads them
        quick_collection(args.out / "quick_data")
    if args.workers > 1:
        with socket.socket() as s:  # a free port for the rendezvous
            s.bind(("127.0.0.1", 0))
            os.environ["MASTER_PORT"] = str(s.getsockname()[1])
        mp.spawn(run, args=(args.workers, args), nprocs=args.workers, join=True)
    else:
        run(0, 1, args)
    print(f"total {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
