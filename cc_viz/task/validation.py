"""Validation of a task given as data (what ``tomllib`` returns): every section and the cross
checks, into a :class:`~cc_viz.task.schema.Task` or one :class:`~cc_viz.task.schema.TaskError`
listing every problem. The arrays of tables ([[segment]], [[contact]], [[move]]) are
``task_tables``'.
"""

from __future__ import annotations

import difflib
import math
import pathlib
from typing import Any, Callable


from cc_viz.model import scene
from cc_viz.model.reach import REACH_TOL, reach_error
from cc_viz.task.checker import MISSING, Checker, field_defaults, fmt
from cc_viz.task.schema import (
    DOWN_WXYZ, MAX_COORD_M, MAX_DAMPING_RATIO, MAX_DEBOUNCE_S, MAX_ENCODER_NOISE_RAD, MAX_FT_NOISE_N,
    MAX_IMPACT_CEILING_N, MAX_NAME_LEN, MAX_SEED, MAX_SPEED_MPS, MAX_STABLE_CONTACT_S, MAX_STIFFNESS, MAX_TIMEOUT_S,
    MAX_TRANSITION_S, NAME_CHARS, ControllerSettings, Noise, Task, TaskError,
)
from cc_viz.planning.plan import HOLD_M
from cc_viz.task.tables import check_contacts, check_moves, check_segments, unit_quaternion

TOP_KEYS = ("name", "environment", "seed", "start_position_m", "orientation_wxyz", "noise", "controller",
             "segment", "contact", "move")


def build(data: Any, label: str, task_file: pathlib.Path | None) -> Task:
    c = Checker()
    top = c.table(data, "", TOP_KEYS, optional=False)
    if top is None:
        if not c.problems:
            c.add("", "the task is empty")
        raise TaskError(label, c.problems)

    name = c.name("name", c.string(top, "name", "name"), MAX_NAME_LEN, NAME_CHARS)
    env_name = c.string(top, "environment", "environment")
    seed = c.bounded("seed", c.integer(top, "seed", "seed", default=0), 0, MAX_SEED)
    start = c.bounded("start_position_m", c.vector(top, "start_position_m", "start_position_m", 3),
                      -MAX_COORD_M, MAX_COORD_M, "[m]")
    quat = _orientation(c, top)

    noise = _section(c, top, "noise", Noise, {
        "ft_force_n": (lambda x: 0 <= x <= MAX_FT_NOISE_N, f">= 0 and at most {MAX_FT_NOISE_N:g} [N]"),
        "encoder_rad": (lambda x: 0 <= x <= MAX_ENCODER_NOISE_RAD, f">= 0 and at most {MAX_ENCODER_NOISE_RAD:g} [rad]"),
    })
    ctrl = _controller(c, top)

    env_path, geoms = _environment(c, env_name, task_file)
    segments, seg_names = check_segments(c, top)
    contacts, contact_names = check_contacts(c, top, ctrl, geoms)
    _cross_check(c, segments, seg_names, contact_names, ctrl)
    moves = check_moves(c, top, geoms)
    if quat is not None:
        points, q = [("start_position_m", start, quat)], quat
        for i, s in enumerate(segments or []):
            prev = points[-1][1]
            if s is not None and s.orientation_wxyz is not None and s.orientation_wxyz != q and prev is not None \
                    and math.dist(prev, s.position_m) <= HOLD_M:
                c.add(f"segment[{i}].orientation_wxyz", "a segment that does not move (a hold) cannot turn the tool: "
                                                        "the tool turns with the path position; give the turn to a "
                                                        "segment that moves")
            q = s.orientation_wxyz if s is not None and s.orientation_wxyz is not None else q
            points.append((f"segment[{i}].position_m", s.position_m if s else None, q))
        _check_reach(c, points)

    if c.problems:
        raise TaskError(label, c.problems)
    return Task(
        name=name, environment=env_name, environment_path=env_path, seed=seed, start_position_m=start,
        orientation_wxyz=quat, noise=noise, controller=ctrl, segments=tuple(segments), contacts=tuple(contacts),
        moves=tuple(moves), source=str(task_file) if task_file is not None else label,
    )


def _orientation(c: Checker, top: dict) -> tuple[float, ...] | None:
    return unit_quaternion(c, c.vector(top, "orientation_wxyz", "orientation_wxyz", 4, default=DOWN_WXYZ),
                           "orientation_wxyz")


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


VELOCITY_RULES = ("auto", "eq4")
"""controller.velocity_rule: the force-velocity fit once trusted, else Eq. 4 | Eq. 4 only."""


