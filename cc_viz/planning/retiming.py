"""Path retiming (paper Eq. 7): P's new time mapping s(t), the geometry untouched.

:func:`retime` changes only the *time mapping* s(t) of a path (arc length s [m] against time t
[s]); the caller evaluates its path at s(t). The timeline (``cc_viz.planning.timeline``) is a chain of
phases, each with a closed-form speed: the nominal clock with an offset, a constant speed, or a
C-infinity blend between two of them (``cc_viz.planning.smooth_step``).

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
from typing import Any, Literal, Sequence

import numpy as np

from cc_viz.planning.clock import Nominal
from cc_viz.planning.timeline import Timeline, Timing
from cc_viz.util.checks import finite_float as _float

__all__ = ["Approach", "Release", "retime"]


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


def _event_key(ev: Approach | Release) -> float:
    return ev.s_c if isinstance(ev, Approach) else ev.s_e


def _validate_events(events: Sequence[Approach | Release], s_nom: np.ndarray) -> list[Approach | Release]:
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
    return events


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
    events = _validate_events(events, s_nom)
    return _drive(Timeline(Nominal(t_nom, s_nom, v_nom), dt, min_window), events, end, stop_duration)


def _drive(line: Timeline, events: list, end: str, stop_duration: float | None) -> Timing:
    """``retime``'s timeline through its checked events, then its end: on the nominal clock, at
    the path's end ("clip"), or a final stop; sampled."""
    for i, ev in enumerate(events):
        if isinstance(ev, Approach):
            line.approach(i, ev.s_c, ev.v2, ev.T)
        else:
            line.release(i, ev.s_e, ev.T)
    t_end = line.end_time()  # on the nominal clock: its end
    if t_end is None:
        if end == "clip":
            t_end = line.clip_time()
        else:
            T_stop = stop_duration if stop_duration is not None else (line.last_T if line.last_T is not None else 1.0)
            t_end = line.stop(T_stop)
    return line.sample(t_end, end)
