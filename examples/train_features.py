"""Train a learned feature layer through the unified spectral correspondence, end to end.

A DiffusionNet-style spectral network (:class:`unispec_torch.features.SpectralFeatureNet`)
maps each vertex's log scaled HKS to learned features; the features at the samples replace
the HKS inside :class:`unispec_torch.nn.UnifiedSpectralCorrespondence`, and the expected
geodesic error of the soft correspondence (mirror-tolerant, see
:func:`unispec_torch.features.correspondence_loss`) trains the network through the Sinkhorn,
embedding and SLH backward passes.

Data (every pair has exact ground truth):

- training: random pose pairs of the embedded synthetic animal (random proportions), and one
  TOSCA family (default **cat**: cat0, cat1) remeshed to about 3K vertices with several seeds
  (geodesic Voronoi remeshing of :func:`unispec_torch.pairs.remesh`: no two meshes share
  connectivity, ground truth through the cells);
- validation (logged every epoch, batched metrics: geodesic error, AUC, flip rate): held-out
  synthetic pairs (other seeds);
- test, never seen in training in any form: the other TOSCA family (default **michael**:
  michael1 <-> michael2, both directions), remeshed to about 5K vertices with seeds of its
  own; ``--test-on cat`` swaps the roles, ``--full-resolution`` adds the original pair.

It prints the held-out table (plain HKS, the untrained network and the trained one in the
same layer, with and without the anchors' geodesic field: D_avg, the sampling floor and
their ratio, AUC with and without mirror flips allowed, flip rate) and saves the training
curve.

Run (about 3 minutes on this 2-core machine, a first run adds about 2 minutes of cached
preprocessing under ``--cache``)::

    python examples/train_features.py
    python examples/train_features.py --long        # more data, samples and epochs
"""

from __future__ import annotations

import argparse
import copy
import os
import time
import warnings

# one thread by default: these batches are small, and on a shared 2-core machine two threads
# per process made each step 10-20x slower (OpenMP threads waiting for each other)
from _threads import set_thread_variables  # noqa: E402  (before numpy)

set_thread_variables()

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch_geometric.transforms import Compose  # noqa: E402

from unispec_torch.data import PairData, collate_pairs  # noqa: E402
from unispec_torch.data.synthetic import SyntheticPairs  # noqa: E402
from unispec_torch.features import (  # noqa: E402
    LearnedFeatureCorrespondence,
    SpectralFeatureNet,
    correspondence_loss,
)
from unispec_torch.metrics import sampling_floor, summarize_batch  # noqa: E402
from unispec_torch.nn import UnifiedSpectralCorrespondence  # noqa: E402
from unispec_torch.transforms import (  # noqa: E402
    ComputeOperators,
    HeatKernelSignature,
    PairAnchors,
    SampleGeodesics,
    SamplePoints,
    mesh_to_data,
)

SHARED = os.environ.get(
    "UNISPEC_SHARED_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
)


# ----------------------------------------------------------------------------- data
def preprocess(num_samples: int, k: int, cache: str) -> Compose:
    return Compose(
        [
            ComputeOperators(k=k, cache=cache),
            HeatKernelSignature(16),
            # independent samples on the two sides of a pair (seed from the mesh content)
            SamplePoints(num_samples, start="random", seed=None, cache=cache),
            SampleGeodesics("both", cache=cache),
        ]
    )


def remeshed_family(name: str, poses: list[str], seeds: list[int], num_vertices: int):
    """Remeshed versions of TOSCA poses: ``[(label, TriMesh, seed_vertices, sym)]``.

    ``seed_vertices[i]`` is the input vertex of new vertex ``i`` (TOSCA poses share the
    input vertex order); ``cell`` maps every input vertex to its new vertex.
    """
    from unispec_torch.mesh import load_mesh
    from unispec_torch.metrics import load_symmetry_map
    from unispec_torch.pairs import remesh

    out = []
    for pose in poses:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mesh = load_mesh(os.path.join(SHARED, "tosca", f"{pose}.off"))
        mirror_in = load_symmetry_map(
            os.path.join(SHARED, "tosca", f"{name}.sym"),
            int(mesh.report.input_vertices or mesh.num_vertices),
        )
        for seed in seeds:
            coarse, seed_vertices, cell = remesh(mesh, num_vertices, seed=seed)
            input_of = mesh.vertex_map[seed_vertices]
            position = np.full(len(mirror_in), -1, dtype=np.int64)
            position[mesh.vertex_map] = np.arange(mesh.num_vertices)
            sym = cell[position[mirror_in[input_of]]]
            out.append((f"{pose}-r{seed}", coarse, input_of, cell, position, sym))
    return out


