from __future__ import annotations

import numpy as np
import pytest

from unispec_torch._checks import check_choice, check_positive_int
from unispec_torch.errors import ConfigError
from unispec_torch.transforms import SamplePoints


def test_check_choice_names_the_alternatives():
    check_choice("b", "mode", ("a", "b"))
    check_choice(np.str_("b"), "mode", ("a", "b"))  # a str subclass, e.g. read from an npz
    with pytest.raises(ConfigError, match=r"^mode must be 'a', 'b' or 'c', got 'd'$"):
        check_choice("d", "mode", ("a", "b", "c"))
    with pytest.raises(ConfigError, match="got 1"):
        check_choice(1, "flag", (True, False))
    with pytest.raises(ConfigError, match="must be 'a'"):
        check_choice(np.array(["a", "a"]), "mode", ("a",))


def test_check_positive_int():
    assert check_positive_int(np.int32(4), "k") == 4 and check_positive_int(1, "k") == 1
    for bad in (0, -3, 2.0, True, "5", None):
        with pytest.raises(ConfigError, match="k must be a positive integer"):
            check_positive_int(bad, "k")


def test_transforms_use_the_checks():
    with pytest.raises(ConfigError, match="num_samples must be a positive integer, got 0"):
        SamplePoints(0)
    with pytest.raises(ConfigError, match="method must be 'fps' or 'importance', got 'grid'"):
        SamplePoints(5, method="grid")
