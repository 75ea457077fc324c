"""One BLAS thread for the library's own numpy/scipy solves.

Every dense or sparse solve here is either small (matrices of a few hundred rows: their
mat-vecs and panel updates are too small to share) or memory-bound (ARPACK's
re-orthogonalisation on a mesh). On a busy 2-core machine, spinning OpenBLAS threads made them
16-50x slower (measured: 100 eigenpairs of a 5K-vertex mesh 0.5 -> 8 CPU-s; an 800-row
Lanczos 24 ms -> 1.3 s wall), so they run under :func:`single_blas_thread`. torch's own
thread count is the caller's business: :func:`torch_threads` sets it for a block when asked.
"""

from __future__ import annotations

import contextlib
import functools
import os

import torch


@functools.cache
def _blas_controller():
    # built once: limiting through it costs ~0.1 ms per call, against ~1.2 ms for a fresh
    # threadpool_limits, which re-scans the loaded libraries
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        return None
    return ThreadpoolController()


def single_blas_thread():
    """Context manager limiting BLAS to one thread (a no-op without ``threadpoolctl``).

    Example:
        >>> import numpy as np
        >>> with single_blas_thread():
        ...     _ = np.linalg.eigh(np.eye(3))
    """
    controller = _blas_controller()
    if controller is None:
        return contextlib.nullcontext()
    return controller.limit(limits=1, user_api="blas")


def usable_cores() -> int:
    """Cores this process may run on: its CPU affinity where the OS reports one (a
    ``taskset`` or cgroup limit), else ``os.cpu_count()``."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


@contextlib.contextmanager
def torch_threads(count: int | None):
    """torch intra-op threads = ``count`` inside the block (``None`` or 0: unchanged), restored
    after it.

    Example:
        >>> before = torch.get_num_threads()
        >>> with torch_threads(1):
        ...     torch.get_num_threads()
        1
        >>> torch.get_num_threads() == before
        True
    """
    saved = torch.get_num_threads()
    if count:
        torch.set_num_threads(int(count))
    try:
        yield
    finally:
        torch.set_num_threads(saved)
