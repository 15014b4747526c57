"""The arrays of tables of a task file: [[segment]], [[contact]] and [[move]], each entry checked
field by field into its dataclass (``task_schema``), every problem recorded in the ``Checker``
under the field's path (``contact[1].guess_m``). ``task_validation`` calls these.
"""

from __future__ import annotations

import dataclasses
import difflib
import math

import numpy as np

from cc_viz.task.checker import MISSING, Checker, as_list, field_defaults, fmt, is_finite, is_number, positive
from cc_viz.task.limits import (
    MAX_AFTER_TRIAL, MAX_BETA, MAX_COORD_M, MAX_IMPACT_CEILING_N, MAX_MOVE_M, MAX_NAME_LEN, MAX_STD_M, MAX_TIMEOUT_S,
    NAME_CHARS, QUAT_NORM_TOL, WORKSPACE_BOX_M,
)
from cc_viz.task.schema import AXES, ControllerSettings, ExpectedContact, Move, Segment

_SEGMENT_KEYS = tuple(f.name for f in dataclasses.fields(Segment))
_CONTACT_KEYS = ("name", "surface", "guess_m", "std_m", "cov_m2", "target_force_n", "approach_velocity_mps",
                 "beta", "measurement_std_m", "process_std_m", "max_impact_force_n", "normal", "press_n")
_MOVE_KEYS = tuple(f.name for f in dataclasses.fields(Move))
MIN_SEGMENT_S = 0.01  # shorter segments have too few control steps to be sampled
MIN_STD_M = 1e-9  # a belief or measurement std below a nanometre is a typo (and its square underflows)


def check_segments(c: Checker, top: dict) -> tuple[list[Segment | None] | None, list]:
    """(segments, contact names): a None segment had a problem; a name is a str, None (the segment
    ends in no contact) or MISSING (unknown: the field had a problem)."""
    raw = top.get("segment", None)
    if raw is None:
        c.add("segment", "missing (required): at least one [[segment]]")
        return None, []
    items = as_list(raw)
    if items is None or not items:
        c.add("segment", f"must be a non-empty array of tables ([[segment]]), got {fmt(raw)}")
        return None, []
    d = field_defaults(Segment)
    return _each_table(c, items, "segment", _SEGMENT_KEYS, lambda tbl, p: _segment(c, tbl, p, d), MISSING)


def _each_table(c: Checker, items: list, section: str, keys, check, bad_name) -> tuple[list, list]:
    """(values, names) of the entries of an array of tables: ``check(table, path)`` gives an
    entry's (value or None, name); an entry that is not a table (or has unknown keys) gives
    (None, bad_name)."""
    out, names = [], []
    for i, item in enumerate(items):
        p = f"{section}[{i}]"
        tbl = c.table(item, p, keys, optional=False)
        value, name = (None, bad_name) if tbl is None else check(tbl, p)
        out.append(value)
        names.append(name)
    return out, names


def _segment(c: Checker, tbl: dict, p: str, d: dict) -> tuple[Segment | None, object]:
    """One [[segment]] table at path p (d: the defaults); (segment or None, its contact name)."""
    pos = c.bounded(p + ".position_m", c.vector(tbl, "position_m", p + ".position_m", 3), -MAX_COORD_M, MAX_COORD_M,
                    "[m]")
    dur = c.number(tbl, "duration_s", p + ".duration_s", MISSING, positive, "> 0 [s]")
    if dur is not None and dur < MIN_SEGMENT_S:
        c.add(p + ".duration_s", f"must be at least {MIN_SEGMENT_S:g} s (ten control steps), got {fmt(dur)}")
        dur = None
    dur = c.bounded(p + ".duration_s", dur, MIN_SEGMENT_S, MAX_TIMEOUT_S, "[s]")
    axes = _force_axes(c, tbl, p + ".force_axes")
    force = c.bounded(p + ".force_n", c.vector(tbl, "force_n", p + ".force_n", 3, d["force_n"]),
                      -MAX_IMPACT_CEILING_N, MAX_IMPACT_CEILING_N, "[N]")
    if axes is not None and force is not None:
        bad = [a for a, f in zip(AXES, force) if f != 0.0 and a not in axes]
        if bad:
            c.add(p + ".force_n", f"{fmt(list(force))} is non-zero on axis {', '.join(bad)} which is not in "
                                  f"force_axes {fmt(list(axes))}")
            force = None
    contact = c.string(tbl, "contact", p + ".contact", default=None)
    bad_contact = contact is None and tbl.get("contact") is not None
    name = MISSING if bad_contact else contact
    release = _names(c, tbl, "release", p + ".release")
    quat = None
    if tbl.get("orientation_wxyz") is not None:
        quat = unit_quaternion(c, c.vector(tbl, "orientation_wxyz", p + ".orientation_wxyz", 4), p + ".orientation_wxyz")
        quat = MISSING if quat is None else quat
    if bad_contact or None in (pos, dur, axes, force, release) or quat is MISSING:
        return None, name
    return Segment(position_m=pos, duration_s=dur, force_axes=axes, force_n=force, contact=contact,
                   release=release, orientation_wxyz=quat), name


