"""Ground truth: distances from the true images, ``.vts`` / ``.sym`` files, ``evaluate``."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from unispec_torch.errors import MeshError, MeshFileError, TensorError
from unispec_torch.metrics.summary import summarize


def ground_truth_distances(solver, source_samples, ground_truth, symmetry=None):
    """Target geodesics from the true image (and its mirror) of each source sample.

    Args:
        solver: anything with ``distances(sources) -> float64 [len(sources), N_t]`` on the
            target (``GeodesicSolver``).
        source_samples: int ``[n]`` source vertex indices.
        ground_truth: int64 ``[N_s]`` target vertex of every source vertex
            (:func:`load_ground_truth`).
        symmetry: optional int64 ``[N_t]`` mirror vertex of every target vertex
            (:func:`load_symmetry_map`).

    Returns:
        ``(dist_from_gt [n, N_t], dist_from_sym_gt [n, N_t] or None)``, float64 numpy.
    """
    samples = np.asarray(source_samples, dtype=np.int64).reshape(-1)
    gt = np.asarray(ground_truth, dtype=np.int64).reshape(-1)
    if samples.size and (samples.min() < 0 or samples.max() >= len(gt)):
        raise TensorError(f"source_samples must index the {len(gt)} source vertices")
    true_vertices = gt[samples]
    dist = np.asarray(solver.distances(true_vertices), dtype=np.float64)
    if symmetry is None:
        return dist, None
    sym = np.asarray(symmetry, dtype=np.int64).reshape(-1)
    if len(sym) != dist.shape[1]:
        raise MeshError(f"symmetry map has {len(sym)} entries, the target {dist.shape[1]} vertices")
    return dist, np.asarray(solver.distances(sym[true_vertices]), dtype=np.float64)


def evaluate(
    target,
    source_samples,
    predicted,
    *,
    ground_truth="identity",
    n_source: int | None = None,
    symmetry=None,
    target_samples=None,
    solver=None,
    diameter: float | None = None,
    thresholds=None,
) -> dict[str, float]:
    """One-call evaluation of a sparse map against ground truth: :func:`summarize` from meshes.

    Args:
        target: the target ``TriMesh``.
        source_samples: int ``[n]`` source vertex indices.
        predicted: int ``[n]`` matched target vertex per sample, ``-1`` = unmatched.
        ground_truth: ``"identity"``, a map file, or int ``[N_s]`` (see :func:`load_ground_truth`).
        n_source: source vertex count (needed unless the ground truth is an array).
        symmetry: optional int64 ``[N_t]`` mirror map of the target (or a ``.sym`` path), for
            the flip rate and the flips-allowed figures.
        target_samples: optional int ``[m]`` for the sampling floor.
        solver: a prebuilt target geodesic solver (default: ``GeodesicSolver(target)``, heat).
        diameter: the target's diameter (default: :func:`geodesic_diameter` of the solver).

    Returns:
        the :func:`summarize` dict, plus ``time_eval_s``.

    Example:
        >>> from unispec_torch.mesh.synthetic import synthetic_pair
        >>> import numpy as np
        >>> source, target = synthetic_pair(0, resolution=1)
        >>> samples = np.arange(0, source.num_vertices, 50)
        >>> out = evaluate(target, samples, samples, n_source=source.num_vertices)
        >>> out["D_avg"], out["matched_fraction"]
        (0.0, 1.0)
    """
    import math

    from unispec_torch.mesh.geodesics import GeodesicSolver, geodesic_diameter

    start = time.perf_counter()
    if isinstance(ground_truth, (str, Path)):
        if n_source is None:
            raise MeshError("n_source is required when the ground truth is 'identity' or a file")
        gt = load_ground_truth(ground_truth, n_source, target.num_vertices)
    else:
        gt = load_ground_truth(
            np.asarray(ground_truth),
            len(np.asarray(ground_truth)) if n_source is None else n_source,
            target.num_vertices,
        )
    if isinstance(symmetry, (str, Path)):
        symmetry = load_symmetry_map(symmetry, target.num_vertices)
    solver = GeodesicSolver(target) if solver is None else solver
    dist, dist_sym = ground_truth_distances(solver, source_samples, gt, symmetry=symmetry)
    if diameter is None:
        diameter = geodesic_diameter(solver)
    out = summarize(
        dist,
        np.asarray(predicted),
        diameter=float(diameter),
        sqrt_area=math.sqrt(float(target.area)),
        target_samples=target_samples,
        dist_from_sym_gt=dist_sym,
        thresholds=thresholds,
    )
    out["time_eval_s"] = time.perf_counter() - start
    return out


def read_index_file(path, *, base: int = 0) -> np.ndarray:
    """Read one integer per line (``.vts``, ``.sym``, ``.map``; or a ``.npy`` array) and
    subtract ``base``: the one reader of index files for the metrics and the datasets.

    Returns:
        int64 ``[L]``; a negative value after subtracting ``base`` means "none".

    Raises:
        MeshFileError: missing, unreadable or empty file, or values that are not integers.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshFileError(f"index file {path} does not exist")
    try:
        if path.suffix == ".npy":
            values = np.load(path, allow_pickle=False)
        else:
            values = np.loadtxt(path, dtype=np.float64, ndmin=1)
    except (OSError, ValueError) as exc:
        raise MeshFileError(f"cannot read index file {path}: {exc}") from exc
    values = np.asarray(values).reshape(-1)
    if values.size == 0:
        raise MeshFileError(f"index file {path} is empty")
    if not np.isfinite(values).all() or (values != np.round(values)).any():
        raise MeshFileError(f"index file {path} must hold integers, one per line")
    return values.astype(np.int64) - int(base)


