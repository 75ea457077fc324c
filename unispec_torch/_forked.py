"""Speculative work on an idle core: a function run in a forked process while the caller goes on.

The matcher knows only after stages 3-4 whether it needs the relaxed anchor search, but the
search depends on stage 2 alone. :class:`ForkedCall` starts it in a forked child (the
prepared shapes are shared copy-on-write, nothing is pickled on the way in) and the caller
either takes its result or cancels it. The child runs with one torch and one BLAS thread, as
the library's serial paths do, so it computes what the call computes here on one thread.
The result comes back pickled by value (torch tensors too). Where forking is not safe (not
Linux, or inside a daemonic worker such as a ``multiprocessing.Pool`` process), when the
child cannot start, dies, or sends something that does not unpickle, :meth:`ForkedCall.result`
runs the call in this process instead.

Example:
    >>> with ForkedCall(sum, [1, 2, 3]) as call:
    ...     call.result()
    6
"""

from __future__ import annotations

import logging
import multiprocessing
import pickle
import sys
import time

__all__ = ["ForkedCall", "fork_is_safe"]

logger = logging.getLogger(__name__)

_UNSET = object()


def fork_is_safe() -> bool:
    """Whether this process may fork workers: Linux (macOS lists ``fork`` but its system
    libraries are not fork-safe) and not a daemonic ``multiprocessing`` worker itself."""
    return (
        sys.platform.startswith("linux")
        and "fork" in multiprocessing.get_all_start_methods()
        and not multiprocessing.current_process().daemon
    )


def _child(connection, function, args, kwargs) -> None:
    import torch

    from unispec_torch._threads import single_blas_thread

    torch.set_num_threads(1)  # a forked OpenMP pool is not safe to use
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        with single_blas_thread():
            outcome = (True, function(*args, **kwargs))
    except BaseException as exc:  # sent back and raised there, as a serial call would
        outcome = (False, exc)
    seconds = (time.perf_counter() - wall, time.process_time() - cpu)
    try:
        payload = pickle.dumps((*outcome, *seconds))
    except Exception as exc:  # noqa: BLE001  (an unpicklable result: the caller reruns it)
        payload = pickle.dumps((None, repr(exc), *seconds))
    connection.send_bytes(payload)
    connection.close()


class ForkedCall:
    """``function(*args, **kwargs)`` in a forked process, started at construction.

    Attributes:
        forked: whether a child process was started.
        seconds, cpu_seconds: wall and CPU seconds of the call where it ran (set by
            :meth:`result`; the child's own CPU time when it ran there).
        ran_in_child: whether the result came from the child (set by :meth:`result`).
    """

    def __init__(self, function, *args, **kwargs):
        self._call = (function, args, kwargs)
        self._process = self._connection = None
        self._value = _UNSET
        self.seconds = self.cpu_seconds = None
        self.forked = self.ran_in_child = False
        if not fork_is_safe():
            return
        try:
            context = multiprocessing.get_context("fork")
            receive, send = context.Pipe(duplex=False)
            self._process = context.Process(target=_child, args=(send, *self._call),
                                            daemon=True)
            self._process.start()
        except Exception as exc:  # noqa: BLE001  (no fork: EAGAIN, ENOMEM, ...)
            logger.info("could not fork (%s); the call will run in this process", exc)
            self._process = None
            return
        send.close()
        self._connection = receive
        self.forked = True

    def _receive(self):
        """``(ok, value, wall, cpu)`` from the child, or None when nothing usable came."""
        try:
            while not self._connection.poll(0.2):
                if not self._process.is_alive() and not self._connection.poll(0):
                    return None  # died without a word (killed, out of memory)
            return pickle.loads(self._connection.recv_bytes())
        except Exception as exc:  # noqa: BLE001  (EOF, a result that does not unpickle)
            logger.warning("the forked call sent nothing usable (%s)", exc)
            return None

    def result(self):
        """The call's return value (its exception raised here); waits for the child.

        A second call returns the same value.
        """
        if self._value is not _UNSET:
            return self._value
        if self._connection is not None:
            outcome = self._receive()
            self.cancel()
            if outcome is not None and outcome[0] is not None:
                ok, value, self.seconds, self.cpu_seconds = outcome
                self.ran_in_child = True
                if not ok:
                    raise value
                self._value = value
                return value
            logger.warning("the forked call failed; running it in this process")
        function, args, kwargs = self._call
        wall, cpu = time.perf_counter(), time.process_time()
        self._value = function(*args, **kwargs)
        self.seconds, self.cpu_seconds = time.perf_counter() - wall, time.process_time() - cpu
        return self._value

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

    def __del__(self) -> None:
        self.cancel()
