"""Validation of plain (non-tensor) arguments: option names and counts.

Tensor arguments are checked by :mod:`unispec_torch.functional._validation`. Both raise the
library's own errors, naming the argument, what it must be and what it was.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from unispec_torch.errors import ConfigError


def _alternatives(choices: Sequence) -> str:
    names = [repr(c) for c in choices]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]


def check_choice(value, name: str, choices: Sequence) -> None:
    """Raise :class:`ConfigError` unless ``value`` is one of ``choices``.

    Example:
        >>> check_choice("cotan", "method", ("robust", "cotan"))
        >>> check_choice("fem", "method", ("robust", "cotan"))
        Traceback (most recent call last):
        ...
        unispec_torch.errors.ConfigError: method must be 'robust' or 'cotan', got 'fem'
    """
    try:  # of the option's type too: 1 is not True, an array is not an option name
        if any(isinstance(value, type(c)) and value == c for c in choices):
            return
    except (TypeError, ValueError):
        pass
    raise ConfigError(f"{name} must be {_alternatives(choices)}, got {value!r}")


def check_positive_int(value, name: str) -> int:
    """``value`` as an ``int`` if it is an integer >= 1 (``bool`` is not); else ConfigError.

    Example:
        >>> check_positive_int(np.int64(3), "k")
        3
    """
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 1:
        return int(value)
    raise ConfigError(f"{name} must be a positive integer, got {value!r}")
