"""A small learned per-vertex feature network and the loss that trains it through the USE layer.

Why a spectral (DiffusionNet-style) network and not a message-passing GNN over the mesh
graph: the shapes we train on and the shapes we test on are different meshes (a synthetic
animal at 1-3K vertices, TOSCA cat at 28K, michael at 53K), and a GNN's receptive field is a
number of *edges*, so it changes with the resolution and the triangulation. Heat diffusion in
the stored Laplace-Beltrami eigenbasis is a property of the surface, not of its mesh
(the same network sees the same thing on a remeshed shape), it is cheap (``O(N K C)`` per
block with the ``K`` eigenpairs the pipeline already computes), it is isometry-invariant like
the HKS it refines, and it works directly on the padded ``[B, N, C]`` batches the layers take.
Its known limit is shared with every intrinsic descriptor: it cannot tell left from right.

The network (Sharp et al. 2022, "DiffusionNet", without the gradient features):

    x0 = standardise(log scaled HKS)          per shape, mass-weighted, per channel
    h  = W_in x0
    h  = h + MLP([h, diffuse_t(h)])           num_blocks times, one learned time per channel
    f  = W_out h

with ``diffuse_t(h) = Phi exp(-Lambda t A) Phi^T M h`` (``A`` the shape's area, which makes
``t`` dimensionless). :func:`expected_geodesic_error` is the training loss: the geodesic
error of the soft correspondence's expectation, normalised by the target's diameter.

Example:
    >>> import torch
    >>> B, N, K = 2, 50, 8
    >>> evals = torch.linspace(0, 5, K).expand(B, K)
    >>> evecs = torch.linalg.qr(torch.randn(B, N, K)).Q * (N ** 0.5)
    >>> mass = torch.full((B, N), 1.0 / N)
    >>> net = SpectralFeatureNet(in_channels=4, width=8, out_channels=3)
    >>> net(torch.rand(B, N, 4) + 0.1, evals, evecs, mass).shape
    torch.Size([2, 50, 3])
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from unispec_torch.errors import TensorError

__all__ = [
    "spectral_diffusion",
    "standardize_per_shape",
    "expected_geodesic_error",
    "SpectralFeatureNet",
    "LearnedFeatureCorrespondence",
    "correspondence_loss",
]


def _check_spectral(x: Tensor, evals: Tensor, evecs: Tensor, mass: Tensor) -> None:
    if x.dim() != 3:
        raise TensorError(f"x must be [B, N, C], got {list(x.shape)}")
    B, N, _ = x.shape
    if evecs.dim() != 3 or evecs.shape[:2] != (B, N):
        raise TensorError(f"evecs must be [B={B}, N={N}, K], got {list(evecs.shape)}")
    if evals.shape != (B, evecs.shape[2]):
        raise TensorError(f"evals must be [B={B}, K={evecs.shape[2]}], got {list(evals.shape)}")
    if mass.shape != (B, N):
        raise TensorError(f"mass must be [B={B}, N={N}], got {list(mass.shape)}")
    if not torch.isfinite(x).all():
        raise TensorError("x contains NaN or inf")


def spectral_diffusion(
    x: Tensor, evals: Tensor, evecs: Tensor, mass: Tensor, times: Tensor
) -> Tensor:
    """Heat diffusion of per-vertex channels in a truncated eigenbasis, one time per channel.

    ``y_c = Phi diag(exp(-lambda t_c A)) Phi^T M x_c`` with ``A = sum(mass)`` the shape's area,
    so ``t_c`` is dimensionless (the same ``t`` diffuses equally far on a shape of any scale).
    Padded vertices have ``mass = 0`` and zero eigenvector rows, so they neither contribute
    nor receive anything.

    Args:
        x: ``[B, N, C]`` per-vertex channels.
        evals: ``[B, K]``; evecs: ``[B, N, K]`` mass-orthonormal; mass: ``[B, N]`` (0 = padding).
        times: ``[C]`` positive diffusion times.

    Returns:
        ``[B, N, C]``, dtype of ``x``.
    """
    _check_spectral(x, evals, evecs, mass)
    if times.shape != (x.shape[-1],):
        raise TensorError(f"times must be [C={x.shape[-1]}], got {list(times.shape)}")
    area = mass.sum(-1, keepdim=True)  # [B, 1]
    coeffs = torch.einsum("bnk,bnc->bkc", evecs, x * mass.unsqueeze(-1))
    decay = torch.exp(-(evals * area).unsqueeze(-1) * times.view(1, 1, -1))  # [B, K, C]
    return torch.einsum("bnk,bkc->bnc", evecs, coeffs * decay)


def standardize_per_shape(x: Tensor, mass: Tensor, eps: float = 1e-6) -> Tensor:
    """Mass-weighted zero mean, unit variance per shape and channel; padding stays 0.

    Args:
        x: ``[B, N, C]``; mass: ``[B, N]`` (0 on padding).
    """
    weight = mass / mass.sum(-1, keepdim=True).clamp_min(torch.finfo(mass.dtype).tiny)
    weight = weight.unsqueeze(-1)
    mean = (weight * x).sum(1, keepdim=True)
    var = (weight * (x - mean) ** 2).sum(1, keepdim=True)
    return (x - mean) / torch.sqrt(var + eps) * (mass > 0).unsqueeze(-1)


def expected_geodesic_error(
    soft: Tensor, gt_distances: Tensor, mask: Tensor, scale: Tensor
) -> Tensor:
    """Loss: mean over valid source samples of ``sum_j P_ij d(g(i), t_j) / scale``.

    ``P`` is the soft correspondence with each row renormalised to a distribution over the
    target samples, ``d(g(i), t_j)`` the geodesic distance on the target from the
    ground-truth image of source sample ``i`` to target sample ``j``. Minimising it moves
    the soft mass onto target samples close to the true image (differentiable, zero only
    for a perfect map up to the sampling floor).

    Args:
        soft: ``[B, n, m]`` non-negative; padded entries 0.
        gt_distances: ``[B, n, m]`` (see ``PairBatch.ground_truth_distances``).
        mask: bool ``[B, n]``: source samples with ground truth.
        scale: ``[B]`` normalisation, e.g. the target's geodesic diameter.

    Returns:
        scalar tensor.
    """
    if soft.shape != gt_distances.shape or soft.shape[:2] != mask.shape:
        raise TensorError(
            f"soft {list(soft.shape)}, gt_distances {list(gt_distances.shape)} and mask "
            f"{list(mask.shape)} must agree as [B, n, m] / [B, n]"
        )
    if not bool(mask.any()):
        raise TensorError("no source sample has ground truth (mask is all False)")
    rows = soft / soft.sum(-1, keepdim=True).clamp_min(1e-12)
    per_sample = (rows * gt_distances).sum(-1) / scale.view(-1, 1)
    return per_sample[mask].mean()


class SpectralFeatureNet(nn.Module):
    """DiffusionNet-style intrinsic feature network (see the module docstring).

    Args:
        in_channels: input channels (e.g. the HKS's ``T``).
        width: hidden channels.
        out_channels: learned feature channels.
        num_blocks: diffusion blocks.
        time_range: initial dimensionless diffusion times, log-spaced over the channels.
        log_input: take ``log`` of the (positive) input first, as for the HKS.

    Forward:
        ``x [B, N, C_in]``, ``evals [B, K]``, ``evecs [B, N, K]``, ``mass [B, N]``
        -> ``[B, N, C_out]`` (0 on padded vertices).
    """

    def __init__(
        self,
        in_channels: int = 16,
        width: int = 32,
        out_channels: int = 16,
        num_blocks: int = 2,
        time_range: tuple[float, float] = (1e-3, 1e-1),
        log_input: bool = True,
    ) -> None:
        super().__init__()
        self.log_input = log_input
        self.input = nn.Linear(in_channels, width)
        lo, hi = (math.log(t) for t in time_range)
        self.log_times = nn.ParameterList(
            [nn.Parameter(torch.linspace(lo, hi, width)) for _ in range(num_blocks)]
        )
        self.mixers = nn.ModuleList(
            [
                nn.Sequential(nn.Linear(2 * width, width), nn.ReLU(), nn.Linear(width, width))
                for _ in range(num_blocks)
            ]
        )
        self.output = nn.Linear(width, out_channels)

    def forward(self, x: Tensor, evals: Tensor, evecs: Tensor, mass: Tensor) -> Tensor:
        _check_spectral(x, evals, evecs, mass)
        valid = (mass > 0).unsqueeze(-1)
        if self.log_input:
            if bool((x[valid.expand_as(x)] <= 0).any()):
                raise TensorError("log_input=True needs a positive input (e.g. the scaled HKS)")
            x = torch.log(torch.where(valid, x, torch.ones_like(x)))
        h = self.input(standardize_per_shape(x, mass)) * valid
        for log_time, mixer in zip(self.log_times, self.mixers):
            diffused = spectral_diffusion(h, evals, evecs, mass, log_time.exp())
            h = (h + mixer(torch.cat([h, diffused], dim=-1))) * valid
        return self.output(h) * valid


class LearnedFeatureCorrespondence(nn.Module):
    """Feature network + unified spectral correspondence on a padded batch of pairs.

    The network maps each vertex's input (``batch.source.hks``) to learned features; the
    features at the samples replace the HKS as the signatures inside
    :class:`unispec_torch.nn.UnifiedSpectralCorrespondence`, so a loss on the soft output
    trains the network through the SLH and embedding backward passes.

    Args:
        feature_net: maps ``(x [B,N,C], evals, evecs, mass)`` to ``[B, N, C_out]``
            (default :class:`SpectralFeatureNet` with ``in_channels=16``).
        field_weight: when set, the features are combined with the geodesic field of the
            batch's anchors (``PairAnchors``; paper eq. 6, ``f = [h; lambda y]`` with both
            blocks normalised over the pair: ``functional.combine_signature_pair``).
        correspondence: the correspondence layer (default
            ``UnifiedSpectralCorrespondence()`` with its defaults; for training pass one with
            ``hard=False``: the exact assignment runs on the CPU and has no gradient).

    Forward:
        ``batch`` (:class:`~unispec_torch.data.PairBatch` with ``hks``, ``evals``, ``evecs``,
        ``mass``, ``sample_index``, ``sample_dist`` on both sides) ->
        :class:`~unispec_torch.functional.CorrespondenceResult`.
    """

    def __init__(
        self,
        feature_net: nn.Module | None = None,
        correspondence=None,
        *,
        field_weight: float | None = None,
    ) -> None:
        super().__init__()
        self.field_weight = field_weight
        from unispec_torch.nn import UnifiedSpectralCorrespondence

        self.feature_net = feature_net if feature_net is not None else SpectralFeatureNet()
        self.correspondence = (
            correspondence if correspondence is not None else UnifiedSpectralCorrespondence()
        )

    def sample_features(self, side) -> Tensor:
        """Learned features at one side's samples: ``[B, n, C_out]``."""
        for name in ("hks", "evals", "evecs", "mass", "sample_index"):
            if getattr(side, name) is None:
                raise TensorError(f"the batch has no {name}: preprocess with the transforms")
        per_vertex = self.feature_net(side.hks, side.evals, side.evecs, side.mass)
        return side.gather_samples(per_vertex)

    @staticmethod
    def anchor_field(side) -> Tensor:
        """Geodesic field ``[B, n, k]`` of one side's samples to its anchors (eq. 6)."""
        from unispec_torch.functional import geodesic_field

        if side.anchor_index is None or side.sample_vertex_dist is None:
            raise TensorError("the geodesic field needs anchors (PairAnchors) and "
                              "sample_vertex_dist (SampleGeodesics('both'))")
        table = side.sample_vertex_dist  # [B, n, N]
        index = side.anchor_index.unsqueeze(1).expand(-1, table.shape[1], -1)
        distances = torch.gather(table, 2, index)  # [B, n, k]
        d_max = side.sample_dist.masked_fill(~torch.isfinite(side.sample_dist), 0).flatten(1)
        return geodesic_field(distances, d_max.amax(-1), anchor_mask=side.anchor_mask,
                              mask=side.sample_mask)

    def forward(self, batch):
        source, target = batch.source, batch.target
        for label, side in (("source", source), ("target", target)):
            if side.sample_dist is None:
                raise TensorError(
                    f"the batch's {label} has no sample_dist (the samples' pairwise "
                    f"geodesics): preprocess with SampleGeodesics"
                )
        features_s, features_t = self.sample_features(source), self.sample_features(target)
        if self.field_weight is not None:
            from unispec_torch.functional import combine_signature_pair

            features_s, features_t = combine_signature_pair(
                features_s, self.anchor_field(source), features_t, self.anchor_field(target),
                self.field_weight, mask_s=source.sample_mask, mask_t=target.sample_mask,
            )
        return self.correspondence(
            features_s,
            features_t,
            source.sample_dist,
            target.sample_dist,
            mask_s=source.sample_mask,
            mask_t=target.sample_mask,
        )


