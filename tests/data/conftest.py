"""One torch thread in these tests: on a shared 2-core machine two threads per process made
the layers 10-20x slower (OpenMP threads spinning while they wait for a core)."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
