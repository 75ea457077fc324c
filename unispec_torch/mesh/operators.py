"""Laplace–Beltrami operators and their eigenpairs.

Discretisation (``L`` positive semi-definite, ``M`` diagonal lumped mass):

* ``method="robust"`` (default): the intrinsic-Delaunay cotangent Laplacian of
  ``robust_laplacian`` (Sharp & Crane 2020, tufted cover). It is valid on non-manifold edges,
  near-degenerate triangles and noisy scans and has non-negative edge weights.
* ``method="cotan"``: the classic cotangent stiffness
  ``L_ij = -1/2 (cot a_ij + cot b_ij)``, ``L_ii = -sum_j L_ij`` with barycentric mass
  ``M_ii = sum_{f ∋ i} area(f) / 3``. Cotangents are computed as ``dot / max(|cross|, eps)``
  and clamped to ``±COT_CLAMP`` so degenerate triangles stay finite.

The generalised problem ``L φ = λ M φ`` is solved by shift-invert Lanczos (ARPACK through
``scipy.sparse.linalg.eigsh``) around a slightly negative shift with a symmetric-mode SuperLU
factorisation (minimum-degree ordering of ``L + Lᵀ``), in float32 with a float64
Rayleigh–Ritz step and residual test (falling back to float64 throughout when the test fails,
or always with ``precision="double"``), then the eigenvectors are M-orthonormalised
(``Φᵀ M Φ = I`` to round-off). Every connected component contributes one
zero eigenvalue, whose eigenvectors are replaced by the exact normalised component indicators.

Example:
    >>> import trimesh
    >>> from unispec_torch.mesh import load_mesh, compute_operators
    >>> sphere = load_mesh(trimesh.creation.icosphere(subdivisions=3))
    >>> ops = compute_operators(sphere, k=4)
    >>> ops.evals.shape, ops.evecs.shape, bool(abs(ops.evals[0]) < 1e-8)
    ((4,), (642, 4), True)
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from unispec_torch._checks import check_choice, check_positive_int
from unispec_torch._threads import single_blas_thread
from unispec_torch.errors import ConfigError, SolverError
from unispec_torch.mesh.io import TriMesh, connected_components, largest_component

__all__ = [
    "COT_CLAMP",
    "cotangent_laplacian",
    "laplacian",
    "laplacian_eigenpairs",
    "MeshOperators",
    "compute_operators",
    "factorize_symmetric",
]

logger = logging.getLogger(__name__)

#: Largest |cot| allowed (an angle of about 1e-5 rad); keeps slivers finite.
COT_CLAMP = 1e5
#: Meshes up to this many vertices may fall back to a dense eigensolver.
DENSE_FALLBACK_MAX_VERTICES = 3000


def _face_cotangents(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """float64 ``[F, 3]``: cotangent of the angle at each corner, clamped."""
    v = vertices[faces]
    cot = np.empty((len(faces), 3))
    scale = np.einsum("ij,ij->i", v[:, 1] - v[:, 0], v[:, 1] - v[:, 0])
    eps = 1e-300 + 1e-30 * scale
    for corner in range(3):
        a = v[:, (corner + 1) % 3] - v[:, corner]
        b = v[:, (corner + 2) % 3] - v[:, corner]
        dot = np.einsum("ij,ij->i", a, b)
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        cot[:, corner] = dot / np.maximum(cross, eps)
    return np.clip(cot, -COT_CLAMP, COT_CLAMP)


def cotangent_laplacian(
    vertices: np.ndarray, faces: np.ndarray
) -> tuple[sp.csr_matrix, np.ndarray]:
    """Cotangent stiffness and barycentric lumped mass of a triangle mesh.

    Args:
        vertices: float64 ``[N, 3]``.
        faces: int64 ``[F, 3]``.

    Returns:
        ``(L, mass)``: ``L`` csr float64 ``[N, N]`` symmetric with zero row sums,
        ``mass`` float64 ``[N]`` (a third of the incident area; floored at a tiny positive
        value so ``M`` is invertible).
    """
    n = len(vertices)
    cot = _face_cotangents(vertices, faces)
    # the angle at corner c is opposite the edge (c+1, c+2)
    i = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    j = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
    w = 0.5 * np.concatenate([cot[:, 0], cot[:, 1], cot[:, 2]])
    off = sp.coo_matrix((-w, (i, j)), shape=(n, n))
    off = (off + off.T).tocsr()
    diag = -np.asarray(off.sum(axis=1)).ravel()
    stiffness = (off + sp.diags(diag)).tocsr()
    v = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    mass = np.bincount(faces.ravel(), weights=np.repeat(area / 3.0, 3), minlength=n)
    return stiffness, _floor_mass(mass)


def _floor_mass(mass: np.ndarray) -> np.ndarray:
    positive = mass[mass > 0]
    floor = 1e-12 * (positive.mean() if len(positive) else 1.0)
    return np.maximum(mass, floor)


def laplacian(mesh: TriMesh, *, method: str = "robust") -> tuple[sp.csr_matrix, np.ndarray]:
    """Stiffness matrix and lumped mass of ``mesh``.

    Args:
        mesh: :class:`TriMesh`.
        method: ``"robust"`` (intrinsic Delaunay, ``robust_laplacian``) or ``"cotan"``.

    Returns:
        ``(L, mass)``: ``L`` csr float64 ``[N, N]`` symmetric positive semi-definite,
        ``mass`` float64 ``[N]`` > 0.

    Raises:
        ConfigError: unknown method. SolverError: the result is not finite.
    """
    if method == "robust":
        import robust_laplacian

        stiffness, mass_matrix = robust_laplacian.mesh_laplacian(mesh.vertices, mesh.faces)
        stiffness = sp.csr_matrix(stiffness, dtype=np.float64)
        mass = _floor_mass(np.asarray(mass_matrix.diagonal(), dtype=np.float64))
    elif method == "cotan":
        stiffness, mass = cotangent_laplacian(mesh.vertices, mesh.faces)
    else:
        check_choice(method, "method", ("robust", "cotan"))
    if not (np.isfinite(stiffness.data).all() and np.isfinite(mass).all()):
        raise SolverError(f"the {method} Laplacian of {mesh!r} is not finite")
    return stiffness, mass


def factorize_symmetric(matrix: sp.spmatrix):
    """Sparse LU of a symmetric matrix (SuperLU, symmetric mode, minimum-degree ordering).

    Returns the ``scipy.sparse.linalg.SuperLU`` object (``.solve(b)`` takes ``[N]`` or
    ``[N, R]``). Raises ``RuntimeError`` when the matrix is singular (callers retry).
    """
    return sla.splu(
        sp.csc_matrix(matrix),
        permc_spec="MMD_AT_PLUS_A",
        diag_pivot_thresh=0.0,
        options={"SymmetricMode": True},
    )


def _m_orthonormalize(evecs: np.ndarray, mass: np.ndarray) -> np.ndarray:
    gram = evecs.T @ (mass[:, None] * evecs)
    try:
        chol = np.linalg.cholesky(gram)
    except np.linalg.LinAlgError:  # rank-deficient basis: fall back to column scaling
        return evecs / np.sqrt(np.maximum(np.diag(gram), 1e-300))[None, :]
    return scipy.linalg.solve_triangular(chol, evecs.T, lower=True).T


def _eigenvalues_below(stiffness, mass_matrix, value: float) -> int | None:
    """Number of eigenvalues of ``L φ = λ M φ`` below ``value`` (Sylvester's law of inertia:
    the negative pivots of ``L - value·M``); ``None`` when the factorisation pivoted off the
    diagonal (then the count is not available)."""
    try:
        lu = factorize_symmetric(stiffness - value * mass_matrix)
    except RuntimeError:
        return None
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    return int((lu.U.diagonal() < 0).sum())


def _sparse_eigsh(stiffness, mass, k, sigma, mass_regularization=0.0):
    with single_blas_thread():
        return _sparse_eigsh_unlimited(stiffness, mass, k, sigma, mass_regularization)


def _lanczos_start(n: int, dtype=np.float64) -> np.ndarray:
    return np.random.default_rng(0).standard_normal(n).astype(dtype)  # reproducible runs


def _missed_eigenvalue(stiffness, mass_matrix, k, top, margin) -> bool:
    """Whether Lanczos skipped an eigenvalue below ``top`` (inertia count; ``True`` when
    the count is not available, so callers take the safe path)."""
    below = _eigenvalues_below(stiffness, mass_matrix, top + margin)
    return below is None or below > k


def _sparse_eigsh_unlimited(stiffness, mass, k, sigma, mass_regularization):
    mass_used = mass * (1.0 + mass_regularization)
    mass_matrix = sp.diags(mass_used).tocsr()
    lu = factorize_symmetric(stiffness - sigma * mass_matrix)
    op_inv = sla.LinearOperator(stiffness.shape, matvec=lu.solve, dtype=np.float64)
    start = _lanczos_start(stiffness.shape[0])

    def solve(tol):
        return sla.eigsh(
            stiffness, k=k, M=mass_matrix, sigma=sigma, which="LM", OPinv=op_inv, v0=start,
            tol=tol,
        )

    # tol=1e-10 is 20% faster than machine precision but Lanczos can then miss a member of
    # a degenerate multiplet (seen on an icosphere); an inertia count detects that, and the
    # solve is redone at machine precision
    evals, evecs = solve(1e-10)
    top = float(np.max(evals))
    if _missed_eigenvalue(stiffness, mass_matrix, k, top, 1e-6 * abs(top - sigma)):
        evals, evecs = solve(0.0)
    return evals, evecs


#: Shift of the float32 Lanczos run, relative to Weyl's estimate ``4π / area`` of the first
#: non-zero eigenvalue: far enough from 0 that ``L - σM`` stays non-singular in float32, close
#: enough not to slow Lanczos. (Relative to ``max(L_ii / m_i)``, as in float64, it is not:
#: one sliver triangle makes that 1e7 times ``λ_k``.)
MIXED_PRECISION_SHIFT = 1e-3
#: Largest accepted gap between the float32 Ritz values and the float64 Rayleigh quotients of
#: the mixed-precision eigenvectors, relative to the largest wanted eigenvalue.
MIXED_PRECISION_AGREEMENT = 1e-4


def _mixed_precision_eigsh(stiffness, mass, k, scale):
    """float32 shift-invert Lanczos, then a float64 Rayleigh–Ritz step and two checks.

    ARPACK's cost here is memory-bound (re-orthogonalisation against up to ``2k + 1`` Lanczos
    vectors, and the triangular solves): float32 halves the traffic (michael1, 100 pairs:
    7.0 -> 4.2 CPU-s). The float64 Rayleigh–Ritz step rotates the float32 vectors into the
    best float64 basis of their span. The float64 residual ``‖Lφ - λMφ‖`` is no test here:
    float32 round-off puts noise of relative size 1e-7 on the highest frequencies, which the
    residual weights by ``λ_max`` (1e4-1e5 times ``λ_k`` on these meshes) although it changes
    neither the eigenvalues nor any smooth function of the vectors. The tests are instead that
    the float64 Rayleigh quotients agree with the float32 Ritz values (a corrupted float32
    operator moves them apart) and that an inertia count finds no skipped eigenvalue. Returns
    ``None`` when a test fails, so callers fall back to the float64 solver.
    """
    n = stiffness.shape[0]
    stiffness32 = (stiffness * (1.0 / scale)).astype(np.float32)
    mass32 = sp.diags(mass.astype(np.float32)).tocsr()
    sigma = -MIXED_PRECISION_SHIFT * 4.0 * np.pi / (float(mass.sum()) * scale)
    lu = factorize_symmetric(stiffness32 - np.float32(sigma) * mass32)

    def solve(x):
        return lu.solve(np.asarray(x, dtype=np.float32))

    op_inv = sla.LinearOperator((n, n), matvec=solve, dtype=np.float32)
    ritz32, x32 = sla.eigsh(
        stiffness32, k=k, M=mass32, sigma=sigma, which="LM", OPinv=op_inv,
        v0=_lanczos_start(n, np.float32), tol=1e-5,
    )
    x = x32.astype(np.float64)
    projected = x.T @ (stiffness @ x)
    gram = x.T @ (mass[:, None] * x)
    evals, rotation = scipy.linalg.eigh(
        0.5 * (projected + projected.T), 0.5 * (gram + gram.T)
    )
    top = float(np.max(evals))
    gap = float(np.max(np.abs(np.sort(ritz32.astype(np.float64) * scale) - evals)))
    if not (np.isfinite(gap) and gap <= MIXED_PRECISION_AGREEMENT * max(top, 1e-12 * scale)):
        logger.info("mixed-precision eigenpairs rejected: Ritz values moved by %.2e", gap)
        return None
    if _missed_eigenvalue(stiffness, sp.diags(mass).tocsr(), k, top, 1e-5 * top):
        logger.info("mixed-precision eigenpairs rejected: the inertia count found a gap")
        return None
    return evals, x @ rotation


def laplacian_eigenpairs(
    L: sp.spmatrix,
    mass: np.ndarray,
    k: int,
    *,
    component_labels: np.ndarray | None = None,
    precision: str = "mixed",
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` smallest eigenpairs of ``L φ = λ M φ`` with ``M = diag(mass)``.

    With ``precision="mixed"`` (default) Lanczos runs in float32 and a float64 Rayleigh–Ritz
    step follows; the pairs are accepted only if the float64 Rayleigh quotients agree with
    the float32 Ritz values to ``1e-4 λ_k`` and an inertia count shows no eigenvalue was
    skipped (on the shared meshes the eigenvalues then agree with the float64 solver to about
    ``1e-6 λ_k`` and the eigenvectors span the same subspaces to 1e-6). Otherwise, and with
    ``precision="double"``, the float64 path runs: shift-invert Lanczos around
    ``σ = -1e-9 · max(L_ii / m_i)`` (slightly negative, so
    ``L - σM`` is positive definite even with several zero eigenvalues). On a factorisation
    or convergence failure it retries with a 1000x larger shift, then with a regularised
    mass ``M (1 + 1e-10)`` and the larger shift, then (for ``N <= 3000``) a dense solver.

    Args:
        L: stiffness, symmetric PSD ``[N, N]``.
        mass: float64 ``[N]`` > 0.
        k: number of eigenpairs, ``1 <= k <= N``.
        component_labels: int ``[N]`` connected-component labels; when given, the
            eigenvectors of the zero eigenvalues are set to the exact normalised
            indicators of the components (one zero eigenvalue per component).
        precision: ``"mixed"`` or ``"double"`` (see above).

    Returns:
        ``(evals, evecs)``: float64 ``[k]`` ascending (the first ones ~0), float64 ``[N, k]``
        with ``evecs.T @ diag(mass) @ evecs = I``.

    Raises:
        ConfigError: bad ``k``. SolverError: every strategy failed.
    """
    n = L.shape[0]
    mass = np.asarray(mass, dtype=np.float64)
    if mass.shape != (n,) or not (mass > 0).all():
        raise ConfigError(f"mass must be positive with shape [{n}], got shape {mass.shape}")
    if not isinstance(k, (int, np.integer)) or k < 1 or k > n:
        raise ConfigError(f"k must be an integer in [1, {n}] (the vertex count), got {k!r}")
    check_choice(precision, "precision", ("mixed", "double"))
    L = sp.csr_matrix(L, dtype=np.float64)
    scale = float(np.max(L.diagonal() / mass))
    if not np.isfinite(scale) or scale <= 0:
        raise SolverError(f"the stiffness matrix has no positive diagonal (max L_ii/m_i={scale})")
    base_shift = -1e-9 * scale
    attempts = [
        ("shift-invert", base_shift, 0.0),
        ("larger shift", 1e3 * base_shift, 0.0),
        ("regularised mass", 1e3 * base_shift, 1e-10),
    ]
    errors = []
    evals = evecs = None
    if precision == "mixed" and k < n - 1:
        try:
            with single_blas_thread():
                mixed = _mixed_precision_eigsh(L, mass, k, scale)
            if mixed is not None:
                evals, evecs = mixed
        except (RuntimeError, sla.ArpackError, sla.ArpackNoConvergence) as exc:
            logger.info("mixed-precision eigensolver failed (%s); using float64", exc)
    if evals is None and k < n - 1:
        for label, sigma, reg in attempts:
            try:
                evals, evecs = _sparse_eigsh(L, mass, k, sigma, reg)
                if np.isfinite(evals).all() and np.isfinite(evecs).all():
                    break
                errors.append(f"{label}: non-finite result")
            except (RuntimeError, sla.ArpackError, sla.ArpackNoConvergence) as exc:
                errors.append(f"{label}: {exc}")
                logger.warning("eigensolver attempt %r failed: %s", label, exc)
            evals = evecs = None
    if evals is None and n <= DENSE_FALLBACK_MAX_VERTICES:
        try:
            evals, evecs = scipy.linalg.eigh(L.toarray(), np.diag(mass), subset_by_index=(0, k - 1))
        except (np.linalg.LinAlgError, ValueError) as exc:
            errors.append(f"dense: {exc}")
            evals = None
    if evals is None:
        raise SolverError(
            f"eigensolver failed for {k} eigenpairs of an {n}-vertex Laplacian: "
            + "; ".join(errors)
        )
    order = np.argsort(evals)
    evals, evecs = evals[order], evecs[:, order]
    if component_labels is not None:
        num_components = int(component_labels.max()) + 1
        if num_components <= k:
            indicator = np.zeros((n, num_components))
            indicator[np.arange(n), component_labels] = 1.0
            evecs[:, :num_components] = indicator / np.sqrt(indicator.T @ mass)[None, :]
            evals[:num_components] = 0.0
    evecs = _m_orthonormalize(evecs, mass)
    # deterministic signs: the largest-magnitude entry of each eigenvector is positive
    peak = evecs[np.abs(evecs).argmax(axis=0), np.arange(evecs.shape[1])]
    evecs = evecs * np.where(peak < 0, -1.0, 1.0)[None, :]
    evals = np.where(np.abs(evals) < 1e-12 * scale, 0.0, evals)
    return evals, evecs