def load_symmetry_map(path, num_vertices: int | None = None) -> np.ndarray:
    """Read a left/right symmetry file (TOSCA ``.sym``: one **1-based** index per line).

    Args:
        path: text file, line ``i`` = 1-based index of vertex ``i``'s mirror image.
        num_vertices: the mesh's vertex count, checked against the file when given.

    Returns:
        int64 ``[N]``, 0-based mirror vertex of every vertex (not necessarily an involution:
        TOSCA's michael.sym is not).

    Raises:
        MeshFileError: missing/unreadable/non-integer file.
        MeshError: wrong length, or an index outside ``1..N`` (a 0 means a 0-based file).
    """
    values = read_index_file(path)
    n = len(values) if num_vertices is None else int(num_vertices)
    if len(values) != n:
        raise MeshError(f"symmetry map {path} has {len(values)} entries, the mesh {n} vertices")
    if values.min() < 1 or values.max() > n:
        hint = " (it looks 0-based; .sym files are 1-based)" if values.min() == 0 else ""
        raise MeshError(
            f"symmetry map {path} has indices outside 1..{n}: min {values.min()}, "
            f"max {values.max()}{hint}"
        )
    return values - 1


def load_ground_truth(source, n_source: int, n_target: int, *, one_based: bool | None = None):
    """Ground-truth target vertex of every source vertex.

    Args:
        source: ``"identity"`` (shared vertex order, needs ``n_source == n_target``), a path to
            a text file (one target index per source vertex, per line) or ``.npy`` file, or an
            integer array.
        n_source, n_target: vertex counts of the two meshes.
        one_based: index base of a file; ``None`` infers it (a ``0`` means 0-based, an index
            equal to ``n_target`` means 1-based) and refuses to guess when neither occurs.

    Returns:
        int64 ``[n_source]`` 0-based target vertex indices.

    Raises:
        MeshFileError: missing/unreadable file, or an undecidable base.
        MeshError: length or range mismatch with the meshes.
    """
    if isinstance(source, str) and source == "identity":
        if n_source != n_target:
            raise MeshError(
                f"identity ground truth needs equal vertex counts, got {n_source} and {n_target}"
            )
        return np.arange(n_source, dtype=np.int64)
    if isinstance(source, (str, Path)):
        values = read_index_file(source)
        if one_based is None:
            if values.min() == 0:
                one_based = False
            elif values.max() == n_target:
                one_based = True
            else:
                raise MeshFileError(
                    f"cannot tell whether {source} is 0- or 1-based (no 0 and no {n_target}); "
                    "pass one_based=True or False"
                )
        what = str(source)
    else:
        values = np.asarray(source)
        if values.dtype.kind not in "iu":
            raise MeshError(f"ground truth array must be integer, got {values.dtype}")
        values = values.astype(np.int64).reshape(-1)
        what = "ground truth array"
    if one_based:
        values = values - 1
    if len(values) != n_source:
        raise MeshError(f"{what} has {len(values)} entries, the source {n_source} vertices")
    if values.min() < 0 or values.max() >= n_target:
        raise MeshError(
            f"{what} has target indices outside 0..{n_target - 1} "
            f"(min {values.min()}, max {values.max()}, after base conversion)"
        )
    return values