def _controller(c: Checker, top: dict) -> ControllerSettings | None:
    d = field_defaults(ControllerSettings)
    tbl = c.table(top.get("controller", MISSING), "controller", tuple(d), optional=True)
    if tbl is None:
        return None
    p = "controller."
    stiffness, stiffness_desc = (lambda x: x > 0), "positive finite (N/m x3, Nm/rad x3)"
    damping, damping_desc = (lambda x: 0 < x <= MAX_DAMPING_RATIO), f"> 0 and at most {MAX_DAMPING_RATIO:g}"
    speed, speed_desc = (lambda x: 0 < x <= MAX_SPEED_MPS), f"> 0 and at most {MAX_SPEED_MPS:g} [m/s]"
    v = {
        "stiffness": c.vector(tbl, "stiffness", p + "stiffness", 6, d["stiffness"], stiffness, stiffness_desc),
        "damping_ratio": c.number(tbl, "damping_ratio", p + "damping_ratio", d["damping_ratio"], damping, damping_desc),
        "transition_stiffness": c.vector(tbl, "transition_stiffness", p + "transition_stiffness", 6,
                                         d["transition_stiffness"], stiffness, stiffness_desc),
        "transition_damping_ratio": c.number(tbl, "transition_damping_ratio", p + "transition_damping_ratio",
                                             d["transition_damping_ratio"], damping, damping_desc),
        "transition_time_s": c.number(tbl, "transition_time_s", p + "transition_time_s", d["transition_time_s"],
                                      lambda x: 0 < x <= MAX_TRANSITION_S, f"> 0 and at most {MAX_TRANSITION_S:g} [s]"),
        "confidence": c.number(tbl, "confidence", p + "confidence", d["confidence"], lambda x: 0 < x < 1,
                               "strictly between 0 and 1"),
        "contact_threshold_n": c.number(tbl, "contact_threshold_n", p + "contact_threshold_n",
                                        d["contact_threshold_n"], lambda x: 0 < x <= MAX_IMPACT_CEILING_N,
                                        f"> 0 and at most {MAX_IMPACT_CEILING_N:g} [N]"),
        "debounce_s": c.number(tbl, "debounce_s", p + "debounce_s", d["debounce_s"],
                               lambda x: 0 <= x <= MAX_DEBOUNCE_S, f">= 0 and at most {MAX_DEBOUNCE_S:g} [s]"),
        "timeout_s": c.number(tbl, "timeout_s", p + "timeout_s", d["timeout_s"], lambda x: 0 < x <= MAX_TIMEOUT_S,
                              f"> 0 and at most {MAX_TIMEOUT_S:g} [s]"),
        "v_min_mps": c.number(tbl, "v_min_mps", p + "v_min_mps", d["v_min_mps"], speed, speed_desc),
        "v_max_mps": c.number(tbl, "v_max_mps", p + "v_max_mps", d["v_max_mps"], speed, speed_desc),
        "stable_contact_s": c.number(tbl, "stable_contact_s", p + "stable_contact_s", d["stable_contact_s"],
                                     lambda x: 0 < x <= MAX_STABLE_CONTACT_S,
                                     f"> 0 and at most {MAX_STABLE_CONTACT_S:g} [s]"),
    }
    rule = tbl.get("velocity_rule", d["velocity_rule"])
    if rule not in VELOCITY_RULES:
        c.add(p + "velocity_rule", f"must be one of {', '.join(repr(r) for r in VELOCITY_RULES)} "
                                   f"(auto: the force-velocity fit once trusted, else Eq. 4; eq4: Eq. 4 only), got {fmt(rule)}")
        rule = None
    v["velocity_rule"] = rule
    cap = tbl.get("cap_at_path_speed", d["cap_at_path_speed"])
    if not isinstance(cap, bool):
        c.add(p + "cap_at_path_speed", f"must be true or false, got {fmt(cap)}")
        cap = None
    v["cap_at_path_speed"] = cap
    for key in ("stiffness", "transition_stiffness"):
        v[key] = c.bounded(p + key, v[key], 0, MAX_STIFFNESS, "(N/m x3, Nm/rad x3)")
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
    released: set[str] = set()
    for i, seg in enumerate(segments or []):  # a release breaks a contact an earlier segment made
        for name in (seg.release if seg is not None else ()):
            if named_by.get(name, i) >= i or name in released:
                c.add(f"segment[{i}].release", f"{fmt(name)} is not a contact an earlier segment ends in (made "
                                               f"and not yet released); made before: "
                                               f"{[n for n, j in named_by.items() if j < i and n not in released]}")
            released.add(name)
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


def _check_reach(c: Checker, points: list[tuple[str, tuple | None, tuple[float, ...]]]) -> None:
    for path, p, quat in points:
        if p is None:
            continue
        err = reach_error(p, quat)
        if not err < REACH_TOL:
            c.add(path, f"{fmt(list(p))} is outside the Panda's reachable workspace with the tool at "
                        f"orientation_wxyz {fmt(list(quat))} (inverse kinematics error {err:.3g} >= {REACH_TOL:g})")
