"""Speculative calls in a forked process (unispec_torch._forked)."""

from __future__ import annotations

import multiprocessing
import os
import threading
import time

import numpy as np
import pytest
import torch

import unispec_torch._forked as forked
from unispec_torch._forked import ForkedCall, fork_is_safe

pytestmark = pytest.mark.skipif(not fork_is_safe(), reason="needs a Linux fork")


def _child_pid_and_sum(values, *, offset=0):
    return os.getpid(), float(np.sum(values)) + offset


def _fails():
    raise ValueError("bad input in the child")


def _dies_in_a_child(parent):
    if os.getpid() != parent:
        os._exit(3)  # killed without a word, as by the OOM killer
    return "ran here"


def _a_lock_in_a_child(parent):
    if os.getpid() != parent:
        return threading.Lock()  # does not pickle
    return "ran here"


def _tensor_and_work():
    total = 0.0
    for _ in range(200):
        total += float(np.linalg.norm(np.random.default_rng(0).standard_normal(20000)))
    return torch.arange(5.0), total


def test_the_call_runs_in_a_child_and_returns_its_value():
    with ForkedCall(_child_pid_and_sum, np.arange(4), offset=1) as call:
        pid, value = call.result()
        assert call.result() == (pid, value)  # asked again: the same value, not a rerun
    assert value == 7.0 and pid != os.getpid()
    assert call.forked and call.ran_in_child and call.seconds >= 0


def test_tensors_come_back_by_value_and_the_childs_cpu_time_is_reported():
    call = ForkedCall(_tensor_and_work)
    tensor, _ = call.result()
    assert torch.equal(tensor, torch.arange(5.0)) and call.ran_in_child
    assert call.cpu_seconds > 0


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


def test_a_dead_child_or_an_unpicklable_result_runs_the_call_here():
    call = ForkedCall(_dies_in_a_child, os.getpid())
    assert call.result() == "ran here" and not call.ran_in_child
    assert ForkedCall(_a_lock_in_a_child, os.getpid()).result() == "ran here"


def test_without_a_safe_fork_or_when_the_fork_fails_the_call_runs_here(monkeypatch):
    monkeypatch.setattr(forked, "fork_is_safe", lambda: False)
    call = ForkedCall(_child_pid_and_sum, [1, 2])
    assert not call.forked and call.result() == (os.getpid(), 3.0)
    monkeypatch.undo()

    def refuse(self):
        raise OSError("Resource temporarily unavailable")

    monkeypatch.setattr(multiprocessing.get_context("fork").Process, "start", refuse)
    call = ForkedCall(_child_pid_and_sum, [1, 2])
    assert not call.forked and call.result() == (os.getpid(), 3.0)


def _inside_a_pool_worker(_):
    call = ForkedCall(_child_pid_and_sum, [4])
    return call.forked, call.result()[0] == os.getpid()


def test_a_daemonic_worker_does_not_fork():
    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.map(_inside_a_pool_worker, [0]) == [(False, True)]
