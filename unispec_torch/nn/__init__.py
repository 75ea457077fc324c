"""Thin ``nn.Module`` wrappers of :mod:`unispec_torch.functional` (hyper-parameters only)."""

from unispec_torch.nn.affinity import ScottLonguetHigginsAffinity, SpatialAffinity
from unispec_torch.nn.assignment import HardCorrespondence, SinkhornCorrespondence
from unispec_torch.nn.correspondence import UnifiedSpectralCorrespondence
from unispec_torch.nn.embedding import UnifiedSpectralEmbedding
from unispec_torch.nn.signatures import GeodesicFieldSignature, HeatKernelSignature

__all__ = [
    "GeodesicFieldSignature",
    "HardCorrespondence",
    "HeatKernelSignature",
    "ScottLonguetHigginsAffinity",
    "SinkhornCorrespondence",
    "SpatialAffinity",
    "UnifiedSpectralCorrespondence",
    "UnifiedSpectralEmbedding",
]
