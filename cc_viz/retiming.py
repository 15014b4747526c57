"""C-infinity velocity profile (paper Eq. 7), path retiming, and SLERP along arc length.

The smooth step sigma(tau) = e^{-1/tau} / (e^{-1/tau} + e^{-1/(1-tau)}) on (0, 1), 0 before and
1 after, is C-infinity on the whole real line. A speed change from v1 to v2 over a window of
duration T is v(t) = v1 + (v2 - v1) sigma((t - t1) / T).

:func:`retime` changes only the *time mapping* s(t) of a path (arc length s [m] against time t
[s]); the geometry is untouched and the caller evaluates its path at s(t). The timeline is a chain
of phases, each with a closed-form speed:

* **nominal**: s(t) = s_nom(t - offset), a nominal clock running with an offset (0 at the start);
* **constant**: s(t) = s_ref + c (t - t_ref);
* **blend** over [t1, t1 + T]: v(t) = (1 - sigma(tau)) v_from(t) + sigma(tau) v_to(t), with
  tau = (t - t1) / T and s the (Gauss-Legendre) integral of v.

An :class:`Approach` blends the current speed into v2 so that the blend ends exactly at arc length
s_c (t1 found with brentq), then keeps v2. A :class:`Release` starts a blend when s reaches s_e
and returns to the nominal clock; the new clock offset is found with brentq so that s at the end
of the blend equals s_nom(t - offset) exactly. Because every derivative of sigma vanishes at 0 and
1, position, speed and all higher derivatives are continuous at every phase boundary (up to the
smoothness of the nominal timing itself).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, Sequence

import numpy as np
from scipy import interpolate, optimize, special

from cc_viz.checks import finite_float as _float

__all__ = [
    "Approach",
    "Release",
    "Timing",
    "Window",
    "orientation_along",
    "position_profile",
    "retime",
    "slerp",
    "smooth_step",
    "smooth_step_integral",
    "velocity_profile",
]


# --------------------------------------------------------------------------- small helpers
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


def _interp(x: Any, xp: np.ndarray, fp: np.ndarray) -> np.ndarray | float:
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


# --------------------------------------------------------------------------- smooth step (Eq. 7)
def _sigma(t: np.ndarray) -> np.ndarray:
    """Smooth step of a float array without validation and without floating-point warnings."""
    out = np.where(t >= 1.0, 1.0, 0.0)
    inside = (t > 0.0) & (t < 1.0)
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


# --------------------------------------------------------------------------- quaternions
def _unit_quats(q: Any, name: str) -> np.ndarray:
    a = np.array(q, dtype=float) if not isinstance(q, np.ndarray) else q.astype(float)
    if a.shape[-1:] != (4,):
        raise ValueError(f"{name} must have shape (..., 4) (wxyz), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(n < 1e-9):
        raise ValueError(f"{name} must be non-zero quaternions (wxyz)")
    return np.where(np.abs(n - 1.0) <= 4 * np.finfo(float).eps, a, a / n)  # unit inputs kept bit-exact


def _slerp_rows(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Row-wise shortest-arc SLERP of unit quaternions q0, q1 (N, 4) at fractions u (N,)."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[:, None] < 0.0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    small = sin_t < 1e-9
    safe = np.where(small, 1.0, sin_t)
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(small, u, np.sin(u * theta) / safe)
    q = w0[:, None] * q0 + w1[:, None] * q1
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where((u == 0.0)[:, None], q0, q)
    return np.where((u == 1.0)[:, None], q1, q)


def slerp(q0: Any, q1: Any, u: Any) -> np.ndarray:
    """Shortest-arc spherical linear interpolation of wxyz quaternions.

    Inputs are normalised (zero or non-finite quaternions are rejected). u = 0 returns q0 and
    u = 1 returns q1 (or -q1 when that is the shorter arc) exactly.

    Args:
        q0: (4,) or (N, 4) start quaternion(s), wxyz.
        q1: (4,) or (N, 4) end quaternion(s), wxyz.
        u: interpolation fraction(s), scalar or (N,), finite (values outside [0, 1] extrapolate).
            Rows of q0, q1 and u broadcast against each other.

    Returns:
        (4,) if all inputs are single, else (N, 4) unit quaternions, wxyz.
    """
    q0, q1 = _unit_quats(q0, "q0"), _unit_quats(q1, "q1")
    if q0.ndim > 2 or q1.ndim > 2:
        raise ValueError(f"q0 and q1 must have shape (4,) or (N, 4), got {q0.shape} and {q1.shape}")
    ua = np.asarray(u, dtype=float)
    if ua.ndim > 1 or not np.all(np.isfinite(ua)):
        raise ValueError(f"u must be a finite scalar or (N,) array, got shape {ua.shape}")
    try:
        n = np.broadcast_shapes(q0.shape[:-1], q1.shape[:-1], ua.shape)
    except ValueError:
        raise ValueError(
            f"q0 {q0.shape}, q1 {q1.shape} and u {ua.shape} do not broadcast to N rows"
        ) from None
    rows = n[0] if n else 1
    out = _slerp_rows(
        np.broadcast_to(q0, (rows, 4)), np.broadcast_to(q1, (rows, 4)), np.broadcast_to(ua, (rows,))
    )
    return out if n else out[0]


def orientation_along(s_knots: Any, quats_knots: Any, s: Any) -> np.ndarray:
    """Orientation as a function of arc length: SLERP between knots, linear in s.

    Consecutive knots are first put in the same hemisphere. Queries outside the knot range are
    clamped. At a repeated knot (a zero-length interval, e.g. a pure rotation) the query takes
    the orientation of the *earlier* interval's end, so the rotation appears as a jump there.

    Args:
        s_knots: (K,) nondecreasing arc lengths of the knots [m], K >= 1.
        quats_knots: (K, 4) knot orientations, wxyz.
        s: arc length(s) to evaluate [m], scalar or (N,).

    Returns:
        (4,) for scalar s, else (N, 4) unit quaternions, wxyz.
    """
    sk = np.asarray(s_knots, dtype=float)
    if sk.ndim != 1 or sk.size < 1 or not np.all(np.isfinite(sk)) or np.any(np.diff(sk) < 0):
        raise ValueError("s_knots must be a finite, nondecreasing (K,) array with K >= 1")
    qk = _unit_quats(quats_knots, "quats_knots")
    if qk.shape != (sk.size, 4):
        raise ValueError(f"quats_knots must have shape ({sk.size}, 4), got {qk.shape}")
    qk = qk.copy()
    for i in range(1, len(qk)):
        if np.dot(qk[i - 1], qk[i]) < 0.0:
            qk[i] = -qk[i]
    sa = np.asarray(s, dtype=float)
    if sa.ndim > 1 or not np.all(np.isfinite(sa)):
        raise ValueError(f"s must be a finite scalar or (N,) array, got shape {sa.shape}")
    flat = np.atleast_1d(sa)
    if sk.size == 1:
        out = np.broadcast_to(qk[0], (flat.size, 4)).copy()
    else:
        x = np.clip(flat, sk[0], sk[-1])
        i = np.clip(np.searchsorted(sk, x, side="left") - 1, 0, sk.size - 2)
        length = sk[i + 1] - sk[i]
        u = np.where(length > 0.0, (x - sk[i]) / np.where(length > 0.0, length, 1.0), 1.0)
        out = _slerp_rows(qk[i], qk[i + 1], np.clip(u, 0.0, 1.0))
    return out[0] if sa.ndim == 0 else out


# --------------------------------------------------------------------------- events and results
@dataclass(frozen=True)
class Approach:
    """Reach path speed ``v2`` exactly at arc length ``s_c``, blending over ``T``; then keep v2.

    Attributes:
        s_c: arc length of the anticipated-region boundary p_c [m].
        v2: approach speed [m/s], > 0.
        T: transition duration [s], > 0 (the window ends at s_c).
    """

    s_c: float
    v2: float
    T: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "s_c", _float(self.s_c, "Approach.s_c"))
        object.__setattr__(self, "v2", _float(self.v2, "Approach.v2", positive=True))
        object.__setattr__(self, "T", _float(self.T, "Approach.T", positive=True))


@dataclass(frozen=True)
class Release:
    """From arc length ``s_e`` on, return to the nominal speed profile over ``T``.

    Attributes:
        s_e: arc length where the release blend starts [m].
        T: transition duration [s], > 0.
    """

    s_e: float
    T: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "s_e", _float(self.s_e, "Release.s_e"))
        object.__setattr__(self, "T", _float(self.T, "Release.T", positive=True))


WindowStatus = Literal["ok", "shortened", "late", "delayed", "skipped", "no_room", "clipped"]


class Window(NamedTuple):
    """One speed transition as planned.

    Attributes:
        kind: "approach", "release" or "stop" (the final blend to rest at the path end).
        event_index: index into the ``events`` argument, or -1 for the final stop.
        t_start: window start [s].
        t_end: window end [s] (``t_start + duration``).
        s_start: arc length at the start [m].
        s_end: arc length at the end [m] (equals s_c for an "ok"/"shortened" approach).
        v_start: speed at the start [m/s].
        v_end: speed at the end [m/s].
        duration: planned duration [s] (may differ from the requested one).
        requested_duration: the event's T [s].
        status: "ok"; "shortened" (window clipped to start at the earliest allowed time and
            compressed so that it still ends at s_c); "late" (no room to reach v2 by s_c: the full
            window starts at the earliest allowed time and v2 is reached after s_c); "delayed"
            (release started after s_e because an earlier window was still running); "skipped"
            (release while already on the nominal clock: nothing to do); "no_room" (release
            impossible before the path end; the final stop applies instead); "clipped" (the
            window was cut by the path end, see :func:`retime`).
        offset: nominal-clock offset [s] after a release (s = s_nom(t - offset)), else NaN.
    """

    kind: str
    event_index: int
    t_start: float
    t_end: float
    s_start: float
    s_end: float
    v_start: float
    v_end: float
    duration: float
    requested_duration: float
    status: WindowStatus
    offset: float


@dataclass(frozen=True, eq=False)
class Timing:
    """A retimed path: arc length against uniformly sampled time.

    Attributes:
        t: (K,) sample times [s], t[0] = t_nom[0], step ``dt``.
        s: (K,) arc length [m], nondecreasing, held at the path length after ``t_end``.
        v: (K,) path speed ds/dt [m/s] (closed form).
        a: (K,) path acceleration [m/s^2] (closed form).
        jerk: (K,) path jerk [m/s^3] (central finite difference of ``a``).
        dt: sample step [s].
        t_end: time at which the path end is reached [s] (t[-1] is the first sample >= t_end).
        s_total: path length [m].
        windows: the planned transitions, in time order.
        end_mode: "stop" or "clip" (see :func:`retime`).
    """

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    jerk: np.ndarray
    dt: float
    t_end: float
    s_total: float
    windows: tuple[Window, ...]
    end_mode: str

    def s_at(self, t: Any) -> np.ndarray | float:
        """Arc length [m] at time(s) t [s] (linear interpolation, clamped to the range)."""
        return _interp(t, self.t, self.s)

    def v_at(self, t: Any) -> np.ndarray | float:
        """Path speed [m/s] at time(s) t [s] (linear interpolation, clamped to the range)."""
        return _interp(t, self.t, self.v)

    def a_at(self, t: Any) -> np.ndarray | float:
        """Path acceleration [m/s^2] at time(s) t [s] (linear interpolation, clamped to the range)."""
        return _interp(t, self.t, self.a)

    def t_at(self, s: Any) -> np.ndarray | float:
        """Earliest time [s] at which the arc length reaches ``s`` [m].

        Linear interpolation between samples; exact inverse of :meth:`s_at` wherever s(t) is
        strictly increasing. Raises ValueError outside [s[0], s[-1]].
        """
        q = np.asarray(s, dtype=float)
        if not np.all(np.isfinite(q)) or np.any(q < self.s[0]) or np.any(q > self.s[-1]):
            raise ValueError(f"s must lie in [{self.s[0]}, {self.s[-1]}] m, got {s!r}")
        i = np.clip(np.searchsorted(self.s, q, side="left"), 1, len(self.s) - 1)
        s0, s1 = self.s[i - 1], self.s[i]
        frac = np.where(s1 > s0, (q - s0) / np.where(s1 > s0, s1 - s0, 1.0), 1.0)
        out = np.where(q <= self.s[0], self.t[0], self.t[i - 1] + frac * (self.t[i] - self.t[i - 1]))
        return _scalar_or_array(out)


# --------------------------------------------------------------------------- timeline pieces
class _Nominal:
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
class _NominalClock:
    nom: _Nominal
    offset: float

    def pos(self, t):
        return self.nom.pos(np.asarray(t, dtype=float) - self.offset)

    def vel(self, t):
        return self.nom.vel(np.asarray(t, dtype=float) - self.offset)

    def acc(self, t):
        return self.nom.acc(np.asarray(t, dtype=float) - self.offset)


@dataclass(frozen=True)
class _Constant:
    speed: float
    t_ref: float = 0.0
    s_ref: float = 0.0

    def pos(self, t):
        return self.s_ref + self.speed * (np.asarray(t, dtype=float) - self.t_ref)

    def vel(self, t):
        return np.full(np.shape(t), self.speed)

    def acc(self, t):
        return np.zeros(np.shape(t))


class _Blend:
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


# --------------------------------------------------------------------------- the retimer
def _validate_nominal(t_nom: Any, s_nom: Any, v_nom: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    t = np.asarray(t_nom, dtype=float)
    s = np.asarray(s_nom, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"t_nom must be a 1-D array with >= 2 samples, got shape {t.shape}")
    if s.shape != t.shape:
        raise ValueError(f"s_nom must have the shape of t_nom {t.shape}, got {s.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(s))):
        raise ValueError("t_nom and s_nom must be finite")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("t_nom must be strictly increasing")
    if np.any(np.diff(s) < 0.0):
        raise ValueError("s_nom must be nondecreasing")
    if s[-1] <= s[0]:
        raise ValueError("s_nom must cover a path of positive length")
    v = None
    if v_nom is not None:
        v = np.asarray(v_nom, dtype=float)
        if v.shape != t.shape or not np.all(np.isfinite(v)) or np.any(v < 0.0):
            raise ValueError(f"v_nom must be a finite, nonnegative array of shape {t.shape}")
    return t, s, v


_RTOL = 4 * np.finfo(float).eps  # brentq's smallest allowed relative tolerance


def _event_key(ev: Approach | Release) -> float:
    return ev.s_c if isinstance(ev, Approach) else ev.s_e


def retime(
    t_nom: Any,
    s_nom: Any,
    events: Sequence[Approach | Release] = (),
    *,
    v_nom: Any = None,
    dt: float = 1e-3,
    end: Literal["stop", "clip"] = "stop",
    stop_duration: float | None = None,
    min_window: float = 0.02,
) -> Timing:
    """Remap the timeline of a path so that speed follows the events (Eq. 7); geometry unchanged.

    Args:
        t_nom: (M,) nominal sample times [s], strictly increasing.
        s_nom: (M,) nominal arc length at those times [m], nondecreasing (e.g. minimum-jerk
            segments: speed varies and is zero at segment ends).
        events: Approach/Release events in path order (nondecreasing s_c / s_e), each within
            [s_nom[0], s_nom[-1]]. An Approach while already at a constant speed blends from that
            speed; a Release while on the nominal clock is skipped.
        v_nom: optional (M,) nominal speed ds/dt [m/s] (e.g. the trajectory's speed). With it the
            nominal timing is a cubic Hermite interpolant; without it a monotone PCHIP one.
        dt: output sample step [s], > 0.
        end: what happens when a constant speed would carry the path past its end.
            "stop": a final blend to rest that ends exactly at the path end (window kind "stop",
            duration ``stop_duration``, shortened if there is not enough room).
            "clip": the timeline ends when s reaches the path length, still moving; the last
            sample holds s at the path length and v at that speed.
            Either way, a window that would run past the path end (a "late" one, or a stop with
            less room than ``min_window`` allows) is cut there: the timeline ends at the path end
            while still moving and the cut windows get status "clipped" (or keep "late").
        stop_duration: duration of the final stop [s]; default: the last Approach's T.
        min_window: shortest allowed compressed approach window [s], >= 0. An approach whose
            window would start before t_nom[0] or before the previous window ends starts at the
            earliest allowed time and is compressed to still end at s_c ("shortened"); if that
            needs less than ``min_window`` it gets its full T and reaches v2 after s_c ("late").

    Returns:
        The :class:`Timing`. A path that ends on the nominal clock ends at rest at the nominal
        end time plus the clock offset.

    Example:
        >>> timing = retime(traj.t, traj.s, [Approach(s_c, 0.05, 0.5)], v_nom=traj.speed)
        >>> poses = traj.pose_at_s(timing.s)  # same path, new timeline
    """
    t_nom, s_nom, v_nom = _validate_nominal(t_nom, s_nom, v_nom)
    dt = _float(dt, "dt", positive=True)
    min_window = _float(min_window, "min_window", nonneg=True)
    if end not in ("stop", "clip"):
        raise ValueError(f"end must be 'stop' or 'clip', got {end!r}")
    if stop_duration is not None:
        stop_duration = _float(stop_duration, "stop_duration", positive=True)
    events = list(events)
    last_key = -math.inf
    for i, ev in enumerate(events):
        if not isinstance(ev, (Approach, Release)):
            raise ValueError(f"events[{i}] must be an Approach or a Release, got {type(ev).__name__}")
        key = _event_key(ev)
        if not s_nom[0] <= key <= s_nom[-1]:
            raise ValueError(
                f"events[{i}] arc length {key} m is outside the path [{s_nom[0]}, {s_nom[-1]}] m"
            )
        if key < last_key:
            raise ValueError(
                f"events must be in path order (nondecreasing arc length); events[{i}] is at {key} m"
            )
        last_key = key

    nom = _Nominal(t_nom, s_nom, v_nom)
    panel = min(nom.h, dt)
    s_total = nom.s_end
    cur: Any = _NominalClock(nom, 0.0)
    t_free = nom.u0  # earliest start of the next window
    phases: list[tuple[float, Any]] = [(nom.u0, cur)]
    windows: list[Window] = []
    last_T: float | None = None

    def time_at(src, s: float) -> float:
        if isinstance(src, _NominalClock):
            return src.offset + nom.first_time_at(s)
        return src.t_ref + (s - src.s_ref) / src.speed

    def to_speed(s_target: float, v_target: float, T: float) -> tuple[_Blend, str]:
        """Blend from ``cur`` to ``v_target`` ending at ``s_target`` (or as close as allowed)."""
        dst = _Constant(v_target)
        s_free = float(cur.pos(t_free))
        if s_free >= s_target:
            return _Blend(t_free, T, cur, dst, s_free, panel), "late"

        def f(t1: float) -> float:
            return _Blend(t1, T, cur, dst, float(cur.pos(t1)), panel).s_end - s_target

        f_free = f(t_free)
        if f_free <= 0.0:
            t_hi = max(time_at(cur, s_target), t_free)
            t1 = t_free if f_free == 0.0 else optimize.brentq(f, t_free, t_hi, xtol=1e-13, rtol=_RTOL)
            return _Blend(t1, T, cur, dst, float(cur.pos(t1)), panel), "ok"

        def g(T1: float) -> float:
            return _Blend(t_free, T1, cur, dst, s_free, panel).s_end - s_target

        lo = min(max(min_window, 1e-9), T)
        if g(lo) > 0.0:
            return _Blend(t_free, T, cur, dst, s_free, panel), "late"
        T1 = optimize.brentq(g, lo, T, xtol=1e-13, rtol=_RTOL)
        return _Blend(t_free, T1, cur, dst, s_free, panel), "shortened"

    def push(kind: str, i: int, blend: _Blend, status: str, requested: float, offset=math.nan) -> None:
        phases.append((blend.t0, blend))
        v0, v1 = float(blend.vel(blend.t0)), float(blend.vel(blend.t_end))
        windows.append(Window(kind, i, blend.t0, blend.t_end, blend.s0, blend.s_end, v0, v1,
                              blend.T, requested, status, offset))

    for i, ev in enumerate(events):
        if isinstance(ev, Approach):
            blend, status = to_speed(ev.s_c, ev.v2, ev.T)
            push("approach", i, blend, status, ev.T)
            cur = _Constant(ev.v2, blend.t_end, blend.s_end)
            phases.append((blend.t_end, cur))
            t_free, last_T = blend.t_end, ev.T
            continue
        # Release
        if isinstance(cur, _NominalClock):
            s_now = float(cur.pos(t_free))
            windows.append(Window("release", i, t_free, t_free, s_now, s_now, float(cur.vel(t_free)),
                                  float(cur.vel(t_free)), 0.0, ev.T, "skipped", cur.offset))
            continue
        t3 = time_at(cur, ev.s_e)
        status = "ok" if t3 >= t_free - 1e-12 else "delayed"
        t3 = max(t3, t_free)
        s3 = float(cur.pos(t3))

        def h(offset: float, t3=t3, s3=s3, T=ev.T) -> float:
            clock = _NominalClock(nom, offset)
            return _Blend(t3, T, cur, clock, s3, panel).s_end - float(clock.pos(t3 + T))

        lo, hi = t3 - nom.u_end, t3 + ev.T - nom.u0
        if h(lo) > 0.0:  # even a blend to rest would overshoot the path end
            windows.append(Window("release", i, t3, t3, s3, s3, cur.speed, cur.speed, 0.0, ev.T,
                                  "no_room", math.nan))
            continue
        offset = optimize.brentq(h, lo, hi, xtol=1e-13, rtol=_RTOL)
        clock = _NominalClock(nom, offset)
        blend = _Blend(t3, ev.T, cur, clock, s3, panel)
        push("release", i, blend, status, ev.T, offset)
        cur = clock
        phases.append((blend.t_end, cur))
        t_free = blend.t_end

    # ---- the path end
    if isinstance(cur, _NominalClock):
        t_end = max(cur.offset + nom.u_end, t_free)
    elif end == "clip":
        t_end = max(time_at(cur, s_total), t_free)
    else:
        T_stop = stop_duration if stop_duration is not None else (last_T if last_T is not None else 1.0)
        blend, status = to_speed(s_total, 0.0, T_stop)
        push("stop", -1, blend, status, T_stop)
        # at rest exactly on the path end (the blend meets it to root-finding precision, ~1e-15 m)
        cur = _Constant(0.0, blend.t_end, s_total if status != "late" else blend.s_end)
        phases.append((blend.t_end, cur))
        t_end = blend.t_end

    # ---- sample
    n = int(math.ceil((t_end - nom.u0) / dt - 1e-9))
    t = nom.u0 + dt * np.arange(n + 1)
    starts = np.array([p[0] for p in phases])
    which = np.searchsorted(starts, t, side="right") - 1
    s, v, a = np.empty_like(t), np.empty_like(t), np.empty_like(t)
    for k, (_, ph) in enumerate(phases):
        m = which == k
        if np.any(m):
            s[m], v[m], a[m] = ph.pos(t[m]), ph.vel(t[m]), ph.acc(t[m])

    # Past the path end (the last sample in "clip" mode, or a "late" window running over the end):
    # cut the timeline at the first sample beyond it and hold s there (v, a keep their values).
    over = s > s_total + 1e-12 * max(1.0, abs(s_total))
    if np.any(over):
        k = int(np.argmax(over))
        if k > 0:
            t_end = min(t_end, float(np.interp(s_total, s[k - 1:k + 1], t[k - 1:k + 1])))
        t, s, v, a = t[: k + 1], s[: k + 1], v[: k + 1], a[: k + 1]
        windows = [w._replace(status="clipped") if w.t_end > t_end + 1e-12 and w.status != "late" else w
                   for w in windows]
    s = np.maximum.accumulate(np.minimum(s, s_total))
    jerk = np.gradient(a, dt) if len(a) > 1 else np.zeros_like(a)
    for arr in (t, s, v, a, jerk):
        arr.flags.writeable = False
    return Timing(t=t, s=s, v=v, a=a, jerk=jerk, dt=dt, t_end=float(t_end), s_total=s_total,
                  windows=tuple(windows), end_mode=end)
