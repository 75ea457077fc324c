"""Dense correspondence: from ~200 matched samples to a map for every source vertex.

The sparse matcher (:mod:`unispec_torch.matching`) assigns about 200 samples; its error has a
floor set by the sample spacing. This package turns those matches into a vertex-to-vertex map
``T: S -> T`` (``point_map[i]`` = target vertex of source vertex ``i``) through functional
maps, and refines it below the sampling floor with spectral upsampling (ZoomOut, Melzi et al.
2019). One job per file:

- :mod:`~unispec_torch.dense.bases`: unit-area eigenbases of a pair (:func:`pair_bases`,
  :func:`normalize_eigenbasis`);
- :mod:`~unispec_torch.dense.neighbors`: chunked nearest neighbours (exact, mutual,
  cell-probed, graph-walk);
- :mod:`~unispec_torch.dense.landmarks`: landmark heat kernels and the landmark
  functional map;
- :mod:`~unispec_torch.dense.zoomout`: pointwise functional maps and ZoomOut;
- :mod:`~unispec_torch.dense.precise`: precise maps (triangle + barycentric);
- :mod:`~unispec_torch.dense.correspondence`: :func:`dense_correspondence`, the pipeline
  (its steps are listed there), :class:`DenseMap`, :func:`soft_to_landmarks`;
- :mod:`~unispec_torch.dense.module`: :class:`DenseCorrespondence` (``nn.Module``);
- :mod:`~unispec_torch.dense.transfer`: :func:`spectral_transfer`, the cheap map the
  matcher's refinement restarts from;
- :mod:`~unispec_torch.dense.disagreement`: :func:`descriptor_disagreement`, which decides
  between twin anchor families;
- :mod:`~unispec_torch.dense.reversed_regions`: :func:`face_orientation`,
  :func:`sample_orientation` and :func:`relandmark_reversed` (the matches of regions the map
  reverses are released, and the map computed again);
- :mod:`~unispec_torch.dense.from_match`: :func:`dense_from_match`, the dense stage of the
  pipeline (a :class:`~unispec_torch.matching.MatchResult` in, a point map out;
  :func:`dense_match`: the same with what it measured, a :class:`DenseMatch`).

Scoring a dense map is evaluation and lives in :mod:`unispec_torch.metrics`
(:func:`~unispec_torch.metrics.dense_geodesic_errors`, re-exported here for older code).
"""

from unispec_torch.dense.bases import normalize_eigenbasis, pair_bases
from unispec_torch.dense.correspondence import DenseMap, dense_correspondence, soft_to_landmarks
from unispec_torch.dense.disagreement import descriptor_disagreement
from unispec_torch.dense.from_match import (
    DenseMatch,
    coarse_disagreement,
    coarse_from_match,
    dense_from_match,
    dense_map_doubts,
    dense_match,
)
from unispec_torch.dense.landmarks import landmark_functional_map, landmark_heat_kernels
from unispec_torch.dense.module import DenseCorrespondence
from unispec_torch.dense.neighbors import (
    MAX_BLOCK,
    cell_nearest_neighbor,
    graph_nearest_neighbor,
    nearest_neighbor,
    vertex_neighbors,
)
from unispec_torch.dense.precise import precise_map
from unispec_torch.dense.reversed_regions import (
    Relandmarking,
    face_orientation,
    landmark_distortion,
    relandmark_reversed,
    sample_orientation,
)
from unispec_torch.dense.transfer import spectral_transfer
from unispec_torch.dense.zoomout import pointwise_functional_map, zoomout
from unispec_torch.metrics.dense import dense_geodesic_errors

__all__ = [
    "MAX_BLOCK",
    "DenseMap",
    "DenseCorrespondence",
    "normalize_eigenbasis",
    "nearest_neighbor",
    "vertex_neighbors",
    "graph_nearest_neighbor",
    "cell_nearest_neighbor",
    "landmark_functional_map",
    "landmark_heat_kernels",
    "pointwise_functional_map",
    "zoomout",
    "precise_map",
    "dense_correspondence",
    "dense_from_match",
    "dense_match",
    "DenseMatch",
    "Relandmarking",
    "face_orientation",
    "sample_orientation",
    "relandmark_reversed",
    "landmark_distortion",
    "coarse_from_match",
    "dense_map_doubts",
    "coarse_disagreement",
    "soft_to_landmarks",
    "spectral_transfer",
    "descriptor_disagreement",
    "pair_bases",
    "dense_geodesic_errors",
]
