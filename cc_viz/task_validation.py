"""Validation of a task given as data (what ``tomllib`` returns): every section and the cross
checks, into a :class:`~cc_viz.task_schema.Task` or one :class:`~cc_viz.task_schema.TaskError`
listing every problem.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import pathlib
from typing import Any, Callable

import numpy as np

from cc_viz import scene
from cc_viz.reach import reach_error
from cc_viz.task_checker import (
    MISSING, Checker, as_list, field_defaults, fmt, is_finite, is_number, nonnegative, positive,
)
from cc_viz.task_schema import (
    AXES, DOWN_WXYZ, MAX_IMPACT_CEILING_N, MAX_MOVE_M, MAX_TIMEOUT_S, MAX_TRANSITION_S, QUAT_NORM_TOL, REACH_TOL,
    WORKSPACE_BOX_M, ControllerSettings, ExpectedContact, Move, Noise, Segment, Task, TaskError,
)

TOP_KEYS = ("name", "environment", "seed", "start_position_m", "orientation_wxyz", "noise", "controller",
             "segment", "contact", "move")
_SEGMENT_KEYS = tuple(f.name for f in dataclasses.fields(Segment))
_CONTACT_KEYS = ("name", "surface", "guess_m", "std_m", "cov_m2", "target_force_n", "approach_velocity_mps",
                 "beta", "measurement_std_m", "process_std_m", "max_impact_force_n")
_MOVE_KEYS = tuple(f.name for f in dataclasses.fields(Move))
MIN_SEGMENT_S = 0.01  # shorter segments have too few control steps to be sampled
MIN_STD_M = 1e-9  # a belief or measurement std below a nanometre is a typo (and its square underflows)



def build(data: Any, label: str, task_file: pathlib.Path | None) -> Task:
    c = Checker()
    top = c.table(data, "", TOP_KEYS, optional=False)
    if top is None:
        if not c.problems:
            c.add("", "the task is empty")
        raise TaskError(label, c.problems)

    name = c.string(top, "name", "name")
    env_name = c.string(top, "environment", "environment")
    seed = c.integer(top, "seed", "seed", default=0)
    start = c.vector(top, "start_position_m", "start_position_m", 3)
    quat = _orientation(c, top)

    noise = _section(c, top, "noise", Noise, {
        "ft_force_n": (nonnegative, ">= 0 [N]"),
        "encoder_rad": (nonnegative, ">= 0 [rad]"),
    })
    ctrl = _controller(c, top)

    env_path, geoms = _environment(c, env_name, task_file)
    segments, seg_names = _segments(c, top)
    contacts, contact_names = _contacts(c, top, ctrl, geoms)
    _cross_check(c, segments, seg_names, contact_names, ctrl)
    moves = _moves(c, top, geoms)
    if quat is not None:
        points = [("start_position_m", start)] + [
            (f"segment[{i}].position_m", s.position_m if s else None) for i, s in enumerate(segments or [])]
        _check_reach(c, points, quat)

    if c.problems:
        raise TaskError(label, c.problems)
    return Task(
        name=name, environment=env_name, environment_path=env_path, seed=seed, start_position_m=start,
        orientation_wxyz=quat, noise=noise, controller=ctrl, segments=tuple(segments), contacts=tuple(contacts),
        moves=tuple(moves), source=str(task_file) if task_file is not None else label,
    )


def _orientation(c: Checker, top: dict) -> tuple[float, ...] | None:
    q = c.vector(top, "orientation_wxyz", "orientation_wxyz", 4, default=DOWN_WXYZ)
    if q is None:
        return None
    norm = math.sqrt(sum(x * x for x in q))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        c.add("orientation_wxyz", f"must be a unit quaternion (wxyz, norm 1 +- {QUAT_NORM_TOL}), "
                                  f"got {fmt(list(q))} with norm {norm:.4g}")
        return None
    if abs(norm - 1.0) > 1e-12:  # normalising twice must give the same floats (round trip)
        q = tuple(x / norm for x in q)
    return q


def _section(c: Checker, top: dict, key: str, cls, rules: dict[str, tuple[Callable, str]]):
    """A flat table of scalars with defaults (all optional)."""
    defaults = field_defaults(cls)
    tbl = c.table(top.get(key, MISSING), key, tuple(defaults), optional=True)
    if tbl is None:
        return None
    values, ok = {}, True
    for name, (rule, desc) in rules.items():
        v = c.number(tbl, name, f"{key}.{name}", defaults[name], rule, desc)
        ok &= v is not None
        values[name] = v
    return cls(**values) if ok else None


def _controller(c: Checker, top: dict) -> ControllerSettings | None:
    d = field_defaults(ControllerSettings)
    tbl = c.table(top.get("controller", MISSING), "controller", tuple(d), optional=True)
    if tbl is None:
        return None
    p = "controller."
    v = {
        "stiffness": c.vector(tbl, "stiffness", p + "stiffness", 6, d["stiffness"], positive,
                              "positive finite (N/m x3, Nm/rad x3)"),
        "damping_ratio": c.number(tbl, "damping_ratio", p + "damping_ratio", d["damping_ratio"], positive, "> 0"),
        "transition_stiffness": c.vector(tbl, "transition_stiffness", p + "transition_stiffness", 6,
                                         d["transition_stiffness"], positive, "positive finite (N/m x3, Nm/rad x3)"),
        "transition_damping_ratio": c.number(tbl, "transition_damping_ratio", p + "transition_damping_ratio",
                                             d["transition_damping_ratio"], positive, "> 0"),
        "transition_time_s": c.number(tbl, "transition_time_s", p + "transition_time_s", d["transition_time_s"],
                                      lambda x: 0 < x <= MAX_TRANSITION_S, f"> 0 and at most {MAX_TRANSITION_S:g} [s]"),
        "confidence": c.number(tbl, "confidence", p + "confidence", d["confidence"], lambda x: 0 < x < 1,
                               "strictly between 0 and 1"),
        "contact_threshold_n": c.number(tbl, "contact_threshold_n", p + "contact_threshold_n",
                                        d["contact_threshold_n"], positive, "> 0 [N]"),
        "debounce_s": c.number(tbl, "debounce_s", p + "debounce_s", d["debounce_s"], nonnegative, ">= 0 [s]"),
        "timeout_s": c.number(tbl, "timeout_s", p + "timeout_s", d["timeout_s"], lambda x: 0 < x <= MAX_TIMEOUT_S,
                              f"> 0 and at most {MAX_TIMEOUT_S:g} [s]"),
        "v_min_mps": c.number(tbl, "v_min_mps", p + "v_min_mps", d["v_min_mps"], positive, "> 0 [m/s]"),
        "v_max_mps": c.number(tbl, "v_max_mps", p + "v_max_mps", d["v_max_mps"], positive, "> 0 [m/s]"),
        "stable_contact_s": c.number(tbl, "stable_contact_s", p + "stable_contact_s", d["stable_contact_s"],
                                     positive, "> 0 [s]"),
    }
    if v["v_min_mps"] is not None and v["v_max_mps"] is not None and not v["v_min_mps"] < v["v_max_mps"]:
        c.add(p + "v_max_mps", f"must be greater than controller.v_min_mps ({fmt(v['v_min_mps'])}), "
                               f"got {fmt(v['v_max_mps'])}")
        return None
    if any(x is None for x in v.values()):
        return None
    return ControllerSettings(**v)


def _environment(c: Checker, env_name: str | None, task_file: pathlib.Path | None
                 ) -> tuple[pathlib.Path | None, dict[str, bool] | None]:
    """Resolve the environment file and read its geoms: name -> collides?"""
    if env_name is None:
        return None, None
    try:
        path = scene.resolve_env_path(env_name, relative_to=task_file).resolve()
    except scene.SceneError:
        where = [str(task_file.parent)] if task_file is not None else []
        where.append(str(scene.SCENES_DIR))
        c.add("environment", f"file {fmt(env_name)} not found (looked as given and in {', '.join(where)})")
        return None, None
    try:
        geoms = _env_geoms(str(path), path.stat().st_mtime_ns)
    except ValueError as e:
        c.add("environment", f"{path.name} is not a valid MJCF file: {e}")
        return path, None
    return path, geoms


_GEOM_CACHE: dict[tuple[str, int], dict[str, bool]] = {}


def _env_geoms(path: str, mtime_ns: int) -> dict[str, bool]:
    """Named geoms of an MJCF file -> whether they can collide (contype or conaffinity set)."""
    key = (path, mtime_ns)
    if key not in _GEOM_CACHE:
        import mujoco  # parsing only; the math of this module does not need MuJoCo

        try:
            spec = mujoco.MjSpec.from_file(path)
        except Exception as e:  # MuJoCo raises ValueError (sometimes FatalError) on bad files
            raise ValueError(str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__) from None
        _GEOM_CACHE[key] = {g.name: bool(g.contype or g.conaffinity) for g in spec.geoms if g.name}
    return _GEOM_CACHE[key]


def _segments(c: Checker, top: dict) -> tuple[list[Segment | None] | None, list]:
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
    out: list[Segment | None] = []
    names: list = []
    for i, item in enumerate(items):
        p = f"segment[{i}]"
        tbl = c.table(item, p, _SEGMENT_KEYS, optional=False)
        if tbl is None:
            out.append(None)
            names.append(MISSING)
            continue
        pos = c.vector(tbl, "position_m", p + ".position_m", 3)
        dur = c.number(tbl, "duration_s", p + ".duration_s", MISSING, positive, "> 0 [s]")
        if dur is not None and dur < MIN_SEGMENT_S:
            c.add(p + ".duration_s", f"must be at least {MIN_SEGMENT_S:g} s (ten control steps), got {fmt(dur)}")
            dur = None
        axes = _force_axes(c, tbl, p + ".force_axes")
        force = c.vector(tbl, "force_n", p + ".force_n", 3, d["force_n"])
        if axes is not None and force is not None:
            bad = [a for a, f in zip(AXES, force) if f != 0.0 and a not in axes]
            if bad:
                c.add(p + ".force_n", f"{fmt(list(force))} is non-zero on axis {', '.join(bad)} which is not in "
                                      f"force_axes {fmt(list(axes))}")
                force = None
        contact = c.string(tbl, "contact", p + ".contact", default=None)
        bad_contact = contact is None and tbl.get("contact") is not None
        names.append(MISSING if bad_contact else contact)
        if bad_contact or None in (pos, dur, axes, force):
            out.append(None)
            continue
        out.append(Segment(position_m=pos, duration_s=dur, force_axes=axes, force_n=force, contact=contact))
    return out, names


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


def _contacts(c: Checker, top: dict, ctrl: ControllerSettings | None, geoms: dict[str, bool] | None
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
    out: list[ExpectedContact | None] = []
    names: list[str | None] = []
    for i, item in enumerate(items):
        p = f"contact[{i}]"
        tbl = c.table(item, p, _CONTACT_KEYS, optional=False)
        if tbl is None:
            out.append(None)
            names.append(None)
            continue
        name = c.string(tbl, "name", p + ".name")
        names.append(name)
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
        beta = c.number(tbl, "beta", p + ".beta", MISSING, positive, "> 0 [m/s per N]")
        r = c.number(tbl, "measurement_std_m", p + ".measurement_std_m", d["measurement_std_m"],
                     lambda x: x >= MIN_STD_M, f">= {MIN_STD_M:g} [m]")
        q = c.number(tbl, "process_std_m", p + ".process_std_m", d["process_std_m"], nonnegative, ">= 0 [m]")
        if None in (name, surface, guess, cov, force, vel, beta, r, q) or f_max is MISSING:
            out.append(None)
            continue
        out.append(ExpectedContact(name=name, surface=surface, guess_m=guess, cov_m2=cov, target_force_n=force,
                                   approach_velocity_mps=vel, beta=beta, measurement_std_m=r, process_std_m=q,
                                   std_m=std, max_impact_force_n=f_max))
    return out, names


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
    if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-15):
        c.add(p + ".cov_m2", f"must be symmetric, got {fmt(cov.tolist())}")
        return None, None
    eig_min = float(np.linalg.eigvalsh(cov).min())
    if eig_min <= 0.0:
        c.add(p + ".cov_m2", f"must be positive definite, got {fmt(cov.tolist())} "
                             f"(smallest eigenvalue {eig_min:.3g})")
        return None, None
    return None, tuple(tuple(r) for r in cov.tolist())


def _moves(c: Checker, top: dict, geoms: dict[str, bool] | None) -> list[Move]:
    """The [[move]] tables (a problem is recorded; the move is then left out)."""
    raw = top.get("move", None)
    if raw is None:
        return []
    items = as_list(raw)
    if items is None:
        c.add("move", f"must be an array of tables ([[move]]), got {fmt(raw)}")
        return []
    out = []
    for i, item in enumerate(items):
        p = f"move[{i}]"
        tbl = c.table(item, p, _MOVE_KEYS, optional=False)
        if tbl is None:
            continue
        after = c.integer(tbl, "after_trial", p + ".after_trial")
        if after is not None and after < 1:
            c.add(p + ".after_trial", f"must be an integer >= 1 (moves happen between trials), got {after}")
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
        if None not in (after, geom, shift):
            out.append(Move(after_trial=after, geom=geom, shift_m=shift))
    return out


def _cross_check(c: Checker, segments: list | None, seg_names: list, contact_names: list | None,
                 ctrl: ControllerSettings | None) -> None:
    """Contact names unique; segments' contacts defined; each contact ends exactly one segment.

    A check is skipped when a field it depends on already had a problem (no knock-on errors).
    """
    defined: dict[str, int] = {}
    for i, name in enumerate(contact_names or []):
        if name is None:
            continue
        if name in defined:
            c.add(f"contact[{i}].name", f"duplicate name {fmt(name)} (also contact[{defined[name]}])")
        else:
            defined[name] = i
    all_contacts_known = contact_names is not None and None not in contact_names
    named_by: dict[str, int] = {}
    hinted: set[str] = set()  # contacts a misspelt segment contact probably meant
    for i, name in enumerate(seg_names):
        if name is None or name is MISSING:
            continue
        if name in named_by:
            c.add(f"segment[{i}].contact", f"contact {fmt(name)} already ends segment[{named_by[name]}]; "
                                           "each contact ends exactly one segment")
            continue
        named_by[name] = i
        if name not in defined and all_contacts_known:
            close = difflib.get_close_matches(name, list(defined), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            hinted.update(close)
            c.add(f"segment[{i}].contact", f"no [[contact]] named {fmt(name)}{hint}; defined: {list(defined)}")
    if segments is not None and MISSING not in seg_names:
        for name, i in defined.items():
            if name not in named_by and name not in hinted:
                c.add(f"contact[{i}].name", f"contact {fmt(name)} is not named by any segment's contact field "
                                            "(the segment expected to end in it)")
    if ctrl is not None and segments is not None and None not in segments:
        total = sum(s.duration_s for s in segments)
        if ctrl.timeout_s <= total:
            c.add("controller.timeout_s", f"must exceed the nominal duration of the trajectory ({total:g} s), "
                                          f"got {fmt(ctrl.timeout_s)}")


def _check_reach(c: Checker, points: list[tuple[str, tuple | None]], quat: tuple[float, ...]) -> None:
    for path, p in points:
        if p is None:
            continue
        err = reach_error(p, quat)
        if not err < REACH_TOL:
            c.add(path, f"{fmt(list(p))} is outside the Panda's reachable workspace with the tool at "
                        f"orientation_wxyz {fmt(list(quat))} (inverse kinematics error {err:.3g} >= {REACH_TOL:g})")