def unit_quaternion(c: Checker, q, path: str) -> tuple[float, ...] | None:
    """q (4 numbers or None) as a unit quaternion wxyz, else one problem at path."""
    if q is None:
        return None
    norm = math.sqrt(sum(x * x for x in q))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        c.add(path, f"must be a unit quaternion (wxyz, norm 1 +- {QUAT_NORM_TOL}), got {fmt(list(q))} with norm "
                    f"{norm:.4g}")
        return None
    if abs(norm - 1.0) > 1e-12:  # normalising twice must give the same floats (round trip)
        q = tuple(x / norm for x in q)
    return tuple(q)


def _names(c: Checker, tbl: dict, key: str, path: str) -> tuple[str, ...] | None:
    """A list of contact names (default empty); which contacts they must be is checked with the
    whole task (``task_validation``)."""
    v = tbl.get(key, None)
    if v is None:
        return ()
    items = as_list(v)
    if items is None or not all(isinstance(a, str) for a in items) or len(set(items)) != len(items):
        c.add(path, f"must be a list of distinct contact names, got {fmt(v)}")
        return None
    return tuple(items)


def _force_axes(c: Checker, tbl: dict, path: str) -> tuple[str, ...] | None:
    v = tbl.get("force_axes", None)
    if v is None:
        return ()
    items = as_list(v)
    if items is None or not all(isinstance(a, str) and a in AXES for a in items):
        c.add(path, f"must be a list of axis names from \"x\", \"y\", \"z\", got {fmt(v)}")
        return None
    if len(set(items)) != len(items):
        c.add(path, f"lists an axis twice: {fmt(items)}")
        return None
    return tuple(a for a in AXES if a in items)  # canonical order x, y, z


def check_contacts(c: Checker, top: dict, ctrl: ControllerSettings | None, geoms: dict[str, bool] | None
              ) -> tuple[list[ExpectedContact | None], list[str | None] | None]:
    """(contacts, names): a None contact had a problem; a None name is unknown (bad field).
    names is None when the whole [[contact]] array is unusable."""
    raw = top.get("contact", None)
    if raw is None:
        return [], []
    items = as_list(raw)
    if items is None:
        c.add("contact", f"must be an array of tables ([[contact]]), got {fmt(raw)}")
        return [], None
    d = field_defaults(ExpectedContact)
    return _each_table(c, items, "contact", _CONTACT_KEYS, lambda tbl, p: _contact(c, tbl, p, d, ctrl, geoms), None)