@dataclass
class MeshOperators:
    """Operators of one mesh (or of its largest component), numpy float64.

    Attributes:
        stiffness: csr ``[N, N]`` PSD. mass: ``[N]`` > 0. evals: ``[k]`` ascending.
        evecs: ``[N, k]`` M-orthonormal. num_components: components of the mesh used.
        component_labels: int64 ``[N]``. vertex_indices: int64 ``[N]``: which vertices of the
        mesh given to :func:`compute_operators` these rows are (identity for ``"all"``).
        method: the Laplacian used.
    """

    stiffness: sp.csr_matrix
    mass: np.ndarray
    evals: np.ndarray
    evecs: np.ndarray
    num_components: int
    component_labels: np.ndarray
    vertex_indices: np.ndarray | None = None
    method: str = "robust"

    def __post_init__(self) -> None:
        if self.vertex_indices is None:
            self.vertex_indices = np.arange(len(self.mass), dtype=np.int64)

    @property
    def num_vertices(self) -> int:
        return len(self.mass)

    def to_torch(self, dtype=None, device=None) -> dict:
        """``{"evals": [k], "evecs": [N, k], "mass": [N]}`` as torch tensors."""
        import torch

        dtype = torch.float32 if dtype is None else dtype
        return {
            name: torch.as_tensor(getattr(self, name), dtype=dtype, device=device)
            for name in ("evals", "evecs", "mass")
        }


