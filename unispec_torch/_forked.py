"""Speculative work on an idle core: a function run in a forked process while the caller goes on.

The matcher knows only after stages 3-4 whether it needs the relaxed anchor search, but the
search depends on stage 2 alone. :class:`ForkedCall` starts it in a forked child (the
prepared shapes are shared copy-on-write, nothing is pickled on the way in) and the caller
either takes its result or cancels it. The child runs with one torch and one BLAS thread, as
the library's serial paths do, and it computes exactly what the call would compute here.
Without ``fork`` (macOS, Windows) or when the child dies, :meth:`ForkedCall.result` runs the
call in this process instead.

Example:
    >>> with ForkedCall(sum, [1, 2, 3]) as call:
    ...     call.result()
    6
"""

from __future__ import annotations

import logging
import multiprocessing
import time

__all__ = ["ForkedCall"]

logger = logging.getLogger(__name__)


def _child(connection, function, args, kwargs) -> None:
    import torch

    from unispec_torch._threads import single_blas_thread

    torch.set_num_threads(1)  # a forked OpenMP pool is not safe to use
    start = time.perf_counter()
    try:
        with single_blas_thread():
            outcome = (True, function(*args, **kwargs))
    except BaseException as exc:  # sent back and raised there, as a serial call would
        outcome = (False, exc)
    connection.send((*outcome, time.perf_counter() - start))
    connection.close()


class ForkedCall:
    """``function(*args, **kwargs)`` in a forked process, started at construction.

    Attributes:
        seconds: wall seconds the call took where it ran (set by :meth:`result`).
        forked: whether a child process was started.
    """

    def __init__(self, function, *args, **kwargs):
        self._call = (function, args, kwargs)
        self._process = self._connection = None
        self.seconds = None
        self.forked = "fork" in multiprocessing.get_all_start_methods()
        if not self.forked:
            return
        context = multiprocessing.get_context("fork")
        receive, send = context.Pipe(duplex=False)
        self._process = context.Process(target=_child, args=(send, *self._call), daemon=True)
        self._process.start()
        send.close()
        self._connection = receive

    def result(self):
        """The call's return value (its exception raised here); waits for the child."""
        if self._connection is not None:
            try:
                ok, value, self.seconds = self._connection.recv()
            except (EOFError, OSError):  # the child died (killed, out of memory)
                logger.warning("the forked call died; running it in this process")
            else:
                self.cancel()
                if not ok:
                    raise value
                return value
            self.cancel()
        function, args, kwargs = self._call
        start = time.perf_counter()
        value = function(*args, **kwargs)
        self.seconds = time.perf_counter() - start
        return value

    def cancel(self) -> None:
        """Stop the child (if still running) and release it."""
        if self._process is not None:
            if self._process.is_alive():
                self._process.kill()
            self._process.join()
            self._process = None
        if self._connection is not None:
            self._connection.close()
            self._connection = None

    def __enter__(self) -> ForkedCall:
        return self

    def __exit__(self, *exc) -> None:
        self.cancel()
