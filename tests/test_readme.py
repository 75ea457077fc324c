"""The README's self-contained Python examples run as written (those that need no mesh file)."""

from __future__ import annotations

import re

import pytest

from tests.conftest import REPO_ROOT

BLOCKS = re.findall(r"```python\n(.*?)```", (REPO_ROOT / "README.md").read_text(), re.S)
RUNNABLE = [block for block in BLOCKS if ".off" not in block]


def test_readme_has_runnable_examples():
    assert len(RUNNABLE) >= 2


@pytest.mark.parametrize("index", range(len(RUNNABLE)))
def test_readme_example_runs(index):
    namespace: dict = {}
    exec(compile(RUNNABLE[index], f"README.md[python block {index}]", "exec"), namespace)
    if "out" in namespace:  # the layer example: gradients must have reached the features
        assert namespace["feats"][0].grad is not None
        assert namespace["out"].soft.shape == (1, 100, 100)
