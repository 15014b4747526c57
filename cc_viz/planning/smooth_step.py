"""The C-infinity smooth step of paper Eq. 7, its integral, and the speed and position profiles.

sigma(tau) = e^{-1/tau} / (e^{-1/tau} + e^{-1/(1-tau)}) on (0, 1), 0 before and 1 after, is
C-infinity on the whole real line. A speed change from v1 to v2 over a window of duration T is
v(t) = v1 + (v2 - v1) sigma((t - t1) / T). ``retiming`` builds P's new timeline from these.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import special

from cc_viz.util.checks import finite_float as _float


def _tau(tau: Any) -> np.ndarray:
    try:
        t = np.asarray(tau, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"tau must be numeric, got {tau!r}") from exc
    if np.any(np.isnan(t)):
        raise ValueError("tau must not contain NaN (+-inf is allowed)")
    return t


def _scalar_or_array(a: np.ndarray) -> np.ndarray | float:
    return float(a) if a.ndim == 0 else a


def _sigma(t: np.ndarray) -> np.ndarray:
    """Smooth step of a float array without validation and without floating-point warnings."""
    inside = (t > 0.0) & (t < 1.0)
    if t.ndim and inside.all():  # as on a blend's quadrature nodes: no masks (the same numbers)
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            return special.expit(1.0 / (1.0 - t) - 1.0 / t)
    out = np.where(t >= 1.0, 1.0, 0.0)
    if np.any(inside):
        ti = t[inside]
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            x = 1.0 / (1.0 - ti) - 1.0 / ti  # may be +-inf for sub-normal ti; expit handles it
        out[inside] = special.expit(x)
    return out


def _sigma_slope(t: np.ndarray) -> np.ndarray:
    """d sigma / d tau = sigma (1 - sigma) (1/tau^2 + 1/(1 - tau)^2); exactly 0 outside (0, 1)."""
    out = np.zeros_like(t, dtype=float)
    inside = (t > 0.0) & (t < 1.0)
    if np.any(inside):
        ti = t[inside]
        s = _sigma(ti)
        w = s * (1.0 - s)
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            g = 1.0 / ti**2 + 1.0 / (1.0 - ti) ** 2
            out[inside] = np.where(w > 0.0, w * g, 0.0)
    return out


def smooth_step(tau: Any) -> np.ndarray | float:
    """The C-infinity smooth step of Eq. 7.

    sigma(tau) = 0 for tau <= 0, 1 for tau >= 1, and
    e^{-1/tau} / (e^{-1/tau} + e^{-1/(1-tau)}) = expit(1/(1-tau) - 1/tau) inside, evaluated
    without overflow warnings for any float (including sub-normal tau and +-inf).

    Args:
        tau: normalised time, scalar or array (NaN rejected).

    Returns:
        sigma(tau) in [0, 1], a float for scalar input, else an array of tau's shape.
    """
    return _scalar_or_array(_sigma(_tau(tau)))


def velocity_profile(tau: Any, v1: float, v2: float) -> np.ndarray | float:
    """v(tau) = v1 + (v2 - v1) sigma(tau) [m/s] (Eq. 7): v1 before, v2 after the window."""
    v1, v2 = _float(v1, "v1"), _float(v2, "v2")
    t = _tau(tau)
    return _scalar_or_array(v1 + (v2 - v1) * _sigma(t))


# Integral of sigma: tabulated on [0, 1/2] with composite Gauss-Legendre, reflected by symmetry
# sigma(1 - tau) = 1 - sigma(tau), which gives Int_0^tau sigma = tau - 1/2 + Int_0^{1-tau} sigma
# and makes Int_0^1 sigma = 1/2 exact.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(10)
_GL5 = np.polynomial.legendre.leggauss(5)
_TABLE_N = 1024
_TABLE_H = 0.5 / _TABLE_N
_TABLE_EDGES = np.linspace(0.0, 0.5, _TABLE_N + 1)


def _gl_integral(fn, a: np.ndarray, b: np.ndarray, rule=(_GL_X, _GL_W)) -> np.ndarray:
    """Int_a^b fn for arrays of intervals (Gauss-Legendre, 10 points per interval by default)."""
    x, w = rule
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    half = 0.5 * (b - a)
    nodes = 0.5 * (a + b)[..., None] + half[..., None] * x
    return half * np.sum(fn(nodes) * w, axis=-1)


_TABLE_CUM = np.concatenate([[0.0], np.cumsum(_gl_integral(_sigma, _TABLE_EDGES[:-1], _TABLE_EDGES[1:]))])


def _sigma_integral_half(t: np.ndarray) -> np.ndarray:
    """Int_0^t sigma for t in [0, 1/2]."""
    i = np.clip((t / _TABLE_H).astype(int), 0, _TABLE_N - 1)
    return _TABLE_CUM[i] + _gl_integral(_sigma, _TABLE_EDGES[i], t)


def smooth_step_integral(tau: Any) -> np.ndarray | float:
    """Int_0^tau sigma(x) dx: 0 for tau <= 0, tau - 1/2 for tau >= 1 (accurate to ~1e-16).

    Args:
        tau: normalised time, scalar or array (NaN rejected).
    """
    t = _tau(tau)
    out = np.where(t >= 1.0, t - 0.5, 0.0)
    lo = (t > 0.0) & (t <= 0.5)
    hi = (t > 0.5) & (t < 1.0)
    out[lo] = _sigma_integral_half(t[lo])
    out[hi] = t[hi] - 0.5 + _sigma_integral_half(1.0 - t[hi])
    return _scalar_or_array(out)


def position_profile(tau: Any, v1: float, v2: float, T: float) -> np.ndarray | float:
    """Distance travelled since the transition start, x = Int_0^{tau T} v dt [m].

    x(tau) = T (v1 tau + (v2 - v1) Int_0^tau sigma). Negative for tau < 0 (time before the
    start at speed v1); for tau >= 1 it is T (v1 + v2) / 2 + v2 T (tau - 1).

    Args:
        tau: normalised time t / T.
        v1: speed before the transition [m/s].
        v2: speed after the transition [m/s].
        T: transition duration [s], > 0.
    """
    v1, v2, T = _float(v1, "v1"), _float(v2, "v2"), _float(T, "T", positive=True)
    t = _tau(tau)
    return _scalar_or_array(T * (v1 * t + (v2 - v1) * np.asarray(smooth_step_integral(t))))
