"""Formatting of reported quantities (summaries, command-line output)."""

from __future__ import annotations

import math


def format_quantity(value, spec: str = ".4f", missing: str = "n/a") -> str:
    """``format(value, spec)``, or ``missing`` for None and NaN (a quantity that was not or
    could not be measured is not a number to print).

    Example:
        >>> format_quantity(0.5, ".2f"), format_quantity(float("nan")), format_quantity(None)
        ('0.50', 'n/a', 'n/a')
    """
    if value is None:
        return missing
    try:
        if math.isnan(value):
            return missing
    except TypeError:
        return str(value)
    return format(value, spec)


def pair_label(result) -> str:
    """``"source -> target"`` from a match result's mesh names, or ``"this pair"``."""
    names = [getattr(mesh, "name", None) for mesh in (result.source_mesh, result.target_mesh)]
    return " -> ".join(map(str, names)) if all(names) else "this pair"
