"""Stage 3 of the pipeline: the unified spectral embedding's layers on a batch of pairs.

For each anchored pair, :func:`pair_features` builds the combined signature (HKS and the
geodesic field to the anchors, eq. 6) and the samples' geodesic distances; :func:`correspond`
pads the pairs into one batch and runs the spatial affinities, SLH, the unified embedding and
Sinkhorn (soft) (:func:`~unispec_torch.functional.unified_spectral_correspondence`), then a
linear assignment (hard) per pair, on a cost that adds the orientation disagreement with the
anchors (:func:`orientation_penalty`) when ``assignment_orientation_weight > 0``. Padding
never changes a result.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from unispec_torch.matching.anchors import AnchorResult
from unispec_torch.matching.config import MatcherConfig
from unispec_torch.matching.orientation import orientation_disagreement
from unispec_torch.matching.stages import AnchoredPair, Assignment, PreparedShape


def correspond(pairs: list[AnchoredPair], config: MatcherConfig) -> list[Assignment]:
    """Stage 3: soft and hard sample correspondences of every pair, on one padded batch.

    Args:
        pairs: stage-2 results (:func:`~unispec_torch.matching.anchoring.anchor_pair`).
        config: the :class:`~unispec_torch.matching.MatcherConfig` (layer constants).

    Returns:
        One :class:`~unispec_torch.matching.stages.Assignment` per pair (soft float32
        ``[n, m]``, hard int64 ``[n]``), in order.
    """
    return _run_layers(
        [pair_features(p.source, p.target, p.anchors, config) for p in pairs],
        [orientation_penalty(p.source, p.target, p.anchors, config) for p in pairs],
        config,
    )


def pair_features(
    ps: PreparedShape, pt: PreparedShape, anchors: AnchorResult, config: MatcherConfig
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The tensors the learning layers get for one pair (eq. 6 signatures and distances).

    Args:
        ps, pt: prepared source / target
            (:func:`~unispec_torch.matching.prepare.prepare_shape`), ``n`` / ``m`` samples.
        anchors: anchor correspondences between their samples (``MatchResult.anchors``).
        config: the :class:`~unispec_torch.matching.MatcherConfig`.

    Returns:
        ``(f_s [n, C], f_t [m, C], D_s [n, n], D_t [m, m])`` in the configured dtype:
        HKS concatenated with the geodesic field to the anchors (normalised as configured)
        and the samples' geodesic distances. Baselines use them to run on exactly the
        signatures of the unified method.
    """
    from unispec_torch.functional.signatures import combine_signature_pair, geodesic_field

    cfg = config
    dtype = torch.float64 if cfg.dtype == "float64" else torch.float32
    ds = torch.as_tensor(ps.pairwise, dtype=dtype)[None]
    dt = torch.as_tensor(pt.pairwise, dtype=dtype)[None]
    field_s = geodesic_field(ds[:, :, anchors.source], torch.tensor([ps.d_max], dtype=dtype))
    field_t = geodesic_field(dt[:, :, anchors.target], torch.tensor([pt.d_max], dtype=dtype))
    hs = torch.as_tensor(ps.hks, dtype=dtype)[None]
    ht = torch.as_tensor(pt.hks, dtype=dtype)[None]
    fs, ft = combine_signature_pair(
        hs,
        field_s,
        ht,
        field_t,
        weight=cfg.signature_weight,
        normalize=cfg.normalize_signatures,
    )
    return fs[0], ft[0], ds[0], dt[0]


def orientation_penalty(ps, pt, anchors, config: MatcherConfig) -> np.ndarray | None:
    """float64 ``[n, m]`` orientation term of the final assignment (None when off).

    The orientation disagreement with the anchors (a sample and its mirror twin have
    nearly the same signatures and embedding; the anchors' orientation tells them apart).
    """
    weight = config.assignment_orientation_weight
    if weight <= 0 or not config.use_orientation or anchors.num_anchors < 2:
        return None
    return weight * orientation_disagreement(ps.frames, pt.frames, anchors.source, anchors.target)


