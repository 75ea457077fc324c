"""The methods the paper compares against, on the same batched, masked tensors.

- :mod:`~unispec_torch.baselines.jain_zhang`: spectral embedding of the geodesic affinity,
  aligned by the exhaustive ``2^k k!`` sign / order search (the paper's Table 1), then linear
  assignment.
- :mod:`~unispec_torch.baselines.mateus`: Laplacian eigenmaps, eigensignature (histogram)
  initialisation and EM with an orthogonal alignment, then linear assignment.
- :mod:`~unispec_torch.baselines.signature`: HKS matching (assignment / nearest neighbour)
  and assignment on the SLH affinity without the embedding.

Inputs follow the library's conventions: per-sample ``[B, n, C]`` (or distances
``[B, n, n]``) with bool masks ``[B, n]``; padding never changes a result.
"""

from unispec_torch.baselines.jain_zhang import (
    AlignmentResult,
    BruteForceAlignment,
    JainZhangCorrespondence,
    JainZhangResult,
    alignment_candidates,
    brute_force_alignment,
    chamfer_alignment_costs,
    geodesic_affinity_embedding,
    jain_zhang_correspondence,
    num_alignment_candidates,
)
from unispec_torch.baselines.mateus import (
    EMAlignmentResult,
    MateusCorrespondence,
    MateusResult,
    eigensignature_histograms,
    em_orthogonal_alignment,
    histogram_alignment,
    laplacian_eigenmap,
    mateus_correspondence,
)
from unispec_torch.baselines.signature import (
    HKSMatching,
    SignatureMatchResult,
    SLHAssignment,
    hks_matching,
    slh_assignment,
)

__all__ = [
    "AlignmentResult",
    "BruteForceAlignment",
    "EMAlignmentResult",
    "HKSMatching",
    "JainZhangCorrespondence",
    "JainZhangResult",
    "MateusCorrespondence",
    "MateusResult",
    "SLHAssignment",
    "SignatureMatchResult",
    "alignment_candidates",
    "brute_force_alignment",
    "chamfer_alignment_costs",
    "eigensignature_histograms",
    "em_orthogonal_alignment",
    "geodesic_affinity_embedding",
    "histogram_alignment",
    "hks_matching",
    "jain_zhang_correspondence",
    "laplacian_eigenmap",
    "mateus_correspondence",
    "num_alignment_candidates",
    "slh_assignment",
]
