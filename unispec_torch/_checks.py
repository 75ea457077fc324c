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


def check_nonnegative_int(value, name: str) -> int:
    """``value`` as an ``int`` if it is an integer >= 0 (``bool`` is not); else ConfigError.

    Example:
        >>> check_nonnegative_int(0, "passes")
        0
    """
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 0:
        return int(value)
    raise ConfigError(f"{name} must be an integer >= 0, got {value!r}")


def _is_real(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


# annotation (as written, ``from __future__ import annotations``) -> (test, description)
_FIELD_TYPES = {
    "int": (
        lambda v: isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)),
        "an integer",
    ),
    "float": (_is_real, "a number"),
    "bool": (lambda v: isinstance(v, (bool, np.bool_)), "True or False"),
    "str": (lambda v: isinstance(v, str), "a string"),
}


def check_field_types(config) -> None:
    """Raise :class:`ConfigError` when a dataclass field does not hold its annotated type.

    Handles the annotations ``int``, ``float`` (any real number), ``bool``, ``str`` and
    ``X | None``; others are not checked, nor is a field named ``device`` (a
    ``torch.device`` is as good as its name there: :func:`check_device` validates it). Run
    it before any comparison: ``"60" < 3`` would raise a builtin ``TypeError`` instead.

    Example:
        >>> import dataclasses
        >>> @dataclasses.dataclass
        ... class C:
        ...     n: int = 1
        >>> check_field_types(C(n="60"))
        Traceback (most recent call last):
        ...
        unispec_torch.errors.ConfigError: n must be an integer, got '60' (str)
    """
    import dataclasses

    for f in dataclasses.fields(config):
        annotation = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        optional = annotation.endswith(" | None")
        base = annotation.removesuffix(" | None")
        if base not in _FIELD_TYPES or f.name == "device":
            continue
        value = getattr(config, f.name)
        test, description = _FIELD_TYPES[base]
        if (optional and value is None) or test(value):
            continue
        description += " or None" if optional else ""
        raise ConfigError(f"{f.name} must be {description}, got {value!r} ({type(value).__name__})")


def check_device(device) -> None:
    """Raise :class:`ConfigError` unless ``device`` names a torch device this build can use.

    Example:
        >>> check_device("cpu")
        >>> check_device("bogus")
        Traceback (most recent call last):
        ...
        unispec_torch.errors.ConfigError: device 'bogus' is not a torch device (try 'cpu' or 'cuda')
    """
    import torch

    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise ConfigError(
            f"device {device!r} is not a torch device (try 'cpu' or 'cuda')"
        ) from None
    if parsed.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(
                f"device {device!r}: this torch build or machine has no CUDA "
                "(torch.cuda.is_available() is False); use 'cpu'"
            )
        if parsed.index is not None and parsed.index >= torch.cuda.device_count():
            raise ConfigError(
                f"device {device!r}: only {torch.cuda.device_count()} CUDA device(s) present"
            )
    elif parsed.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"device {device!r}: MPS is not available here; use 'cpu'")