def _run_layers(batch, penalties, config: MatcherConfig) -> list[Assignment]:
    """Run the layers on one padded batch of :func:`pair_features`; one assignment a pair."""
    from unispec_torch.functional.affinity import (
        gaussian_affinity,
        median_nn_bandwidth,
        slh_orthogonalize,
    )
    from unispec_torch.functional.correspondence import unified_spectral_correspondence

    cfg = config
    device = torch.device(cfg.device)
    B = len(batch)
    n_max = max(f[0].shape[0] for f in batch)
    m_max = max(f[1].shape[0] for f in batch)
    # pairs may keep different anchor counts: zero channels change no feature distance
    C = max(f[0].shape[1] for f in batch)
    dtype = batch[0][0].dtype
    fs = torch.zeros(B, n_max, C, dtype=dtype)
    ft = torch.zeros(B, m_max, C, dtype=dtype)
    ds = torch.zeros(B, n_max, n_max, dtype=dtype)
    dt = torch.zeros(B, m_max, m_max, dtype=dtype)
    ms = torch.zeros(B, n_max, dtype=torch.bool)
    mt = torch.zeros(B, m_max, dtype=torch.bool)
    for b, (a, c, d, e) in enumerate(batch):
        n, m = a.shape[0], c.shape[0]
        k = a.shape[1]
        fs[b, :n, :k], ft[b, :m, :k], ds[b, :n, :n], dt[b, :m, :m] = a, c, d, e
        ms[b, :n], mt[b, :m] = True, True
    fs, ft, ds, dt, ms, mt = (x.to(device) for x in (fs, ft, ds, dt, ms, mt))
    if cfg.assignment == "embedding":
        res = unified_spectral_correspondence(
            fs,
            ft,
            ds,
            dt,
            mask_s=ms,
            mask_t=mt,
            spatial_weight=cfg.spatial_weight,
            sigma=cfg.sigma,
            dim=cfg.dim,
            orthogonalize=cfg.orthogonalize,
            balance=cfg.balance,
            temperature=cfg.temperature,
            max_iter=cfg.sinkhorn_iterations,
        )
        soft, cost = res.soft, res.cost
    else:
        sigma = cfg.sigma
        if sigma is None:
            sigma = median_nn_bandwidth(fs, ft, mask_x=ms, mask_y=mt)
        if cfg.assignment == "signatures":
            cost = torch.cdist(fs, ft)
        else:
            aff = gaussian_affinity(fs, ft, sigma, mask_x=ms, mask_y=mt)
            aff = slh_orthogonalize(aff, mask_x=ms, mask_y=mt, clip=True)
            cost = -aff
        from unispec_torch.functional.assignment import sinkhorn

        scale = cost[ms[:, :, None] & mt[:, None, :]].abs().mean().clamp_min(1e-12)
        soft = sinkhorn(
            cost / scale,
            mask_s=ms,
            mask_t=mt,
            temperature=cfg.temperature,
            max_iter=cfg.sinkhorn_iterations,
        )
    out = []
    cost = cost.detach().cpu().double().numpy()
    soft = soft.detach().cpu().float().numpy()
    for b, (a, c, _, _) in enumerate(batch):
        n, m = a.shape[0], c.shape[0]
        pair_cost = cost[b, :n, :m]
        if penalties is not None and penalties[b] is not None:
            # orientation w.r.t. the anchors, on the cost's own scale
            pair_cost = pair_cost / max(np.abs(pair_cost).mean(), 1e-12) + penalties[b]
        hard = _assign(pair_cost)
        out.append(Assignment(soft=soft[b, :n, :m], hard=hard))
    return out


def _assign(cost: np.ndarray) -> np.ndarray:
    """Linear assignment of a ``[n, m]`` cost: target per source (-1 = left out)."""
    rows, cols = linear_sum_assignment(cost)
    hard = np.full(cost.shape[0], -1, dtype=np.int64)
    hard[rows] = cols
    return hard