def family_pairs(family, pre, *, cross_only: bool) -> list[PairData]:
    processed = {label: pre(mesh_to_data(mesh)) for label, mesh, *_ in family}
    pairs = []
    for a in family:
        for b in family:
            if a[0] == b[0] or (cross_only and a[0].split("-")[0] == b[0].split("-")[0]):
                continue
            label_s, _, input_s, _, _, sym_s = a
            label_t, mesh_t, _, cell_t, position_t, sym_t = b
            # source vertex -> its input vertex -> (shared TOSCA order) -> target cell
            gt_t = cell_t[position_t[input_s]]
            pair = PairData.from_meshes(
                processed[label_s],
                processed[label_t],
                gt_index_s=torch.arange(len(input_s)),
                gt_index_t=torch.from_numpy(gt_t),
                name=f"{label_s}->{label_t}",
            )
            pair.sym_s = torch.from_numpy(sym_s)
            pair.sym_t = torch.from_numpy(sym_t)
            pairs.append(pair)
    return pairs


def full_resolution_pair(source: str, target: str, name: str, pre) -> PairData:
    from unispec_torch.mesh import load_mesh
    from unispec_torch.pairs import ground_truth_on_meshes

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = load_mesh(os.path.join(SHARED, "tosca", f"{source}.off"))
        t = load_mesh(os.path.join(SHARED, "tosca", f"{target}.off"))
    sym_file = os.path.join(SHARED, "tosca", f"{name}.sym")
    gt, sym = ground_truth_on_meshes(s, t, "identity", sym_file)
    pair = PairData.from_meshes(
        pre(mesh_to_data(s)),
        pre(mesh_to_data(t)),
        gt_index_s=torch.arange(s.num_vertices),
        gt_index_t=torch.from_numpy(gt),
        name=f"{source}->{target}",
    )
    pair.sym_t = torch.from_numpy(sym)
    return pair


# ----------------------------------------------------------------------------- models
class PlainHKS(torch.nn.Module):
    """The baseline: the log scaled HKS itself as the per-vertex features."""

    def forward(self, x, evals, evecs, mass):
        return torch.log(torch.where(mass.unsqueeze(-1) > 0, x, torch.ones_like(x)))


def evaluate(model: LearnedFeatureCorrespondence, pairs: list[PairData], batch_size: int):
    """Batched held-out figures: per pair D_avg, floor, AUC (plain / flips allowed), flips."""
    rows = []
    model.eval()
    with torch.no_grad():
        for start in range(0, len(pairs), batch_size):
            batch = collate_pairs(pairs[start : start + batch_size])
            result = model(batch)
            dist, mask = batch.ground_truth_distances()
            sym_dist, _ = batch.ground_truth_distances(mirrored=True)
            scale = batch.target_diameter()
            mask = mask & batch.source.sample_mask
            # errors between samples: [B, n, m] from the targets' [m, N] tables, never N x N
            stats = summarize_batch(dist, result.index, scale, mask=mask, dist_from_sym_gt=sym_dist)
            for b in range(batch.batch_size):
                n = int(mask[b].sum())
                m = int(batch.target.sample_mask[b].sum())
                floor = sampling_floor(dist[b, :n, :m].double(), torch.arange(m), float(scale[b]))
                floor_avg = float(torch.nanmean(floor))
                rows.append(
                    {
                        "name": batch.names[b],
                        "D_avg": float(stats["D_avg"][b]),
                        "D_max": float(stats["D_max"][b]),
                        "floor": floor_avg,
                        "floor_ratio": float(stats["D_avg"][b]) / floor_avg,
                        "auc": float(stats["auc"][b]),
                        "auc_sym": float(stats["auc_sym"][b]),
                        "flip_rate": float(stats["flip_rate"][b]),
                    }
                )
    return rows


