"""Training and validation steps of :class:`~unispec_torch.learning.LearnedCorrespondence`.

Pure helpers the training script (``examples/train_features.py``) composes: random pair
batches from a list of shapes, one optimisation step (supervised or unsupervised loss on the
soft correspondence), validation on pairs with the collection metric for the learned
features and for a per-vertex HKS baseline read out the same way (nearest neighbour in
descriptor space), and the distributed setup (one process per worker, gloo on the CPU,
nccl on CUDA; gradients averaged by :class:`~torch.nn.parallel.DistributedDataParallel`).

Example:
    >>> import numpy as np
    >>> pairs = random_pairs(["a", "b", "c"], 4, np.random.default_rng(0))
    >>> len(pairs), all(s != t for s, t in pairs)
    (4, True)
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch
import torch.distributed as dist

from unispec_torch._checks import check_choice
from unispec_torch.errors import TensorError
from unispec_torch.functional import heat_kernel_signature
from unispec_torch.learning.evaluation import score_features
from unispec_torch.learning.losses import (
    distortion_loss,
    ground_truth_indices,
    point_supervised_loss,
    supervised_loss,
)
from unispec_torch.learning.model import learned_features
from unispec_torch.learning.shapes import collate_shapes
from unispec_torch.nn import UnifiedSpectralCorrespondence

__all__ = [
    "LOSSES",
    "random_pairs",
    "point_targets",
    "train_step",
    "hks_features",
    "validate",
    "sample_error",
    "setup_distributed",
]

LOSSES = ("supervised", "unsupervised", "points")


def random_pairs(names, count: int, rng: np.random.Generator) -> list[tuple[str, str]]:
    """``count`` ordered pairs of distinct names, uniformly at random."""
    names = list(names)
    out = []
    for _ in range(count):
        i, j = rng.choice(len(names), size=2, replace=False)
        out.append((names[i], names[j]))
    return out


def point_targets(source, target, tables, num_points: int, rng: np.random.Generator,
                  *, candidates) -> dict:
    """Keywords of :func:`~unispec_torch.learning.losses.point_supervised_loss` for the pairs
    ``source[b] -> target[b]`` of two :class:`~unispec_torch.learning.shapes.ShapeBatch` es.

    Per pair, ``num_points`` template points drawn among ``candidates`` (int template point
    indices) known on both shapes (when a pair has fewer, every pair of the batch keeps as
    many as the poorest); their truth distances come from ``tables[b]``, the target's
    :class:`~unispec_torch.learning.evaluation.DistanceTable` holding rows for its vertices
    of the candidates.

    Returns:
        ``{"points_s": long [B, R], "truth_dist": float32 [B, R, N_t], "mask_t": bool
        [B, N_t], "scale": [B]}`` (``scale`` = sqrt of each target's area).
    """
    if isinstance(num_points, bool) or not isinstance(num_points, int) or num_points < 1:
        raise TensorError(f"num_points must be a positive integer, got {num_points!r}")
    device = target.mass.device
    B, N_t = target.mask.shape
    candidates = np.asarray(candidates, dtype=np.int64)
    chosen = []
    for rs, rt in zip(source.records, target.records):
        if rs.points is None or rt.points is None:
            raise TensorError(f"{rs.name} -> {rt.name}: the point loss needs template points "
                              f"(prepare_shape(points=...))")
        size = min(len(rs.points), len(rt.points))
        if len(candidates) and (candidates.min() < 0 or candidates.max() >= size):
            raise TensorError(f"candidates must be template point indices in [0, {size}), got "
                              f"[{candidates.min()}, {candidates.max()}]")
        known = candidates[(rs.points[candidates] >= 0) & (rt.points[candidates] >= 0)]
        if len(known) == 0:
            raise TensorError(f"{rs.name} and {rt.name} share no template point")
        chosen.append(rng.choice(known, size=min(num_points, len(known)), replace=False))
    R = min(len(c) for c in chosen)
    points = np.zeros((B, R), dtype=np.int64)
    dist = np.zeros((B, R, N_t), dtype=np.float32)
    for b, (rs, rt, c) in enumerate(zip(source.records, target.records, chosen)):
        points[b] = rs.points[c[:R]]
        dist[b, :, : rt.num_vertices] = tables[b].distances(rt.points[c[:R]])
    return {"points_s": torch.as_tensor(points, device=device),
            "truth_dist": torch.as_tensor(dist, device=device), "mask_t": target.mask,
            "scale": target.mass.sum(-1).sqrt()}


def train_step(model, optimizer, records: dict, pairs, *, loss: str = "supervised",
               auxiliary: float = 0.0, device=None, generator=None, tables=None,
               num_points: int = 512, candidates=None, rng=None) -> tuple[float, float]:
    """One step on a batch of pairs: ``(loss value, seconds)``.

    ``model`` may be wrapped in DistributedDataParallel (its forward is called).
    ``auxiliary > 0`` adds that weight times the same loss on the plain feature softmax of
    the same features (a direct signal next to the one through the USE layer).
    ``loss="points"`` is :func:`~unispec_torch.learning.losses.point_supervised_loss` in both
    directions of each pair, on ``num_points`` template points drawn among ``candidates``
    (:func:`point_targets`, with ``tables`` ``{name: DistanceTable}`` and the numpy generator
    ``rng``, default seeded 0); it needs no USE layer.
    """
    check_choice(loss, "loss", LOSSES)
    start = time.perf_counter()
    source = collate_shapes([records[s] for s, _ in pairs], device=device)
    target = collate_shapes([records[t] for _, t in pairs], device=device)
    model.train()
    if loss == "points":
        if tables is None or candidates is None:
            raise TensorError("loss='points' needs tables (a DistanceTable per shape) and "
                              "candidates (template point indices)")
        missing = sorted({n for pair in pairs for n in pair if n not in tables})
        if missing:
            raise TensorError(f"no distance table for {', '.join(missing)}")
        if auxiliary > 0:
            raise TensorError("auxiliary is a term of the USE-layer losses, not of loss='points'")
        rng = rng if rng is not None else np.random.default_rng(0)
        fs, ft = model(source, target, generator=generator, per_vertex=True)
        tau = getattr(model, "module", model).config["softmax_temperature"]
        forward = point_targets(source, target, [tables[t] for _, t in pairs], num_points, rng,
                                candidates=candidates)
        backward = point_targets(target, source, [tables[s] for s, _ in pairs], num_points,
                                 rng, candidates=candidates)
        value = 0.5 * (point_supervised_loss(fs, ft, temperature=tau, **forward)
                       + point_supervised_loss(ft, fs, temperature=tau, **backward))
    else:
        criterion = supervised_loss if loss == "supervised" else distortion_loss
        if auxiliary > 0:
            result, soft = model(source, target, generator=generator, auxiliary=True)
            value = criterion(result.soft, source, target) + auxiliary * criterion(
                soft, source, target)
        else:
            result = model(source, target, generator=generator)
            value = criterion(result.soft, source, target)
    optimizer.zero_grad(set_to_none=True)
    value.backward()
    optimizer.step()
    return float(value.detach()), time.perf_counter() - start


def hks_features(record, *, num_times: int = 16, device=None) -> torch.Tensor:
    """Log scaled HKS ``float32 [N, T]`` of one record: the per-vertex baseline."""
    evals = torch.as_tensor(record.evals, dtype=torch.float32, device=device)[None]
    evecs = torch.as_tensor(record.evecs, dtype=torch.float32, device=device)[None]
    return heat_kernel_signature(evals, evecs, num_times=num_times, log=True)[0]


def validate(model, records: dict, pairs, solvers: dict, *, device=None, hks: bool = False,
             stride: int = 1, progress: bool = False) -> list[dict]:
    """Collection metric per pair: ``[{"source", "target", "mean", "flip_rate", ...}]``.

    Args:
        model: a :class:`~unispec_torch.learning.LearnedCorrespondence` (not DDP-wrapped),
            or None to score only the HKS.
        records: ``{name: ShapeRecord}`` with template points.
        pairs: ``[(source, target)]``.
        solvers: ``{target name: solver}`` (e.g. :class:`~.evaluation.DistanceTable`).
        hks: also score the HKS baseline (key ``"hks_mean"``, ``"hks_flip_rate"``).
        stride: score every ``stride``-th template point.
    """
    names = sorted({n for pair in pairs for n in pair})
    feats = {}
    if model is not None:
        feats = {n: learned_features(model, records[n], device=device) for n in names}
        layer = UnifiedSpectralCorrespondence(**{**model.layer.options, "hard": True,
                                                 "soft": False})
    base = {n: hks_features(records[n], device=device) for n in names} if hks else {}
    rows = []
    iterator = pairs
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(pairs, desc="validate", leave=False)
    for s, t in iterator:
        row = {"source": s, "target": t}
        if feats:
            row["sample_mean"] = sample_error(feats[s], feats[t], records[s], records[t], layer)
        for prefix, table in (("", feats), ("hks_", base)):
            if table:
                err = score_features(table[s], table[t], records[s], records[t], solvers[t],
                                     stride=stride)
                row[f"{prefix}mean"], row[f"{prefix}flip_rate"] = err.mean, err.flip_rate
        rows.append(row)
    return rows


def sample_error(features_s, features_t, source, target, layer) -> float:
    """Sample-level error of the USE layer's exact assignment on given per-vertex features:
    mean over source samples of ``d_T(y_i, t_{pi(i)}) / sqrt(A_T)`` (what the losses train;
    cheap: no dense map, the records' sample distance tables)."""
    batch_s, batch_t = collate_shapes([source]), collate_shapes([target])
    fs = batch_s.gather_samples(features_s[None].to(batch_s.mass))
    ft = batch_t.gather_samples(features_t[None].to(batch_t.mass))
    with torch.no_grad():
        index = layer(fs, ft, batch_s.sample_dist, batch_t.sample_dist).index
    gt, mask = ground_truth_indices(batch_s, batch_t)
    d = batch_t.sample_vertex_dist[0, index[0].clamp_min(0), gt[0]]
    ok = mask[0] & (index[0] >= 0)
    return float(d[ok].mean() / batch_t.mass.sum().sqrt())


def setup_distributed(rank: int, world_size: int, *, backend: str | None = None,
                      port: int = 29531) -> str:
    """Join the process group (localhost rendezvous); returns the backend used."""
    backend = backend or ("nccl" if torch.cuda.is_available() else "gloo")
    os.environ.setdefault("MASTER_ADDR", "127.0.0.1")
    os.environ.setdefault("MASTER_PORT", str(port))
    dist.init_process_group(backend, rank=rank, world_size=world_size)
    return backend
