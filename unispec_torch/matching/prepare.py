"""Stage 1 of the pipeline: everything the matcher computes on one mesh.

:func:`prepare_shape` runs, per shape and independently of the other one (per-stage wall
times in ``PreparedShape.timings``):

1. ``load``: :func:`~unispec_torch.mesh.load_mesh` (validation, winding repair per component;
   the repair is in ``PreparedShape.mesh.report``);
2. ``operators``: Laplacian and ``num_eigenpairs`` eigenpairs
   (:func:`~unispec_torch.mesh.compute_operators`);
3. ``sampling``: ``num_samples`` geodesic farthest-point samples started at an extremity, with
   their distance fields ``[n, N]`` (heat method; one prefactored solver per mesh);
4. ``signatures``: scaled log-HKS at the samples (on the unit-area spectrum; the learned
   features with ``features="learned"``) and the orientation frames
   (:func:`~unispec_torch.matching.orientation.distance_gradients`);
5. with ``prepare_dense`` only: ``dense features`` (the learned per-vertex features of the
   dense step, ``dense_descriptors="learned"``) and ``dense operators`` (its eigenbasis).

Nothing relies on vertex order or names: the samples are computed on each mesh alone, so
:func:`prepare_shapes` can prepare several meshes in forked processes at once.
"""

from __future__ import annotations

import multiprocessing
import warnings

import numpy as np
import torch

from unispec_torch._forked import fork_is_safe
from unispec_torch.errors import UnispecError
from unispec_torch.matching._timing import stopwatch
from unispec_torch.matching.config import MatcherConfig
from unispec_torch.matching.orientation import distance_gradients
from unispec_torch.matching.stages import PreparedShape


def _as_mesh(source):
    from unispec_torch.mesh import TriMesh, load_mesh

    if isinstance(source, TriMesh):
        return source
    return load_mesh(source)


def prepare_shape(source, config: MatcherConfig) -> PreparedShape:
    """Load one mesh and compute everything that does not depend on the other shape.

    Args:
        source: a path, a ``trimesh.Trimesh``, a :class:`~unispec_torch.mesh.TriMesh` or a
            ``(vertices [N, 3], faces [F, 3])`` pair of arrays or tensors.
        config: the :class:`~unispec_torch.matching.MatcherConfig` (sampling, eigenpairs,
            HKS times, seed).

    Returns:
        :class:`~unispec_torch.matching.stages.PreparedShape`.

    Raises:
        MeshFileError, MeshError: bad mesh. SamplingError: fewer vertices than samples.
        UnispecError: all samples coincide (degenerate mesh).
    """
    from unispec_torch.functional.signatures import heat_kernel_signature
    from unispec_torch.mesh import (
        GeodesicSolver,
        compute_operators,
        farthest_point_sampling,
        importance_sampling,
    )

    cfg = config
    timings = {}
    with stopwatch(timings, "load"):
        mesh = _as_mesh(source)
    if mesh.num_vertices < cfg.num_samples:
        from unispec_torch.errors import SamplingError

        raise SamplingError(
            f"mesh {mesh.name or ''} has {mesh.num_vertices} vertices, fewer than "
            f"num_samples={cfg.num_samples}"
        )
    with stopwatch(timings, "operators"):
        operators = compute_operators(mesh, k=min(cfg.num_eigenpairs, mesh.num_vertices - 1))
    with stopwatch(timings, "sampling"):
        batched = cfg.geodesics == "batched"
        solver = GeodesicSolver(mesh, backend="scipy" if batched else "auto")
        sampler = farthest_point_sampling if cfg.sampling == "fps" else importance_sampling
        kwargs = {"solver": solver}
        if cfg.sampling == "fps":
            kwargs["start"] = "extremity"
            kwargs["selection"] = "graph" if batched else "solver"
        else:
            kwargs["seed"] = cfg.seed
        samples, sample_distances = sampler(mesh, cfg.num_samples, **kwargs)
        if not np.all(np.isfinite(sample_distances)):
            # several components: distances across them are inf; keep them finite but large
            finite_max = np.max(sample_distances[np.isfinite(sample_distances)])
            sample_distances = np.where(
                np.isfinite(sample_distances), sample_distances, 2.0 * finite_max
            )
        pairwise = sample_distances[:, samples]
        pairwise = 0.5 * (pairwise + pairwise.T)
        np.fill_diagonal(pairwise, 0.0)
        d_max = float(pairwise.max())
        if not d_max > 0:
            raise UnispecError("all samples coincide: the mesh is degenerate")
        nn = np.where(np.eye(len(samples), dtype=bool), np.inf, pairwise).min(1)
        spacing = float(np.median(nn)) / d_max
    with stopwatch(timings, "signatures"):
        vertex_features = None
        if cfg.features == "learned":
            vertex_features = _learned_features(mesh, cfg)
            hks = vertex_features[samples].astype(np.float64)
        else:
            # unit-area spectrum so that diffusion times mean the same on every shape
            area = float(mesh.area)
            evals = torch.as_tensor(operators.evals * area)[None]
            evecs = torch.as_tensor(operators.evecs[samples] * np.sqrt(area))[None]
            hks = heat_kernel_signature(
                evals, evecs, num_times=cfg.hks_num_times, scaled=True, log=True
            )[0].numpy()
        frames = distance_gradients(mesh.vertices, mesh.faces, samples, sample_distances)
    dense_operators = None
    if cfg.prepare_dense and cfg.dense_eigenpairs is not None:
        from unispec_torch.dense.from_match import _operators_of_size  # the dense step's rule

        with stopwatch(timings, "dense operators"):
            basis = _operators_of_size(operators, None, mesh, cfg.dense_eigenpairs)
        dense_operators = None if basis is operators else basis
    if (vertex_features is None and cfg.prepare_dense and cfg.dense_descriptors == "learned"
            and cfg.dense_descriptor_weight is not None):
        with stopwatch(timings, "dense features"):  # for the dense step's searches only
            vertex_features = _learned_features(mesh, cfg, dense_operators or operators)
    return PreparedShape(
        mesh=mesh,
        operators=operators,
        samples=np.asarray(samples, dtype=np.int64),
        sample_distances=sample_distances,
        pairwise=pairwise,
        d_max=d_max,
        spacing=spacing,
        hks=hks,
        frames=frames,
        timings=timings,
        dense_operators=dense_operators,
        vertex_features=vertex_features,
        features_weights=cfg.weights if vertex_features is not None else None,
    )