def correspondence_loss(result, batch, *, symmetric: bool = False) -> Tensor:
    """:func:`expected_geodesic_error` of ``result.soft`` against ``batch``'s ground truth,
    normalised by the targets' geodesic diameters.

    With ``symmetric=True`` (and ``sym`` maps in the batch) each pair's loss is the smaller of
    the loss against the ground truth and against its mirror image: intrinsic features
    cannot tell left from right on a symmetric shape (that is the anchors' job), and the
    mirror-blind loss would spend the network's capacity on an ambiguity it cannot resolve.
    """
    scale = batch.target_diameter()
    gt_dist, mask = batch.ground_truth_distances()
    rows = result.soft / result.soft.sum(-1, keepdim=True).clamp_min(1e-12)
    per_sample = (rows * gt_dist).sum(-1) / scale.view(-1, 1)
    if symmetric:
        sym_dist, sym_mask = batch.ground_truth_distances(mirrored=True)
        per_sample_sym = (rows * sym_dist).sum(-1) / scale.view(-1, 1)
        count = mask.sum(-1).clamp_min(1)
        direct = (per_sample * mask).sum(-1) / count
        mirrored = (per_sample_sym * sym_mask).sum(-1) / sym_mask.sum(-1).clamp_min(1)
        per_pair = torch.where(sym_mask.any(-1), torch.minimum(direct, mirrored), direct)
        valid = mask.any(-1)
        if not bool(valid.any()):
            raise TensorError("no source sample has ground truth")
        return per_pair[valid].mean()
    return expected_geodesic_error(result.soft, gt_dist, mask, scale)
