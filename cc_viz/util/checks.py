"""Argument checks, one home: finite numbers and vectors, ranges (no simulator imports).

Each returns the checked value or raises a ValueError whose message names the argument."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import linalg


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


def finite_array(x: Any, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A finite float copy of ``x`` with the given shape, else ValueError naming ``name``."""
    try:
        a = np.array(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {x!r}") from exc
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN or inf), got {a.tolist()}")
    return a


def symmetric(m: np.ndarray, name: str) -> np.ndarray:
    """Symmetrised ``m`` if it is symmetric (to 1e-9 of its largest entry), else ValueError."""
    scale = max(1.0, float(np.max(np.abs(m)))) if m.size else 1.0
    if not np.allclose(m, m.T, rtol=0.0, atol=1e-9 * scale):
        raise ValueError(f"{name} must be symmetric, got {m.tolist()}")
    return 0.5 * (m + m.T)


def symmetric_pd(m: np.ndarray, name: str) -> np.ndarray:
    """Symmetrised ``m`` if it is symmetric positive definite, else ValueError."""
    m = symmetric(m, name)
    try:
        linalg.cholesky(m, lower=True)
    except linalg.LinAlgError:
        eig = np.linalg.eigvalsh(m)
        raise ValueError(
            f"{name} must be symmetric positive definite; smallest eigenvalue is {eig.min():.3g}"
        ) from None
    return m


def symmetric_psd(m: np.ndarray, name: str) -> np.ndarray:
    """Symmetrised ``m`` if it is symmetric positive semi-definite, else ValueError."""
    m = symmetric(m, name)
    eig = np.linalg.eigvalsh(m)
    if eig.min() < -1e-12 * max(1.0, float(np.abs(eig).max())):
        raise ValueError(
            f"{name} must be symmetric positive semi-definite; smallest eigenvalue is {eig.min():.3g}"
        )
    return m
