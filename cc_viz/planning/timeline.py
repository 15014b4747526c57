"""Retiming's timeline: P's new time mapping s(t) chained from phases (``cc_viz.planning.clock``),
and the result.

Each phase has a closed-form speed:

* **nominal** (:class:`NominalClock`): s(t) = s_nom(t - offset), the nominal clock with an offset;
* **constant** (:class:`Constant`): s(t) = s_ref + c (t - t_ref);
* **blend** (:class:`Blend`) over [t1, t1 + T]: v(t) = (1 - sigma(tau)) v_from(t) + sigma(tau) v_to(t),
  with tau = (t - t1) / T and s the (Gauss-Legendre) integral of v.

:class:`Timeline` chains them with one step per event: :meth:`~Timeline.approach`,
:meth:`~Timeline.release`, the path end (:meth:`~Timeline.stop` or :meth:`~Timeline.end_time`)
and :meth:`~Timeline.sample`, which gives the :class:`Timing` (with its :class:`Window` s).
``retiming.retime`` validates the arguments and drives it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np
from scipy import optimize

from cc_viz.planning.clock import Blend, Constant, Nominal, NominalClock, interp
from cc_viz.planning.smooth_step import _scalar_or_array

_RTOL = 4 * np.finfo(float).eps  # brentq's smallest allowed relative tolerance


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
        return interp(t, self.t, self.s)

    def v_at(self, t: Any) -> np.ndarray | float:
        """Path speed [m/s] at time(s) t [s] (linear interpolation, clamped to the range)."""
        return interp(t, self.t, self.v)

    def a_at(self, t: Any) -> np.ndarray | float:
        """Path acceleration [m/s^2] at time(s) t [s] (linear interpolation, clamped to the range)."""
        return interp(t, self.t, self.a)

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


class Timeline:
    """P's new timeline being built, phase by phase, in path order.

    ``cur`` is the phase the path is on at ``t_free``, the earliest time the next window may
    start; ``phases`` are (start time [s], phase) in time order and ``windows`` the transitions
    planned so far.
    """

    def __init__(self, nom: Nominal, dt: float, min_window: float) -> None:
        self.nom, self.dt, self.min_window = nom, dt, min_window
        self.panel = min(nom.h, dt)
        self.cur: Any = NominalClock(nom, 0.0)
        self.t_free = nom.u0
        self.phases: list[tuple[float, Any]] = [(nom.u0, self.cur)]
        self.windows: list[Window] = []
        self.last_T: float | None = None  # the last approach's requested duration [s]

    def time_at(self, src, s: float) -> float:
        """When phase ``src`` (nominal clock or constant speed) reaches arc length s [m]."""
        if isinstance(src, NominalClock):
            return src.offset + self.nom.first_time_at(s)
        return src.t_ref + (s - src.s_ref) / src.speed

    def _blend(self, t0: float, T: float, dst, s0: float | None = None) -> Blend:
        return Blend(t0, T, self.cur, dst, float(self.cur.pos(t0)) if s0 is None else s0, self.panel)

    def _to_speed(self, s_target: float, v_target: float, T: float) -> tuple[Blend, str]:
        """Blend from ``cur`` to ``v_target`` ending at ``s_target`` (or as close as allowed)."""
        dst, t_free = Constant(v_target), self.t_free
        s_free = float(self.cur.pos(t_free))
        if s_free >= s_target:
            return self._blend(t_free, T, dst, s_free), "late"
        f_free = self._blend(t_free, T, dst).s_end - s_target
        if f_free <= 0.0:
            t_hi = max(self.time_at(self.cur, s_target), t_free)
            t1 = t_free if f_free == 0.0 else optimize.brentq(
                lambda t1: self._blend(t1, T, dst).s_end - s_target, t_free, t_hi, xtol=1e-13, rtol=_RTOL)
            return self._blend(t1, T, dst), "ok"

        def g(T1: float) -> float:
            return self._blend(t_free, T1, dst, s_free).s_end - s_target

        lo = min(max(self.min_window, 1e-9), T)
        if g(lo) > 0.0:
            return self._blend(t_free, T, dst, s_free), "late"
        T1 = optimize.brentq(g, lo, T, xtol=1e-13, rtol=_RTOL)
        return self._blend(t_free, T1, dst, s_free), "shortened"

    def _push(self, kind: str, i: int, blend: Blend, status: str, requested: float, offset=math.nan) -> None:
        self.phases.append((blend.t0, blend))
        v0, v1 = float(blend.vel(blend.t0)), float(blend.vel(blend.t_end))
        self.windows.append(Window(kind, i, blend.t0, blend.t_end, blend.s0, blend.s_end, v0, v1,
                                   blend.T, requested, status, offset))

    def _then(self, phase, t: float) -> None:
        """From time t [s] on, the path is on ``phase``."""
        self.cur = phase
        self.phases.append((t, phase))
        self.t_free = t

    def approach(self, i: int, s_c: float, v2: float, T: float) -> None:
        """Event i: reach speed v2 [m/s] at arc length s_c [m], blending over T [s]; then keep v2."""
        blend, status = self._to_speed(s_c, v2, T)
        self._push("approach", i, blend, status, T)
        self._then(Constant(v2, blend.t_end, blend.s_end), blend.t_end)
        self.last_T = T

    def release(self, i: int, s_e: float, T: float) -> None:
        """Event i: from arc length s_e [m] on, blend back onto the nominal clock over T [s]."""
        cur, nom = self.cur, self.nom
        if isinstance(cur, NominalClock):
            t_free = self.t_free
            s_now, v_now = float(cur.pos(t_free)), float(cur.vel(t_free))
            self.windows.append(Window("release", i, t_free, t_free, s_now, s_now, v_now, v_now, 0.0, T,
                                       "skipped", cur.offset))
            return
        t3 = self.time_at(cur, s_e)
        status = "ok" if t3 >= self.t_free - 1e-12 else "delayed"
        t3 = max(t3, self.t_free)
        s3 = float(cur.pos(t3))

        def h(offset: float) -> float:  # where the blend ends minus where the new clock is then
            clock = NominalClock(nom, offset)
            return Blend(t3, T, cur, clock, s3, self.panel).s_end - float(clock.pos(t3 + T))

        lo, hi = t3 - nom.u_end, t3 + T - nom.u0
        if h(lo) > 0.0:  # even a blend to rest would overshoot the path end
            self.windows.append(Window("release", i, t3, t3, s3, s3, cur.speed, cur.speed, 0.0, T,
                                       "no_room", math.nan))
            return
        offset = optimize.brentq(h, lo, hi, xtol=1e-13, rtol=_RTOL)
        clock = NominalClock(nom, offset)
        blend = Blend(t3, T, cur, clock, s3, self.panel)
        self._push("release", i, blend, status, T, offset)
        self._then(clock, blend.t_end)

    def end_time(self) -> float | None:
        """When the path end is reached without a stop: on the nominal clock its end time; None
        at a constant speed (the caller stops or clips)."""
        if isinstance(self.cur, NominalClock):
            return max(self.cur.offset + self.nom.u_end, self.t_free)
        return None

    def clip_time(self) -> float:
        """At a constant speed, when it carries the path to its end (the timeline ends moving)."""
        return max(self.time_at(self.cur, self.nom.s_end), self.t_free)

    def stop(self, T_stop: float) -> float:
        """A final blend to rest ending exactly at the path end; returns when it ends."""
        s_total = self.nom.s_end
        blend, status = self._to_speed(s_total, 0.0, T_stop)
        self._push("stop", -1, blend, status, T_stop)
        # at rest exactly on the path end (the blend meets it to root-finding precision, ~1e-15 m)
        self._then(Constant(0.0, blend.t_end, s_total if status != "late" else blend.s_end), blend.t_end)
        return blend.t_end

    def sample(self, t_end: float, end_mode: str) -> Timing:
        """The timeline sampled every ``dt`` from the start to t_end [s], cut at the path end."""
        nom, dt, s_total = self.nom, self.dt, self.nom.s_end
        n = int(math.ceil((t_end - nom.u0) / dt - 1e-9))
        t = nom.u0 + dt * np.arange(n + 1)
        starts = np.array([p[0] for p in self.phases])
        which = np.searchsorted(starts, t, side="right") - 1
        s, v, a = np.empty_like(t), np.empty_like(t), np.empty_like(t)
        for k, (_, ph) in enumerate(self.phases):
            m = which == k
            if np.any(m):
                s[m], v[m], a[m] = ph.pos(t[m]), ph.vel(t[m]), ph.acc(t[m])
        windows = self.windows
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
                      windows=tuple(windows), end_mode=end_mode)