def mean_row(rows):
    keys = [k for k in rows[0] if k != "name"]
    return {k: float(np.nanmean([r[k] for r in rows])) for k in keys}


# ----------------------------------------------------------------------------- training
def batches(pairs: list[PairData], batch_size: int, rng: np.random.Generator):
    order = rng.permutation(len(pairs))
    for start in range(0, len(pairs), batch_size):
        yield [pairs[i] for i in order[start : start + batch_size]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--long", action="store_true", help="more data, samples and epochs")
    parser.add_argument("--epochs", type=int, default=None)
    parser.add_argument("--num-samples", type=int, default=None)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--lr", type=float, default=3e-3)
    parser.add_argument(
        "--temperature",
        type=float,
        default=0.1,
        help="Sinkhorn temperature of the training layer (relative to the cost)",
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--test-on",
        choices=["michael", "cat"],
        default="michael",
        help="the held-out TOSCA family; the other one is used for training",
    )
    parser.add_argument(
        "--full-resolution",
        action="store_true",
        help="also test on the full-resolution pair of the held-out family",
    )
    parser.add_argument("--cache", default=os.path.join("out", "cache"))
    parser.add_argument("--output", default=os.path.join("out", "train_features"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    epochs = args.epochs or (30 if args.long else 6)
    num_samples = args.num_samples or (200 if args.long else 100)
    num_synthetic = 64 if args.long else 16
    train_seeds = [0, 1, 2] if args.long else [0, 1]
    held_out = args.test_on
    trained_on = "cat" if held_out == "michael" else "michael"
    poses = {"cat": ["cat0", "cat1"], "michael": ["michael1", "michael2"]}
    os.makedirs(args.output, exist_ok=True)
    warnings.filterwarnings("ignore", category=RuntimeWarning, module="unispec_torch")

    t0 = time.perf_counter()
    pre = preprocess(num_samples, 64, args.cache)
    train = [
        SyntheticPairs(num_synthetic, resolution=1, pre_transform=pre, seed=args.seed)[i]
        for i in range(num_synthetic)
    ]
    family = remeshed_family(trained_on, poses[trained_on], train_seeds, 3000)
    train_tosca = family_pairs(family, pre, cross_only=False)
    val = [
        SyntheticPairs(8, resolution=1, pre_transform=pre, seed=1000 + args.seed)[i]
        for i in range(8)
    ]
    # the held-out family is never seen in training (other remeshing seeds as well)
    test_family = remeshed_family(held_out, poses[held_out], [101, 102], 5000)
    test = family_pairs(test_family, pre, cross_only=True)
    if args.full_resolution:
        test.append(full_resolution_pair(*poses[held_out], held_out, pre))
    # orientation-consistent anchors (from the HKS) for the rows with the geodesic field
    anchors = PairAnchors(cache=args.cache)
    test = [anchors(pair) for pair in test]
    print(
        f"data: {len(train)} synthetic + {len(train_tosca)} {trained_on} training pairs, "
        f"{len(val)} validation, {len(test)} {held_out} test pairs, {num_samples} samples "
        f"(prepared in {time.perf_counter() - t0:.0f} s)"
    )

    net = SpectralFeatureNet(in_channels=16, width=32, out_channels=16, num_blocks=2)
    # temperature 0.1 by default: at 0.05 the float32 plan is nearly a permutation, whose
    # implicit Sinkhorn backward is ill-conditioned (the ridge keeps it finite, not accurate)
    train_layer = UnifiedSpectralCorrespondence(hard=False, temperature=args.temperature)
    eval_layer = UnifiedSpectralCorrespondence(soft=False)
    model = LearnedFeatureCorrespondence(net, train_layer)
    learned_eval = LearnedFeatureCorrespondence(net, eval_layer)
    baseline = LearnedFeatureCorrespondence(PlainHKS(), eval_layer)
    # the same network before training: tells what training adds over the architecture
    untrained = LearnedFeatureCorrespondence(copy.deepcopy(net), eval_layer)
    optimizer = torch.optim.Adam(net.parameters(), lr=args.lr)
    rng = np.random.default_rng(args.seed)

    history = {
        "step_loss": [],
        "epoch": [],
        "train_loss": [],
        "val_D_avg": [],
        "val_auc": [],
        "val_flip": [],
        "val_auc_sym": [],
    }
    base_val = mean_row(evaluate(baseline, val, args.batch_size))
    print(
        f"validation, plain HKS: D_avg {base_val['D_avg']:.4f}  AUC {base_val['auc']:.3f}  "
        f"AUC(sym) {base_val['auc_sym']:.3f}  flips {base_val['flip_rate']:.2f}"
    )

    def record(epoch: int, train_loss: float, rows: dict) -> None:
        for key, value in (
            ("epoch", epoch),
            ("train_loss", train_loss),
            ("val_D_avg", rows["D_avg"]),
            ("val_auc", rows["auc"]),
            ("val_flip", rows["flip_rate"]),
            ("val_auc_sym", rows["auc_sym"]),
        ):
            history[key].append(value)

    rows = mean_row(evaluate(learned_eval, val, args.batch_size))
    record(0, float("nan"), rows)
    print(
        f"epoch   0  (untrained)         val D_avg {rows['D_avg']:.4f}  AUC {rows['auc']:.3f}  "
        f"AUC(sym) {rows['auc_sym']:.3f}  flips {rows['flip_rate']:.2f}"
    )
    step_times = []
    for epoch in range(epochs):
        model.train()
        losses = []
        groups = list(batches(train, args.batch_size, rng)) + list(
            batches(train_tosca, args.batch_size, rng)
        )
        for i in rng.permutation(len(groups)):
            batch = collate_pairs(groups[i])
            start = time.perf_counter()
            loss = correspondence_loss(model(batch), batch, symmetric=True)
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            optimizer.step()
            if batch.batch_size == 8:
                step_times.append(
                    (groups[i][0].name.startswith("synthetic"), time.perf_counter() - start)
                )
            losses.append(loss.item())
            history["step_loss"].append(loss.item())
        rows = mean_row(evaluate(learned_eval, val, args.batch_size))
        record(epoch + 1, float(np.mean(losses)), rows)
        print(
            f"epoch {epoch + 1:3d}  train loss {np.mean(losses):.4f}  val D_avg "
            f"{rows['D_avg']:.4f}  AUC {rows['auc']:.3f}  AUC(sym) {rows['auc_sym']:.3f}  "
            f"flips {rows['flip_rate']:.2f}"
        )

    synthetic_steps = [t for synthetic, t in step_times if synthetic]
    tosca_steps = [t for synthetic, t in step_times if not synthetic]
    print(
        f"time per training step (forward+backward+update), batch of 8 pairs, "
        f"{num_samples} samples, {args.threads} threads: synthetic (~900 vertices) median "
        f"{np.median(synthetic_steps):.2f} s"
        + (
            f", {trained_on} remeshed (~3K vertices) median {np.median(tosca_steps):.2f} s"
            if tosca_steps
            else ""
        )
    )

    print(
        f"\nheld-out test: TOSCA {held_out} (never seen in training), same layer, hard "
        "assignment;"
        " D_avg/D_max/floor in units of the target's geodesic diameter"
    )
    header = (
        f"{'features':<16}{'pairs':>6}{'D_avg':>8}{'D_max':>8}{'floor':>8}"
        f"{'ratio':>8}{'AUC':>7}{'AUC sym':>9}{'flips':>7}"
    )
    print(header)
    table = {}
    evaluators = (
        ("plain HKS", baseline),
        ("untrained net", untrained),
        ("learned", learned_eval),
        # the paper's f = [h; lambda y] with the anchors' geodesic field, lambda as the matcher
        ("HKS + field", LearnedFeatureCorrespondence(PlainHKS(), eval_layer, field_weight=3.0)),
        ("learned + field", LearnedFeatureCorrespondence(net, eval_layer, field_weight=3.0)),
    )
    for label, evaluator in evaluators:
        rows = evaluate(evaluator, test, 4)
        table[label] = rows
        r = mean_row(rows)
        print(
            f"{label:<16}{len(rows):>6}{r['D_avg']:>8.4f}{r['D_max']:>8.3f}{r['floor']:>8.4f}"
            f"{r['floor_ratio']:>8.2f}{r['auc']:>7.3f}{r['auc_sym']:>9.3f}"
            f"{r['flip_rate']:>7.2f}"
        )
    print(
        "per pair (floor ratio / AUC), features only:\n  "
        + "\n  ".join(
            f"{a['name']}: HKS {a['floor_ratio']:.2f}/{a['auc']:.3f}, learned "
            f"{b['floor_ratio']:.2f}/{b['auc']:.3f}"
            for a, b in zip(table["plain HKS"], table["learned"])
        )
    )
    learned, plain = mean_row(table["learned"]), mean_row(table["plain HKS"])
    initial = mean_row(table["untrained net"])

    def beats(a, b):
        return a["floor_ratio"] < b["floor_ratio"] and a["auc"] > b["auc"]

    for name, other in (("plain HKS", plain), ("the untrained network", initial)):
        verdict = "beat" if beats(learned, other) else "do NOT beat"
        print(
            f"verdict on the held-out pairs: the learned features {verdict} {name} "
            f"(floor ratio {other['floor_ratio']:.2f} -> {learned['floor_ratio']:.2f}, "
            f"AUC {other['auc']:.3f} -> {learned['auc']:.3f}, AUC with flips allowed "
            f"{other['auc_sym']:.3f} -> {learned['auc_sym']:.3f})"
        )

    plot(history, base_val, os.path.join(args.output, "training_curve.png"))
    torch.save(
        {"state_dict": net.state_dict(), "history": history, "table": table},
        os.path.join(args.output, "model.pt"),
    )
    print(
        f"saved {args.output}/training_curve.png and model.pt "
        f"(total {time.perf_counter() - t0:.0f} s)"
    )


def plot(history, base_val, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    steps = np.arange(1, len(history["step_loss"]) + 1)
    per_epoch = len(steps) / max(len(history["epoch"]) - 1, 1)
    axes[0].plot(steps / per_epoch, history["step_loss"], alpha=0.35, label="per step")
    axes[0].plot(history["epoch"][1:], history["train_loss"][1:], "o-", label="epoch mean")
    axes[0].set(
        xlabel="epoch",
        ylabel="expected geodesic error / diameter",
        title="training loss (mirror-tolerant)",
    )
    axes[0].legend()
    axes[1].plot(history["epoch"], history["val_D_avg"], "o-", label="learned")
    axes[1].axhline(base_val["D_avg"], color="gray", ls="--", label="plain HKS")
    axes[1].set(xlabel="epoch", ylabel="D_avg (diameter)", title="validation D_avg (synthetic)")
    axes[1].legend()
    axes[2].plot(history["epoch"], history["val_auc"], "o-", label="AUC learned")
    axes[2].plot(history["epoch"], history["val_auc_sym"], "s-", label="AUC (flips allowed)")
    axes[2].axhline(base_val["auc"], color="gray", ls="--", label="AUC plain HKS")
    axes[2].axhline(base_val["auc_sym"], color="gray", ls=":", label="AUC(sym) plain HKS")
    axes[2].set(xlabel="epoch", ylabel="AUC", title="validation AUC / flips")
    ax2 = axes[2].twinx()
    ax2.plot(history["epoch"], history["val_flip"], "r^-", alpha=0.5)
    ax2.set_ylabel("flip rate", color="r")
    axes[2].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
