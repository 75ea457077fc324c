"""Pure, batched, differentiable tensor ops; one file per paper stage.

Conventions: batch first; per-sample tensors ``[B, n, C]`` with bool masks ``[B, n]``
(True = valid); padding never changes a result; float32 and float64 on any device (only
:func:`hard_assignment` runs on the CPU). Bad input raises
:class:`~unispec_torch.errors.TensorError`.
"""

from unispec_torch.functional.affinity import (
    balance,
    default_singular_rtol,
    gaussian_affinity,
    median_nn_bandwidth,
    polar_factor,
    slh_orthogonalize,
    spatial_affinity,
)
from unispec_torch.functional.assignment import embedding_cost, hard_assignment, sinkhorn
from unispec_torch.functional.correspondence import (
    CorrespondenceResult,
    unified_spectral_correspondence,
)
from unispec_torch.functional.embedding import unified_spectral_embedding
from unispec_torch.functional.signatures import (
    combine_signature_pair,
    combine_signatures,
    geodesic_field,
    heat_kernel_map,
    heat_kernel_signature,
    hks_times,
    signature_block_scale,
)

__all__ = [
    "CorrespondenceResult",
    "balance",
    "combine_signature_pair",
    "combine_signatures",
    "embedding_cost",
    "gaussian_affinity",
    "geodesic_field",
    "hard_assignment",
    "heat_kernel_map",
    "heat_kernel_signature",
    "hks_times",
    "median_nn_bandwidth",
    "default_singular_rtol",
    "polar_factor",
    "signature_block_scale",
    "sinkhorn",
    "slh_orthogonalize",
    "spatial_affinity",
    "unified_spectral_correspondence",
    "unified_spectral_embedding",
]
