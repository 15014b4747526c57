"""The phases a retimed timeline is chained from (``cc_viz.planning.timeline``), each with a
closed-form speed: the nominal timing itself (:class:`Nominal`, a cubic Hermite or PCHIP
interpolant of P's samples), the nominal clock with an offset (:class:`NominalClock`), a constant
speed (:class:`Constant`) and a C-infinity blend between two of them (:class:`Blend`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import interpolate

from cc_viz.planning.smooth_step import _GL5, _gl_integral, _scalar_or_array, _sigma, _sigma_slope


def interp(x: Any, xp: np.ndarray, fp: np.ndarray) -> np.ndarray | float:
    """np.interp(x, xp, fp) for increasing xp; a float for a scalar x.

    np.interp copies read-only xp and fp on every call (~1 us per 1000 samples each), and the
    Timing arrays are read-only, so one float (the per-step call) is interpolated here with the
    same formula and end handling: fp[j] + slope (x - xp[j]), clamped to fp[0], fp[-1].
    """
    if not isinstance(x, float):
        return _scalar_or_array(np.interp(np.asarray(x, dtype=float), xp, fp))
    if x != x:
        return math.nan
    j = int(xp.searchsorted(x, side="right")) - 1  # xp[j] <= x < xp[j + 1]
    if j < 0:
        return float(fp[0])
    if j >= len(xp) - 1:
        return float(fp[-1])
    x0 = xp[j]
    if x == x0:
        return float(fp[j])
    y0 = fp[j]
    return float((fp[j + 1] - y0) / (xp[j + 1] - x0) * (x - x0) + y0)


class Nominal:
    """C1 interpolant of the nominal timing s_nom(u); speed and acceleration from its derivatives.

    Outside [u0, u_end] the path is at rest at its end points.
    """

    def __init__(self, t_nom: np.ndarray, s_nom: np.ndarray, v_nom: np.ndarray | None) -> None:
        if v_nom is None:
            self.spline = interpolate.PchipInterpolator(t_nom, s_nom, extrapolate=False)
        else:
            self.spline = interpolate.CubicHermiteSpline(t_nom, s_nom, v_nom, extrapolate=False)
        self.d1 = self.spline.derivative(1)
        self.d2 = self.spline.derivative(2)
        self.t, self.s = t_nom, s_nom
        self.u0, self.u_end = float(t_nom[0]), float(t_nom[-1])
        self.s0, self.s_end = float(s_nom[0]), float(s_nom[-1])
        self.h = float(np.median(np.diff(t_nom)))

    def _eval(self, fn, u: np.ndarray, before: float, after: float) -> np.ndarray:
        lo, hi = (u.min(), u.max()) if u.ndim and u.size else (-np.inf, np.inf)
        if self.u0 <= lo and hi <= self.u_end:
            # All in the domain (as a blend's nodes are): the clip changes nothing, nan_to_num
            # nothing on a finite result, each end's where nothing unless u reaches it: the same
            # numbers, ~15 us of ~35 saved.
            out = fn(u)
            if np.isfinite(out).all():
                if lo == self.u0:
                    out = np.where(u <= self.u0, before, out)
                return np.where(u >= self.u_end, after, out) if hi == self.u_end else out
        uc = np.clip(u, self.u0, self.u_end)
        out = np.nan_to_num(fn(uc), nan=0.0)
        out = np.where(u <= self.u0, before, out)
        return np.where(u >= self.u_end, after, out)

    def pos(self, u: np.ndarray) -> np.ndarray:
        return self._eval(self.spline, u, self.s0, self.s_end)

    def vel(self, u: np.ndarray) -> np.ndarray:
        return self._eval(self.d1, u, 0.0, 0.0)

    def acc(self, u: np.ndarray) -> np.ndarray:
        return self._eval(self.d2, u, 0.0, 0.0)

    def first_time_at(self, s: float) -> float:
        """A nominal time at which s_nom >= s (first sample), for root brackets."""
        i = min(int(np.searchsorted(self.s, s, side="left")), len(self.s) - 1)
        return float(self.t[i])


@dataclass(frozen=True)
class NominalClock:
    nom: Nominal
    offset: float

    def pos(self, t):
        return self.nom.pos(np.asarray(t, dtype=float) - self.offset)

    def vel(self, t):
        return self.nom.vel(np.asarray(t, dtype=float) - self.offset)

    def acc(self, t):
        return self.nom.acc(np.asarray(t, dtype=float) - self.offset)


@dataclass(frozen=True)
class Constant:
    speed: float
    t_ref: float = 0.0
    s_ref: float = 0.0

    def pos(self, t):
        return self.s_ref + self.speed * (np.asarray(t, dtype=float) - self.t_ref)

    def vel(self, t):
        return np.full(np.shape(t), self.speed)

    def acc(self, t):
        return np.zeros(np.shape(t))


class Blend:
    """v = (1 - sigma) from.vel + sigma to.vel over [t0, t0 + T]; s integrated from s0."""

    def __init__(self, t0: float, T: float, src, dst, s0: float, panel: float) -> None:
        self.t0, self.T, self.src, self.dst, self.s0 = t0, T, src, dst, s0
        n = int(min(max(math.ceil(T / panel), 32), 4000))
        self.edges = t0 + T * np.linspace(0.0, 1.0, n + 1)
        pieces = _gl_integral(self.vel, self.edges[:-1], self.edges[1:], _GL5)
        self.cum = np.concatenate([[0.0], np.cumsum(pieces)])
        self.s_end = s0 + float(self.cum[-1])
        self.t_end = t0 + T

    def vel(self, t):
        t = np.asarray(t, dtype=float)
        sg = _sigma((t - self.t0) / self.T)
        return (1.0 - sg) * self.src.vel(t) + sg * self.dst.vel(t)

    def acc(self, t):
        t = np.asarray(t, dtype=float)
        tau = (t - self.t0) / self.T
        sg, dsg = _sigma(tau), _sigma_slope(tau) / self.T
        return dsg * (self.dst.vel(t) - self.src.vel(t)) + (1 - sg) * self.src.acc(t) + sg * self.dst.acc(t)

    def pos(self, t):
        t = np.clip(np.asarray(t, dtype=float), self.t0, self.t_end)
        i = np.clip(np.searchsorted(self.edges, t, side="right") - 1, 0, len(self.edges) - 2)
        return self.s0 + self.cum[i] + _gl_integral(self.vel, self.edges[i], t, _GL5)
