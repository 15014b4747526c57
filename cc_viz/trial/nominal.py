"""P on its original timeline as a trial's record holds it: the columns known before the trial
runs (the clock, P's position and speed), the same for every trial of a task and so kept."""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from cc_viz.planning.trajectory import build_trajectory

_KNOWN: OrderedDict = OrderedDict()  # known_columns' last few results
_KNOWN_KEPT = 4


def known_columns(start_position, start_quat_wxyz, waypoints, dt: float, n: int) -> dict[str, np.ndarray]:
    """The record's columns known before a trial runs, for n steps: the clock (it only adds dt a
    step, the same additions as cumsum's, in order) and P's original timeline. The same for
    every trial of a task (P's start and waypoints), so the last few are kept (read-only; the
    recorder copies them): computing them took ~5 ms a trial, 0.6 us a step."""
    key = (np.asarray(start_position, float).tobytes(), np.asarray(start_quat_wxyz, float).tobytes(), dt, n,
           tuple((w.position.tobytes(), w.quat_wxyz.tobytes(), w.duration_s) for w in waypoints))
    known = _KNOWN.get(key)
    if known is None:
        t = np.cumsum(np.full(n, dt))
        p, v = nominal_at(build_trajectory(start_position, start_quat_wxyz, waypoints, dt=dt), t)
        known = {"t": t, "p_nominal": p, "v_nominal": v}
        for a in known.values():
            a.flags.writeable = False
        _KNOWN[key] = known
        while len(_KNOWN) > _KNOWN_KEPT:
            _KNOWN.popitem(last=False)
    return known


def nominal_at(nominal, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P's position (n, 3) [m] and speed (n,) [m/s] on its original timeline at the times t [s]:
    its own samples interpolated (its closed-form ``sample`` is slower). They are uniform only
    within a segment (step D_k / round(D_k / dt)), so each time's sample is searched for."""
    ts, speed, pos = nominal.t, nominal.speed, nominal.position
    i = np.searchsorted(ts, t, side="left")  # the first sample at or after t
    j = np.clip(i, 1, len(ts) - 1)
    with np.errstate(divide="ignore", invalid="ignore"):  # before the first / after the last: replaced
        w = (t - ts[j - 1]) / (ts[j] - ts[j - 1])
    u = 1 - w
    p = u[:, None] * pos[j - 1] + w[:, None] * pos[j]
    v = u * speed[j - 1] + w * speed[j]
    before, after = i <= 0, i >= len(ts)
    p[before], v[before] = pos[0], speed[0]
    p[after], v[after] = pos[-1], speed[-1]
    return p, v
