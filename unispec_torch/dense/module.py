"""``nn.Module`` form of :func:`~unispec_torch.dense.dense_correspondence`."""

from __future__ import annotations

from torch import nn

from unispec_torch.dense.correspondence import DenseMap, dense_correspondence
from unispec_torch.dense.neighbors import (
    MAX_BLOCK,
)
from unispec_torch.errors import ConfigError


class DenseCorrespondence(nn.Module):
    """Module form of :func:`dense_correspondence` (stores the hyper-parameters).

    Example:
        >>> module = DenseCorrespondence(final_size=60, bijective=True)
        >>> module.final_size
        60
    """

    def __init__(self, **options):
        super().__init__()
        unknown = set(options) - set(_DEFAULTS)
        if unknown:
            raise ConfigError(f"unknown option(s) {sorted(unknown)}; known: {sorted(_DEFAULTS)}")
        for name, value in {**_DEFAULTS, **options}.items():
            setattr(self, name, value)

    def forward(
        self,
        evals_s, evecs_s, mass_s,  # the source basis
        evals_t, evecs_t, mass_t,  # the target basis
        source_indices, target_indices,  # the matched vertices
        *,
        weights=None,
        faces_t=None,
    ) -> DenseMap:
        return dense_correspondence(
            evals_s, evecs_s, mass_s,
            evals_t, evecs_t, mass_t,
            source_indices, target_indices,
            weights=weights,
            faces_t=faces_t,
            **{k: getattr(self, k) for k in _DEFAULTS},
        )


_DEFAULTS = {
    "initial_size": 20,
    "final_size": 100,
    "step": 4,
    "fine_step": None,
    "fine_from": None,
    "num_subset": 3000,
    "commutativity": 0.1,
    "num_times": 4,
    "robust_iterations": 3,
    "bijective": True,
    "coarse_assignment": None,
    "orthogonal": False,
    "refine_iterations": 2,
    "spectral_damping": 3.0,
    "landmark_weight": 0.5,
    "landmark_time": 1.0,
    "final_landmark_weight": 0.0,
    "landmark_release": 1.0,
    "refine_landmarks": False,
    "search": "auto",
    "probes": 16,
    "exact_limit": 50_000_000,
    "precise": False,
    "inverse": False,
    "seed": 0,
    "max_block": MAX_BLOCK,
}
