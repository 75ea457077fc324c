"""The learned correspondence model: DiffusionNet features -> USE layer -> soft / hard.

:class:`LearnedCorrespondence` computes per-vertex features with a
:class:`~unispec_torch.learning.DiffusionNet` (input: WKS, or XYZ with random rotation and
scale during training), gathers them at the farthest-point samples, and feeds them as the
signatures of :class:`~unispec_torch.nn.UnifiedSpectralCorrespondence` (affinity ``R``, SLH,
unified embedding, Sinkhorn), so a loss on the soft output trains the network through the
paper's layers. ``layer="softmax"`` is the ablation: a row softmax of feature similarities
(cosine / ``softmax_temperature``) instead of the USE layer.

The Sinkhorn temperature used in training is the layer's own (0.05 by default, the same as
the library's ``UnifiedSpectralCorrespondence``), and a checkpoint stores it, so inference
runs the layer exactly as it was trained.

For the matcher: :func:`learned_features` gives the per-vertex features ``[N, C]`` of one
mesh (a drop-in replacement of the HKS), :func:`load_model` / :func:`save_model` read and
write checkpoints, :func:`pretrained_path` is the shipped FAUST_r model.

Example:
    >>> from unispec_torch.mesh.synthetic import synthetic_pair
    >>> mesh, _ = synthetic_pair(0, resolution=0)
    >>> model = LearnedCorrespondence(out_channels=8, width=16, num_blocks=1,
    ...                               num_eigenpairs=16, num_energies=16)
    >>> learned_features(model, mesh).shape
    torch.Size([434, 8])
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor, nn

from unispec_torch._checks import check_choice
from unispec_torch.errors import ConfigError, TensorError
from unispec_torch.learning.descriptors import (
    normalized_coordinates,
    random_rotations,
    wave_kernel_signature,
)
from unispec_torch.learning.diffusion_net import DiffusionNet
from unispec_torch.learning.losses import cosine_softmax
from unispec_torch.learning.shapes import ShapeBatch, collate_shapes, prepare_shape
from unispec_torch.nn import UnifiedSpectralCorrespondence

__all__ = [
    "LearnedCorrespondence",
    "SoftCorrespondence",
    "learned_features",
    "save_model",
    "load_model",
    "pretrained_path",
]

INPUTS = ("wks", "xyz")
LAYERS = ("use", "softmax")


class SoftCorrespondence:
    """Output of the softmax ablation: ``soft [B, n, m]`` and ``index [B, n]`` (row argmax)."""

    def __init__(self, soft: Tensor):
        self.soft = soft
        self.index = soft.argmax(-1)


class LearnedCorrespondence(nn.Module):
    """DiffusionNet features through the USE layer (module docstring).

    Args:
        input: ``"wks"`` (intrinsic) or ``"xyz"`` (coordinates, augmented in training).
        out_channels, width, num_blocks, gradient_features, dropout: of the DiffusionNet.
        num_eigenpairs: ``K``: the model uses the first ``K`` eigenpairs of a batch.
        num_energies: WKS channels.
        layer: ``"use"`` (the paper's layers) or ``"softmax"`` (ablation).
        softmax_temperature: of the ablation.
        augment_scale: XYZ training scales are drawn from ``[1 - a, 1 + a]``.
        correspondence: options of :class:`~unispec_torch.nn.UnifiedSpectralCorrespondence`
            (``hard=False`` forced while training).
    """

    def __init__(
        self,
        *,
        input: str = "wks",
        out_channels: int = 64,
        width: int = 64,
        num_blocks: int = 4,
        gradient_features: bool = True,
        dropout: float = 0.0,
        num_eigenpairs: int = 128,
        num_energies: int = 64,
        layer: str = "use",
        softmax_temperature: float = 0.07,
        augment_scale: float = 0.1,
        correspondence: dict | None = None,
    ) -> None:
        super().__init__()
        check_choice(input, "input", INPUTS)
        check_choice(layer, "layer", LAYERS)
        self.config = dict(
            input=input, out_channels=out_channels, width=width, num_blocks=num_blocks,
            gradient_features=gradient_features, dropout=dropout, num_eigenpairs=num_eigenpairs,
            num_energies=num_energies, layer=layer, softmax_temperature=softmax_temperature,
            augment_scale=augment_scale, correspondence=dict(correspondence or {}),
        )
        in_channels = 3 if input == "xyz" else num_energies
        self.network = DiffusionNet(
            in_channels, out_channels, width=width, num_blocks=num_blocks,
            gradient_features=gradient_features, dropout=dropout,
        )
        options = {"hard": False, **self.config["correspondence"]}
        self.layer = UnifiedSpectralCorrespondence(**options)

    def inputs(self, batch: ShapeBatch, *, generator=None) -> Tensor:
        """Network input ``[B, N, C_in]``; XYZ gets a random rotation and scale in training."""
        if self.config["input"] == "wks":
            K = self.config["num_eigenpairs"]
            return wave_kernel_signature(batch.evals[:, :K], batch.evecs[..., :K], batch.mass,
                                         num_energies=self.config["num_energies"])
        x = normalized_coordinates(batch.vertices, batch.mass)
        if self.training:
            B = x.shape[0]
            rot = random_rotations(B, generator=generator, dtype=x.dtype, device=x.device)
            a = self.config["augment_scale"]
            scale = 1 + a * (2 * torch.rand(B, 1, 1, generator=generator) - 1)
            x = (x @ rot.transpose(1, 2)) * scale.to(x.device, x.dtype)
        return x

    def features(self, batch: ShapeBatch, *, generator=None) -> Tensor:
        """Per-vertex learned features ``[B, N, C_out]`` (0 on padding)."""
        if not isinstance(batch, ShapeBatch):
            raise TensorError(f"batch must be a ShapeBatch (collate_shapes), got "
                              f"{type(batch).__name__}")
        K = self.config["num_eigenpairs"]
        if batch.evecs.shape[-1] < K:
            raise TensorError(
                f"the batch has {batch.evecs.shape[-1]} eigenpairs, the model needs "
                f"num_eigenpairs={K} (the first K are used)"
            )
        return self.network(
            self.inputs(batch, generator=generator), batch.evals[:, :K].contiguous(),
            batch.evecs[..., :K].contiguous(), batch.mass, batch.grad_x, batch.grad_y,
        )

    def correspond(self, features_s: Tensor, features_t: Tensor, source: ShapeBatch,
                   target: ShapeBatch):
        """Per-sample features ``[B, n, C]`` / ``[B, m, C]`` -> correspondence result."""
        for name, f, side in (("features_s", features_s, source), ("features_t", features_t,
                                                                  target)):
            if f.dim() != 3 or f.shape[:2] != side.sample_mask.shape:
                hint = (" (per-vertex: use batch.gather_samples)"
                        if f.dim() == 3 and f.shape[1] == side.mask.shape[1] else "")
                raise TensorError(f"{name} must be per-sample [B, n, C] = "
                                  f"{list(side.sample_mask.shape)} + [C], got "
                                  f"{list(f.shape)}{hint}")
        if self.config["layer"] == "softmax":
            return SoftCorrespondence(self.feature_softmax(features_s, features_t, source,
                                                           target))
        if source.sample_dist is None or target.sample_dist is None:
            raise TensorError("the USE layer needs sample_dist on both batches")
        return self.layer(
            features_s, features_t, source.sample_dist, target.sample_dist,
            mask_s=source.sample_mask, mask_t=target.sample_mask,
        )

    def feature_softmax(self, features_s: Tensor, features_t: Tensor, source: ShapeBatch,
                        target: ShapeBatch) -> Tensor:
        """The ablation's soft map ``[B, n, m]``: row softmax of cosine similarities /
        ``softmax_temperature`` (0 on padding)."""
        soft = cosine_softmax(features_s, features_t, self.config["softmax_temperature"],
                              target.sample_mask)
        return soft * source.sample_mask.unsqueeze(-1)

    def forward(self, source: ShapeBatch, target: ShapeBatch, *, generator=None,
                auxiliary: bool = False, per_vertex: bool = False):
        """Two batches (pair ``b`` = ``source[b] -> target[b]``) -> correspondence result
        (``.soft [B, n, m]``; ``.index`` with ``hard=True`` in the layer options); with
        ``auxiliary=True`` also the :meth:`feature_softmax` ``[B, n, m]`` of the same
        features: ``(result, soft)``; with ``per_vertex=True`` only the per-vertex features
        ``([B, N_s, C], [B, N_t, C])`` (for the point loss; through ``forward`` so that a
        DistributedDataParallel wrapper sees the call)."""
        vertex_s = self.features(source, generator=generator)
        vertex_t = self.features(target, generator=generator)
        if per_vertex:
            return vertex_s, vertex_t
        fs, ft = source.gather_samples(vertex_s), target.gather_samples(vertex_t)
        result = self.correspond(fs, ft, source, target)
        if auxiliary:
            return result, self.feature_softmax(fs, ft, source, target)
        return result


def learned_features(model: LearnedCorrespondence, shape, *, operators=None, cache=None,
                     device=None) -> Tensor:
    """Per-vertex features ``float32 [N, C]`` of one mesh (eval mode, no gradient).

    Args:
        model: a :class:`LearnedCorrespondence` (e.g. ``load_model(pretrained_path())``).
        shape: a :class:`~unispec_torch.mesh.TriMesh`, a
            :class:`~unispec_torch.learning.shapes.ShapeRecord` or a one-shape
            :class:`~unispec_torch.learning.shapes.ShapeBatch`.
        operators: for a mesh, its :class:`~unispec_torch.mesh.MeshOperators` with at least
            the model's ``num_eigenpairs`` eigenpairs (e.g. the matcher's 100) to reuse;
            default: computed (``num_eigenpairs`` of them).
        cache: :class:`~unispec_torch.mesh.cache.OperatorCache` for the preprocessing.
        device: where the network runs (default: the model's).

    Rows follow the mesh's (repaired) vertex order.
    """
    device = device or next(model.parameters()).device
    if isinstance(shape, ShapeBatch):
        if shape.mass.shape[0] != 1:
            raise TensorError(f"shape must be one shape, got a batch of {shape.mass.shape[0]}")
        batch = shape
    else:
        if not hasattr(shape, "gradients"):
            shape = prepare_shape(shape, num_eigenpairs=model.config["num_eigenpairs"],
                                  num_samples=0, cache=cache, operators=operators)
        batch = collate_shapes([shape], device=device)
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            return model.features(batch)[0]
    finally:
        model.train(was_training)


def save_model(model: LearnedCorrespondence, path, **metadata) -> None:
    """Write ``{"config", "state_dict", "metadata"}`` (float32 weights) to ``path``."""
    state = {k: v.detach().cpu().float() for k, v in model.state_dict().items()}
    torch.save({"config": model.config, "state_dict": state, "metadata": metadata}, path)


def load_model(path=None, *, device=None) -> LearnedCorrespondence:
    """A :class:`LearnedCorrespondence` from a checkpoint (default: :func:`pretrained_path`),
    in eval mode. Also reads the training script's checkpoints (``"model"`` key)."""
    path = Path(path) if path is not None else pretrained_path()
    if not path.is_file():
        raise ConfigError(f"no checkpoint at {path}")
    data = torch.load(path, map_location="cpu", weights_only=False)
    data = data.get("model", data)
    if not isinstance(data, dict) or "config" not in data or "state_dict" not in data:
        raise ConfigError(f"{path} is not a LearnedCorrespondence checkpoint")
    model = LearnedCorrespondence(**data["config"])
    model.load_state_dict(data["state_dict"])
    return model.to(device).eval()


def pretrained_path() -> Path:
    """The shipped FAUST_r checkpoint (see ``pretrained/README.md``)."""
    return Path(__file__).resolve().parent / "pretrained" / "faust_r_diffusionnet.pt"