def compute_operators(
    mesh: TriMesh,
    *,
    k: int = 100,
    method: str = "robust",
    components: str = "all",
    precision: str = "mixed",
    cache=None,
) -> MeshOperators:
    """Laplacian, mass and ``k`` eigenpairs of ``mesh``.

    Args:
        mesh: :class:`TriMesh`.
        k: eigenpairs (clipped to the vertex count).
        method: ``"robust"`` or ``"cotan"`` (see :func:`laplacian`).
        components: ``"all"`` (every component, one zero eigenvalue each) or
            ``"largest"`` (operators of the largest component only; ``vertex_indices``
            says which mesh vertices the rows are).
        precision: eigensolver precision, ``"mixed"`` or ``"double"`` (see
            :func:`laplacian_eigenpairs`).
        cache: an :class:`~unispec_torch.mesh.cache.OperatorCache` or ``None``.

    Returns:
        :class:`MeshOperators`.
    """
    check_choice(components, "components", ("all", "largest"))
    check_positive_int(k, "k")
    if cache is not None:
        params = {"k": int(k), "method": method, "components": components}
        if precision != "mixed":  # keeps the keys of caches written before the option existed
            params["precision"] = precision
        return cache.get_or_compute(
            mesh,
            "operators",
            params,
            lambda: compute_operators(
                mesh, k=k, method=method, components=components, precision=precision
            ),
        )
    vertex_indices = np.arange(mesh.num_vertices, dtype=np.int64)
    if components == "largest":
        sub = largest_component(mesh)
        if sub is not mesh:
            position = np.full(int(mesh.vertex_map.max()) + 1, -1, dtype=np.int64)
            position[mesh.vertex_map] = np.arange(mesh.num_vertices)
            vertex_indices = position[sub.vertex_map]
            mesh = sub
    count, labels = connected_components(mesh)
    stiffness, mass = laplacian(mesh, method=method)
    k = min(int(k), mesh.num_vertices)
    evals, evecs = laplacian_eigenpairs(
        stiffness, mass, k, component_labels=labels, precision=precision
    )
    return MeshOperators(stiffness, mass, evals, evecs, count, labels, vertex_indices, method)
