"""Speculative calls in a forked process (unispec_torch._forked)."""

from __future__ import annotations

import multiprocessing
import os
import time

import numpy as np
import pytest

from unispec_torch._forked import ForkedCall

pytestmark = pytest.mark.skipif(
    "fork" not in multiprocessing.get_all_start_methods(), reason="needs the fork start method"
)


def _child_pid_and_sum(values, *, offset=0):
    return os.getpid(), float(np.sum(values)) + offset


def _fails():
    raise ValueError("bad input in the child")


def _dies_in_a_child(parent):
    if os.getpid() != parent:
        os._exit(3)  # killed without a word, as by the OOM killer
    return "ran here"


def test_the_call_runs_in_a_child_and_returns_its_value():
    with ForkedCall(_child_pid_and_sum, np.arange(4), offset=1) as call:
        pid, value = call.result()
    assert value == 7.0 and pid != os.getpid()
    assert call.forked and call.seconds >= 0


def test_the_childs_exception_is_raised_here():
    call = ForkedCall(_fails)
    with pytest.raises(ValueError, match="bad input in the child"):
        call.result()


def test_cancel_stops_a_running_child():
    call = ForkedCall(time.sleep, 30)
    process = call._process
    start = time.perf_counter()
    call.cancel()
    assert time.perf_counter() - start < 5 and not process.is_alive()
    call.cancel()  # twice is harmless


def test_a_dead_child_or_no_fork_runs_the_call_here(monkeypatch):
    assert ForkedCall(_dies_in_a_child, os.getpid()).result() == "ran here"
    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    call = ForkedCall(_child_pid_and_sum, [1, 2])
    assert not call.forked and call.result() == (os.getpid(), 3.0)