_MODELS: dict = {}


def _learned_features(mesh, cfg, operators=None) -> np.ndarray:
    """float32 ``[N, C]``: the learned per-vertex features (``cfg.weights``, default the
    shipped FAUST_r DiffusionNet, :mod:`unispec_torch.learning`); their rows at the samples
    replace the HKS. The network takes the first ``num_eigenpairs`` of ``operators`` when they
    hold that many (the dense step's basis: 0.26 s per 5K mesh saved), else it computes its
    own; models are loaded once per process and path."""
    from unispec_torch.learning import learned_features, load_model

    key = (cfg.weights, str(cfg.device))
    if key not in _MODELS:
        _MODELS[key] = load_model(cfg.weights, device=cfg.device)
    model = _MODELS[key]
    if operators is not None and len(operators.evals) < model.config["num_eigenpairs"]:
        operators = None
    return learned_features(model, mesh, operators=operators,
                            device=cfg.device).float().cpu().numpy()


def prepare_shapes(sources, config: MatcherConfig, *, workers: int = 1) -> list[PreparedShape]:
    """:func:`prepare_shape` of every source, ``workers`` meshes at a time.

    With ``workers > 1`` (the ``fork`` start method, Linux, and ``config.device="cpu"``) each
    mesh is prepared in a forked process with one torch and one BLAS thread; the results come
    back pickled and the warnings a child raised (repairs, mesh quality) are raised again
    here, in order. Errors are raised as in the serial path. Otherwise, or for a single
    source, the meshes are prepared here one after another.

    Returns:
        list of :class:`~unispec_torch.matching.stages.PreparedShape`, in the order given.
    """
    sources = list(sources)
    serial = workers <= 1 or len(sources) < 2 or str(config.device) != "cpu"
    # a forked child cannot use its parent's CUDA context; where forking is not safe (macOS,
    # Windows, a daemonic worker) the children would re-import everything, which costs more
    # than it saves
    if serial or not fork_is_safe():
        return [prepare_shape(source, config) for source in sources]
    context = multiprocessing.get_context("fork")
    with context.Pool(min(int(workers), len(sources)), initializer=_one_thread) as pool:
        outcomes = pool.starmap(_prepare_recording, [(source, config) for source in sources])
    shapes = []
    for shape, caught, error in outcomes:
        for category, message in caught:
            warnings.warn(message, category, stacklevel=3)
        if error is not None:
            raise error
        shapes.append(shape)
    return shapes


def _one_thread() -> None:
    from unispec_torch._threads import single_blas_thread

    torch.set_num_threads(1)
    single_blas_thread().__enter__()  # for the life of the worker


def _prepare_recording(source, config):
    """``(shape or None, [(category, message)], error or None)`` of one mesh, in a worker."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            shape, error = prepare_shape(source, config), None
        except UnispecError as exc:
            shape, error = None, exc
    return shape, [(w.category, str(w.message)) for w in caught], error
