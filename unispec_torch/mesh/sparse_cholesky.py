"""Sparse symmetric positive-definite factorisations that solve many right-hand sides at once.

The heat method (:mod:`~unispec_torch.mesh.geodesics`) solves two fixed systems per source;
batching the sources turns the triangular solves into supernodal matrix-matrix work. With the
``cholespy`` package installed (CHOLMOD, wheels for CPU and CUDA) that is what
:class:`SparseCholesky` does; without it, or when CHOLMOD rejects the matrix, it falls back to
SciPy's SuperLU in symmetric mode (:func:`~unispec_torch.mesh.operators.factorize_symmetric`),
which solves the columns one after another. Timings on this project's machine
(``docs/results.md``, "Speed"): 200 right-hand sides on michael (53K vertices) 0.91 s with
CHOLMOD against 3.3 s with SuperLU.

Example:
    >>> import numpy as np, scipy.sparse as sp
    >>> A = sp.diags([2.0, 3.0, 4.0]).tocsr()
    >>> SparseCholesky(A).solve(np.ones((3, 2))).round(3).tolist()
    [[0.5, 0.5], [0.333, 0.333], [0.25, 0.25]]
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from unispec_torch._checks import check_choice
from unispec_torch.mesh.operators import factorize_symmetric

__all__ = ["SparseCholesky", "cholmod_available"]

logger = logging.getLogger(__name__)


def cholmod_available() -> bool:
    """Whether the ``cholespy`` (CHOLMOD) backend can be imported."""
    try:
        import cholespy  # noqa: F401
    except ImportError:
        return False
    return True


class SparseCholesky:
    """Factorisation of a symmetric positive-definite sparse ``[N, N]`` matrix, reused.

    Args:
        matrix: scipy sparse, symmetric positive definite.
        backend: ``"auto"`` (CHOLMOD through ``cholespy`` when installed, else SuperLU),
            ``"cholmod"`` or ``"superlu"``.

    Attributes:
        backend: the backend in use (``"cholmod"`` or ``"superlu"``).
    """

    def __init__(self, matrix: sp.spmatrix, *, backend: str = "auto"):
        check_choice(backend, "backend", ("auto", "cholmod", "superlu"))
        self.num_rows = int(matrix.shape[0])
        self.backend = "superlu"
        self._solver = None
        if backend in ("auto", "cholmod") and cholmod_available():
            try:
                self._solver = _cholmod(matrix)
                self.backend = "cholmod"
            except Exception as exc:  # CHOLMOD rejects matrices that are not numerically PD
                if backend == "cholmod":
                    raise
                logger.info("CHOLMOD failed (%s); using SuperLU", exc)
        if self._solver is None:
            self._lu = factorize_symmetric(matrix)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """float64 ``[N]`` or ``[N, R]`` solution of ``A x = rhs`` (same shape as ``rhs``)."""
        rhs = np.asarray(rhs, dtype=np.float64)
        if self._solver is None:
            return self._lu.solve(rhs)
        import torch

        b = torch.from_numpy(np.ascontiguousarray(rhs))
        x = torch.empty_like(b)
        self._solver.solve(b, x)
        return x.numpy()


def _cholmod(matrix: sp.spmatrix):
    import torch
    from cholespy import CholeskySolverD, MatrixType

    coo = sp.coo_matrix(matrix)
    return CholeskySolverD(
        coo.shape[0],
        torch.from_numpy(coo.row.astype(np.int32)),
        torch.from_numpy(coo.col.astype(np.int32)),
        torch.from_numpy(coo.data.astype(np.float64)),
        MatrixType.COO,
    )
