"""Correspondence quality: geodesic errors, sampling floor, error curves, symmetric flips.

Every function takes the geodesic distances **on the target** from the ground-truth image of
each source sample to all target vertices, ``dist_from_gt`` float ``[n, N_t]`` (or batched
``[B, n, N_t]``): row ``s`` holds ``d_T(pi_gt(s), .)``. That is ``O(n N_t)`` memory, never an
``N x N`` matrix; :func:`ground_truth_distances` computes it (and its mirror twin) with any
solver that has ``distances(sources)`` (e.g. ``unispec_torch.mesh.geodesics.GeodesicSolver``).

Error of the match ``phi(s)`` (a target vertex, ``-1`` = unmatched) of sample ``s``::

    e(s) = d_T(phi(s), pi_gt(s)) / scale

Two normalisations are used, **never mixed**, and every key says which one:

- ``scale = diameter`` (max geodesic distance on the target): the paper's Table 2 and
  Sahillioglu-Yemez convention, ``D_avg = mean_s e(s)``, ``D_max = max_s e(s)`` over the
  *matched* samples;
- ``scale = sqrt(area)`` of the target: the Princeton benchmark (Kim et al. 2011), whose
  cumulative curves (fraction of samples with ``e <= r`` for ``r`` in ``[0, 0.25]``) and AUC
  are the usual secondary figures.

With symmetric flips *allowed* the errors are computed against the ground truth and
against the mirrored ground truth ``sym o pi_gt``, and the map-level choice with the smaller
mean is kept (not a per-point minimum, which would be more lenient than the standard).

Inputs may be numpy arrays or torch tensors (any device); outputs follow the input type
(numpy float64, or torch in the distances' dtype/device). Batched forms take ``mask [B, n]``
(``False`` = padding) and return one value per batch element.

Files: :mod:`~unispec_torch.metrics.errors` (per-sample errors, sampling floor),
:mod:`~unispec_torch.metrics.curves` (cumulative curves, AUC),
:mod:`~unispec_torch.metrics.flips` (symmetric flips),
:mod:`~unispec_torch.metrics.summary` (one dict per match),
:mod:`~unispec_torch.metrics.ground_truth` (distances from the true images, ``.vts`` and
``.sym`` files, :func:`evaluate`), :mod:`~unispec_torch.metrics.dense` (errors of a dense
map, :func:`dense_geodesic_errors`), :mod:`~unispec_torch.metrics.template_points` (the
collections' metric: errors on ``.vts`` ground-truth points / sqrt(area), partial ground
truth allowed, flips from ``.sym.vts``, :func:`template_point_errors`).

Example:
    >>> import numpy as np
    >>> dist = np.abs(np.arange(5.0)[:, None] - np.arange(5.0)[None, :])  # a path graph
    >>> errors = geodesic_errors(dist, np.array([0, 2, 2, -1, 4]), scale=4.0)
    >>> errors.tolist()[:3], bool(np.isnan(errors[3]))
    ([0.0, 0.25, 0.0], True)
"""

from unispec_torch.metrics.curves import PRINCETON_THRESHOLDS, auc, error_curve
from unispec_torch.metrics.dense import dense_geodesic_errors
from unispec_torch.metrics.errors import (
    geodesic_errors,
    mean_max_errors,
    sampling_floor,
    symmetry_tolerant_errors,
)
from unispec_torch.metrics.flips import symmetric_flip_rate
from unispec_torch.metrics.ground_truth import (
    evaluate,
    ground_truth_distances,
    load_ground_truth,
    load_symmetry_map,
)
from unispec_torch.metrics.summary import summarize, summarize_batch
from unispec_torch.metrics.template_points import (
    PointErrors,
    dense_point_predictions,
    sparse_point_predictions,
    template_point_errors,
)

__all__ = [
    "PRINCETON_THRESHOLDS",
    "geodesic_errors",
    "symmetry_tolerant_errors",
    "sampling_floor",
    "error_curve",
    "auc",
    "symmetric_flip_rate",
    "mean_max_errors",
    "summarize",
    "summarize_batch",
    "ground_truth_distances",
    "evaluate",
    "load_symmetry_map",
    "load_ground_truth",
    "dense_geodesic_errors",
    "PointErrors",
    "template_point_errors",
    "dense_point_predictions",
    "sparse_point_predictions",
]
