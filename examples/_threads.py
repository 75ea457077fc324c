"""Thread counts for the example scripts; import it before numpy and torch.

OpenMP and the BLAS libraries read these variables once, when numpy / torch load them, so a
script sets them first. On the shared 2-core machine oversubscription (torch + OpenBLAS +
other processes) slowed stages 3-20x, hence one thread unless a script asks for more.
"""

from __future__ import annotations

import os

THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def thread_environment(count: int, environ=None) -> dict:
    """A copy of ``environ`` (default ``os.environ``) with every thread variable = ``count``."""
    env = dict(os.environ if environ is None else environ)
    env.update({name: str(count) for name in THREAD_VARIABLES})
    return env


def set_thread_variables(count: int | None = None) -> None:
    """Set the thread variables: to ``count`` if given, else to 1 where the caller's shell
    has not set them."""
    for name in THREAD_VARIABLES:
        if count is None:
            os.environ.setdefault(name, "1")
        else:
            os.environ[name] = str(count)