def _contact(c: Checker, tbl: dict, p: str, d: dict, ctrl: ControllerSettings | None,
             geoms: dict[str, bool] | None) -> tuple[ExpectedContact | None, str | None]:
    """One [[contact]] table at path p (d: the defaults); (contact or None, its name)."""
    name = c.name(p + ".name", c.string(tbl, "name", p + ".name"), MAX_NAME_LEN, NAME_CHARS)
    surface = _surface(c, tbl, p, geoms)
    guess = c.vector(tbl, "guess_m", p + ".guess_m", 3)
    if guess is not None:
        (xl, xh), (yl, yh), (zl, zh) = WORKSPACE_BOX_M
        if not all(lo <= g <= hi for g, (lo, hi) in zip(guess, WORKSPACE_BOX_M)):
            c.add(p + ".guess_m", f"{fmt(list(guess))} is outside the workspace box "
                                  f"x in [{xl}, {xh}], y in [{yl}, {yh}], z in [{zl}, {zh}] m")
            guess = None
    std, cov = _covariance(c, tbl, p)
    force = c.number(tbl, "target_force_n", p + ".target_force_n", MISSING,
                     lambda x: 0 < x <= MAX_IMPACT_CEILING_N, f"> 0 and at most {MAX_IMPACT_CEILING_N:g} [N]")
    f_max = None  # optional: absent means the default for the target
    if tbl.get("max_impact_force_n") is not None:
        f_max = c.number(tbl, "max_impact_force_n", p + ".max_impact_force_n", MISSING,
                         lambda x: 0 < x <= MAX_IMPACT_CEILING_N, f"> 0 and at most {MAX_IMPACT_CEILING_N:g} [N]")
        f_max = MISSING if f_max is None else f_max
    if f_max not in (None, MISSING) and force is not None and f_max < force:
        c.add(p + ".max_impact_force_n", f"must be at least target_force_n ({fmt(force)}), got {fmt(f_max)}")
        force = None
    vel = c.number(tbl, "approach_velocity_mps", p + ".approach_velocity_mps", MISSING, positive, "> 0 [m/s]")
    if vel is not None and ctrl is not None and not ctrl.v_min_mps <= vel <= ctrl.v_max_mps:
        c.add(p + ".approach_velocity_mps", f"must lie in the safe range [controller.v_min_mps, "
                                            f"controller.v_max_mps] = [{ctrl.v_min_mps}, {ctrl.v_max_mps}], "
                                            f"got {fmt(vel)}")
        vel = None
    beta = c.number(tbl, "beta", p + ".beta", MISSING, lambda x: 0 < x <= MAX_BETA,
                    f"> 0 and at most {MAX_BETA:g} [m/s per N]")
    r = c.number(tbl, "measurement_std_m", p + ".measurement_std_m", d["measurement_std_m"],
                 lambda x: MIN_STD_M <= x <= MAX_STD_M, f">= {MIN_STD_M:g} and at most {MAX_STD_M:g} [m]")
    q = c.number(tbl, "process_std_m", p + ".process_std_m", d["process_std_m"], lambda x: 0 <= x <= MAX_STD_M,
                 f">= 0 and at most {MAX_STD_M:g} [m]")
    normal = None
    if tbl.get("normal") is not None:
        normal = c.vector(tbl, "normal", p + ".normal", 3)
        if normal is not None and not 0.5 <= float(np.linalg.norm(normal)) <= 2.0:
            c.add(p + ".normal", f"must be a unit vector (length 1; it is normalised), got {fmt(list(normal))}")
            normal = None
        normal = MISSING if normal is None else tuple(float(x) for x in np.asarray(normal) / np.linalg.norm(normal))
    press = None
    if tbl.get("press_n") is not None:
        press = c.number(tbl, "press_n", p + ".press_n", MISSING, lambda x: 0 < x <= MAX_IMPACT_CEILING_N,
                         f"> 0 and at most {MAX_IMPACT_CEILING_N:g} [N]")
        press = MISSING if press is None else press
    if None in (name, surface, guess, cov, force, vel, beta, r, q) or MISSING in (f_max, normal, press):
        return None, name
    return ExpectedContact(name=name, surface=surface, guess_m=guess, cov_m2=cov, target_force_n=force,
                           approach_velocity_mps=vel, beta=beta, measurement_std_m=r, process_std_m=q,
                           std_m=std, max_impact_force_n=f_max, normal=normal, press_n=press), name


