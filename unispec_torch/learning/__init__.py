"""Learned per-vertex features trained through the USE layer.

- :mod:`~unispec_torch.learning.gradient_operators`: tangent frames, sparse gradient
  operators (cached per mesh), their block-diagonal batch form;
- :mod:`~unispec_torch.learning.diffusion_net`: DiffusionNet with spatial gradient features;
- :mod:`~unispec_torch.learning.descriptors`: WKS and augmented XYZ inputs;
- :mod:`~unispec_torch.learning.shapes`: per-shape preprocessing and the padded batch;
- :mod:`~unispec_torch.learning.losses`: supervised / unsupervised losses on the soft map, and
  the per-vertex point loss;
- :mod:`~unispec_torch.learning.model`: features -> USE layer, checkpoints, the features of
  one mesh for the matcher (:func:`learned_features`);
- :mod:`~unispec_torch.learning.evaluation`, :mod:`~unispec_torch.learning.training`: the
  collection metric of feature maps, training / validation steps, DDP setup.
"""

from unispec_torch.learning.diffusion_net import DiffusionNet, DiffusionNetBlock
from unispec_torch.learning.gradient_operators import (
    GradientOperators,
    batch_gradient_operators,
    gradient_operators,
)
from unispec_torch.learning.losses import distortion_loss, point_supervised_loss, supervised_loss
from unispec_torch.learning.model import (
    LearnedCorrespondence,
    learned_features,
    load_model,
    pretrained_path,
    save_model,
)
from unispec_torch.learning.shapes import (
    ShapeBatch,
    ShapeRecord,
    collate_shapes,
    prepare_collection,
    prepare_shape,
)

__all__ = [
    "DiffusionNet",
    "DiffusionNetBlock",
    "GradientOperators",
    "gradient_operators",
    "batch_gradient_operators",
    "supervised_loss",
    "point_supervised_loss",
    "distortion_loss",
    "LearnedCorrespondence",
    "learned_features",
    "load_model",
    "save_model",
    "pretrained_path",
    "ShapeBatch",
    "ShapeRecord",
    "prepare_shape",
    "prepare_collection",
    "collate_shapes",
]
