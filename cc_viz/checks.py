"""Argument checks, one home: finite numbers and vectors, ranges (no simulator imports).

Each returns the checked value or raises a ValueError whose message names the argument."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def finite_float(x: Any, name: str, *, positive: bool = False, nonneg: bool = False) -> float:
    """x as a float, or a ValueError naming the argument: finite, and > 0 / >= 0 if asked."""
    try:
        v = float(x)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a finite number, got {x!r}") from exc
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {x!r}")
    if positive and v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {x!r}")
    if nonneg and v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {x!r}")
    return v


def finite_in(x: Any, name: str, lo: float, hi: float) -> float:
    """x as a float in [lo, hi], or a ValueError naming the argument and the range."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {x!r}") from None
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{name} must be a finite number in [{lo:g}, {hi:g}], got {x!r}")
    return v


def finite_vector(x: Any, name: str, n: int) -> np.ndarray:
    """x as a new float array of shape (n,) with finite entries (any n numbers: a (3, 1) column
    from a GUI too), or a ValueError naming it."""
    try:
        a = np.array(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {n} numbers, got {x!r}") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be {n} finite numbers, got {x!r}")
    return a