def _surface(c: Checker, tbl: dict, p: str, geoms: dict[str, bool] | None) -> str | None:
    """A contact's surface: a colliding geom of the environment file."""
    surface = c.string(tbl, "surface", p + ".surface")
    if surface is None or geoms is None:
        return surface
    if surface not in geoms:
        close = difflib.get_close_matches(surface, list(geoms), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        c.add(p + ".surface", f"no geom {fmt(surface)} in the environment file{hint}; its geoms are {sorted(geoms)}")
        return None
    if not geoms[surface]:
        c.add(p + ".surface", f"geom {fmt(surface)} does not collide (contype = conaffinity = 0), "
                              "so the tool can never touch it")
        return None
    return surface


def _covariance(c: Checker, tbl: dict, p: str) -> tuple[tuple | None, tuple | None]:
    """(std_m or None, cov_m2) from exactly one of std_m / cov_m2; (None, None) on a problem."""
    has_std, has_cov = tbl.get("std_m") is not None, tbl.get("cov_m2") is not None
    if has_std and has_cov:
        c.add(p + ".cov_m2", "give either std_m or cov_m2, not both")
        return None, None
    if not has_std and not has_cov:
        c.add(p + ".std_m", "missing (required): give std_m (3 per-axis standard deviations [m]) "
                            "or cov_m2 (3x3 covariance [m^2])")
        return None, None
    if has_std:
        std = c.vector(tbl, "std_m", p + ".std_m", 3, ok=positive, desc="positive finite")
        if std is not None and min(std) < MIN_STD_M:  # its square would underflow to a singular covariance
            c.add(p + ".std_m", f"must be at least {MIN_STD_M:g} m on every axis, got {fmt(list(std))}")
            std = None
        std = c.bounded(p + ".std_m", std, MIN_STD_M, MAX_STD_M, "[m]")
        if std is None:
            return None, None
        cov = tuple(tuple(s * s if i == j else 0.0 for j in range(3)) for i, s in enumerate(std))
        return std, cov
    raw = tbl["cov_m2"]
    rows = as_list(raw)
    if (rows is None or len(rows) != 3 or any(as_list(r) is None or len(as_list(r)) != 3 for r in rows)
            or not all(is_number(x) and is_finite(x) for r in rows for x in as_list(r))):
        c.add(p + ".cov_m2", f"must be a 3x3 matrix of finite numbers [m^2] (3 rows of 3), got {fmt(raw)}")
        return None, None
    cov = np.array([[float(x) for x in as_list(r)] for r in rows])
    if not np.abs(cov).max() <= MAX_STD_M**2:
        c.add(p + ".cov_m2", f"must be a 3x3 matrix with every entry in [-{MAX_STD_M**2:g}, {MAX_STD_M**2:g}] [m^2], "
                             f"got {fmt(cov.tolist())}")
        return None, None
    if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-15):
        c.add(p + ".cov_m2", f"must be symmetric, got {fmt(cov.tolist())}")
        return None, None
    eig_min = float(np.linalg.eigvalsh(cov).min())
    if eig_min <= 0.0:
        c.add(p + ".cov_m2", f"must be positive definite, got {fmt(cov.tolist())} "
                             f"(smallest eigenvalue {eig_min:.3g})")
        return None, None
    return None, tuple(tuple(r) for r in cov.tolist())


def check_moves(c: Checker, top: dict, geoms: dict[str, bool] | None) -> list[Move]:
    """The [[move]] tables (a problem is recorded; the move is then left out)."""
    raw = top.get("move", None)
    if raw is None:
        return []
    items = as_list(raw)
    if items is None:
        c.add("move", f"must be an array of tables ([[move]]), got {fmt(raw)}")
        return []
    moves, _ = _each_table(c, items, "move", _MOVE_KEYS, lambda tbl, p: (_move(c, tbl, p, geoms), None), None)
    return [m for m in moves if m is not None]


def _move(c: Checker, tbl: dict, p: str, geoms: dict[str, bool] | None) -> Move | None:
    """One [[move]] table at path p (None: it had a problem)."""
    after = c.integer(tbl, "after_trial", p + ".after_trial")
    if after is not None and not 1 <= after <= MAX_AFTER_TRIAL:
        c.add(p + ".after_trial", f"must be an integer >= 1 and at most {MAX_AFTER_TRIAL} (moves happen between trials), "
                                  f"got {after}")
        after = None
    geom = c.string(tbl, "geom", p + ".geom")
    if geom is not None and geoms is not None and geom not in geoms:
        close = difflib.get_close_matches(geom, list(geoms), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        c.add(p + ".geom", f"no geom {fmt(geom)} in the environment file{hint}; its geoms are {sorted(geoms)}")
        geom = None
    shift = c.vector(tbl, "shift_m", p + ".shift_m", 3)
    if shift is not None and not math.sqrt(sum(x * x for x in shift)) <= MAX_MOVE_M:
        c.add(p + ".shift_m", f"must be at most {MAX_MOVE_M:g} m long, got {fmt(list(shift))}")
        shift = None
    return Move(after_trial=after, geom=geom, shift_m=shift) if None not in (after, geom, shift) else None
