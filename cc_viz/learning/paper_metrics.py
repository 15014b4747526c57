"""The paper's metrics (Sec. 6) computed the paper's way, beside ours, from one trial's record.

Kept apart from ``trial``/``experiment`` so that no existing summary field changes meaning: the
result is the trial entry's ``"paper"`` dict. Ground truth (the true contact positions) is used
here for evaluation only, never for learning.

* ``task_time_s``: completion of the whole task. Ours (``completion_time_s``) cuts a segment that
  ends in contact at detection (+ ``stable_contact_s``); the paper's robot stays on the retimed
  plan until the plan's end. So: ours + for every contact segment max(0, plan time left at
  detection - stable_contact_s), the plan time left = path left to the segment's end point /
  the plan's speed at detection (the plan runs at the approach velocity there).
* ``tracking_error_*``: mean |reference - p| per step against the retimed plan (``retimed``:
  p_cmd) and P's original timeline (``original``: p_nominal), over the steps whose reference is
  reachable (``_reachable_m``) and, separately, those whose reference lies beyond a surface met
  in this trial (``_unreachable_m``, with their share ``_unreachable_fraction``). A surface is
  the plane through the true contact position normal to its segment's main axis.
* per contact ``prediction_error_axis_m`` / ``belief_std_axis_m``: Table 2's error and std
  along the contact's most significant axis (ours: the Euclidean error, the largest std).
"""

from __future__ import annotations

import numpy as np

from cc_viz.planning import plan

REACH_TOL_M = 0.003  # a reference this far beyond a surface is still reachable: the soft tip sinks ~2 mm under the 5 N holds [m]


def trial_metrics(record, task) -> dict:
    """The paper-style metrics of one trial (JSON-ready; None where not measurable).

    Args:
        record: a ``trial.TrialRecord`` (its ``series`` with t, p, p_cmd, p_nominal, v_plan).
        task: the ``task.Task`` it ran.
    """
    s = record.series
    out: dict = {"task_time_s": _task_time(record, task, s)}
    planes = _surface_planes(record, task)
    for label, key in (("retimed", "p_cmd"), ("original", "p_nominal")):
        out.update(_split_error(s.get(key), s.get("p"), planes, label))
    out["contacts"] = [_contact_axis_metrics(res, _axis(task, res.name)) for res in record.contacts]
    return out


def _segment_geometry(task) -> list[tuple[np.ndarray, np.ndarray, str | None]]:
    """(end point (3,), unit direction (3,), contact) per segment of P (from the nominal start)."""
    out, start = [], np.asarray(task.start_position_m, float)
    for seg in task.segments:
        end = np.asarray(seg.position_m, float)
        out.append((end, plan.direction(start, end)[0], seg.contact))
        start = end
    return out


def _axis(task, contact: str) -> tuple[int, float]:
    """(main axis index, sign of the approach along it) of the segment ending in ``contact``."""
    for _, d, c in _segment_geometry(task):
        if c == contact:
            i = plan.normal_axis(d)
            return i, float(np.sign(d[i]) or 1.0)
    return 2, -1.0


def _task_time(record, task, s) -> float | None:
    t = s.get("t")
    if t is None or not len(t) or record.status != "ok":
        return None
    extra = 0.0
    stable = task.controller.stable_contact_s
    by_name = {r.name: r for r in record.contacts}
    for end, d, c in _segment_geometry(task):
        r = by_name.get(c) if c else None
        if r is None or not r.detected or not np.isfinite(r.time_s):
            continue
        i = min(int(np.searchsorted(t, r.time_s - 1e-9)), len(t) - 1)
        left_m = float((end - s["p_cmd"][i]) @ d)
        v = float(s["v_plan"][i])
        if left_m > 0 and v > 1e-6:
            extra += max(0.0, left_m / v - stable)
    return float(record.completion_time_s + extra)


def _surface_planes(record, task) -> list[tuple[int, float, float]]:
    """(axis, sign, coordinate) of every surface met: beyond it = sign * (x[axis] - coord) > 0."""
    planes = []
    for r in record.contacts:
        if r.detected and r.true_position_m is not None:
            ax, sign = _axis(task, r.name)
            planes.append((ax, sign, float(r.true_position_m[ax])))
    return planes


def _split_error(ref, p, planes, label: str) -> dict:
    keys = [f"tracking_error_{label}_{k}" for k in ("reachable_m", "unreachable_m", "unreachable_fraction")]
    if ref is None or p is None or not len(p):
        return dict.fromkeys(keys)
    err = np.linalg.norm(ref - p, axis=1)
    beyond = np.zeros(len(err), bool)
    for ax, sign, x0 in planes:
        beyond |= sign * (ref[:, ax] - x0) > REACH_TOL_M
    ok = ~beyond
    return {keys[0]: float(err[ok].mean()) if ok.any() else None,
            keys[1]: float(err[beyond].mean()) if beyond.any() else None,
            keys[2]: float(beyond.mean())}


def _contact_axis_metrics(res, axis: tuple[int, float]) -> dict:
    ax = axis[0]
    err = (abs(float(res.belief_mean_m[ax] - res.true_position_m[ax]))
           if res.detected and res.true_position_m is not None and res.belief_mean_m is not None else None)
    std = float(res.belief_std_m[ax]) if res.belief_std_m is not None else None
    return {"name": res.name, "axis": "xyz"[ax], "prediction_error_axis_m": err, "belief_std_axis_m": std}
