"""Checks of what a user gives, at the boundary: a bad value gets one line (a `ValueError`) naming the field, the
allowed range and what was given."""

from __future__ import annotations

import math

import numpy as np


def is_real(value) -> bool:
    """A real number (an int or a float, numpy's too), not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def shown(value, limit: int = 200) -> str:
    """`value`'s repr on one line, at most `limit` characters."""
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[:limit] + "..."


def finite_number(name: str, value, minimum: float = 0.0, *, allow_minimum: bool = False) -> None:
    """Refuse `value` unless it is a finite real number above `minimum` (or equal to it, with `allow_minimum`)."""
    if not (is_real(value) and math.isfinite(value) and (value >= minimum if allow_minimum else value > minimum)):
        raise ValueError(f"{name}: must be a finite number {'>=' if allow_minimum else '>'} {minimum:g} "
                         f"(got {shown(value)})")
