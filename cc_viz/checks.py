"""Argument checks shared by the pure math modules (no simulator imports)."""

from __future__ import annotations

import math
from typing import Any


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
