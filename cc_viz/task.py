"""Task files (scenes/*.toml): the target trajectory P, the expected contacts, and every setting.

A task file is TOML, read with :mod:`tomllib` into a frozen :class:`Task`. Every field is
validated; a file with problems raises one :class:`TaskError` whose message has one line per
problem, each naming the file and the field path, e.g.::

    zigzag.toml: contact[1].std_m: must be 3 positive finite numbers, got [0.1, -1, 0.1]
    zigzag.toml: controller.stifness: unknown field (did you mean 'stiffness'?)

Field paths index arrays of tables from 0 (``segment[0]`` is the first ``[[segment]]``).

Schema (units in names; positions in the world frame [m]; the robot base is at the origin, the
table top at z = 0; the end-effector point is the centre of the tool-tip sphere, radius
``robot.TIP_RADIUS_M``, so it is at z = 0.015 when touching the table). The built-in files in
scenes/ list every field with its default and meaning as comments; the defaults themselves live in
the dataclasses below (:class:`Noise`, :class:`ControllerSettings`, :class:`Segment`,
:class:`ExpectedContact`), which are the single source of truth.

- top level: ``name``, ``environment`` (MJCF file, resolved relative to the task file, then
  scenes/), ``seed`` (int >= 0, default 0), ``start_position_m`` (3), ``orientation_wxyz``
  (4, default [0, 1, 0, 0] = tool pointing straight down, R = diag(1, -1, -1); normalised).
- ``[noise]``, ``[controller]``: see :class:`Noise`, :class:`ControllerSettings`.
- ``[[segment]]`` (>= 1): see :class:`Segment`.
- ``[[contact]]`` (>= 0): see :class:`ExpectedContact`; give ``std_m`` or ``cov_m2``, not both.
  Every contact is named by exactly one segment's ``contact`` and every segment's ``contact``
  names a defined contact.
- ``[[move]]`` (>= 0): see :class:`Move`: a scheduled change of the simulated world (a geom shifted
  between trials); the framework is not told.

Cross checks: the start and every segment end point must be reachable by the Panda with the tool
at ``orientation_wxyz`` (inverse kinematics, pose error < 1e-4; one solve per distinct point,
cached for the process); contact guesses must lie inside :data:`WORKSPACE_BOX_M`; each contact's
``surface`` must be a colliding geom of the environment file; approach velocities must lie in
[v_min_mps, v_max_mps]; ``timeout_s`` must exceed the nominal duration of P.

Public API: :func:`load_task`, :func:`builtin_tasks`, :func:`task_from_dict`, :class:`Task`
(:meth:`Task.to_dict` round-trips through :func:`task_from_dict`), :class:`TaskError`.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import pathlib
import threading
import tomllib
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from cc_viz import controller, prediction, scene, trajectory

__all__ = [
    "AXES",
    "ControllerSettings",
    "ExpectedContact",
    "Move",
    "Noise",
    "REACH_TOL",
    "Segment",
    "Task",
    "TaskError",
    "WORKSPACE_BOX_M",
    "builtin_tasks",
    "load_task",
    "reach_error",
    "task_from_dict",
]

#: Names of the translational world axes that can be put under force control.
AXES = ("x", "y", "z")
#: Box that contact guesses must lie in, world frame [m]: ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi)).
WORKSPACE_BOX_M = ((-0.2, 1.0), (-0.8, 0.8), (-0.1, 1.0))
#: A pose is reachable when inverse kinematics gets its error (position [m] + rotation [rad])
#: below this.
REACH_TOL = 1e-4
MAX_TRANSITION_S = 10.0  # T: the velocity change and blend; longer windows make no sense and cost memory
MAX_TIMEOUT_S = 600.0  # simulated seconds per trial: bounds the trajectory and every trial's memory
#: Hard ceiling of any impact force [N]: no target and no contact's max_impact_force_n above it
#: (a Panda's collision reflex trips at a few tens of N; more than this is a crash, not a contact).
MAX_IMPACT_CEILING_N = 50.0


def default_max_impact_n(target_force_n: float) -> float:
    """A contact's default maximum impact force [N]: twice its target, at least 5 N above it,
    never above the ceiling."""
    return min(MAX_IMPACT_CEILING_N, max(2.0 * target_force_n, target_force_n + 5.0))
#: A quaternion is accepted (and normalised) when its norm is within this of 1.
QUAT_NORM_TOL = 0.01
#: Default tool orientation: pointing straight down, R = diag(1, -1, -1) (wxyz).
DOWN_WXYZ = (0.0, 1.0, 0.0, 0.0)


class TaskError(ValueError):
    """A task that cannot be used. ``str(err)`` has one line per problem: ``file: field: what``.

    Attributes:
        source: the file name (or the label given to :func:`task_from_dict`).
        problems: ``(field_path, message)`` pairs, in file order; field_path may be "" for a
            problem with the file as a whole.
    """

    def __init__(self, source: str, problems: list[tuple[str, str]]):
        self.source = source
        self.problems = list(problems)
        lines = [f"{source}: {p}: {m}" if p else f"{source}: {m}" for p, m in self.problems]
        super().__init__("\n".join(lines))


# ----------------------------------------------------------------------------- the dataclasses
@dataclass(frozen=True)
class Noise:
    """Sensor noise, drawn from the task's seed.

    Attributes:
        ft_force_n: standard deviation of the wrist F/T sensor's force noise [N], >= 0.
        encoder_rad: standard deviation of the joint encoder noise [rad], >= 0.
    """

    ft_force_n: float = 0.3
    encoder_rad: float = 2e-5


@dataclass(frozen=True)
class ControllerSettings:
    """Controller, detection and safety settings.

    Attributes:
        stiffness: (6,) default controller stiffness [N/m x3, Nm/rad x3], > 0.
        damping_ratio: default controller damping ratio, > 0.
        transition_stiffness: (6,) low-gain transition controller stiffness [N/m x3, Nm/rad x3].
        transition_damping_ratio: transition controller damping ratio, > 0.
        transition_time_s: T, the blend and velocity-change window [s], > 0.
        confidence: probability mass of the anticipated-contact region, strictly in (0, 1).
        contact_threshold_n: bias-corrected force above which a contact is detected [N], > 0.
        debounce_s: how long the force must stay above the threshold [s], >= 0.
        timeout_s: a trial that runs longer than this (simulated time) ends as timed out [s].
        v_min_mps, v_max_mps: the safe approach-velocity range [m/s], 0 < v_min < v_max.
        stable_contact_s: time in contact before blending back to the default controller [s].
    """

    stiffness: tuple[float, ...] = controller.Impedance().stiffness
    damping_ratio: float = controller.Impedance().damping_ratio
    transition_stiffness: tuple[float, ...] = controller.TRANSITION_IMPEDANCE.stiffness
    transition_damping_ratio: float = controller.TRANSITION_IMPEDANCE.damping_ratio
    transition_time_s: float = 0.4
    confidence: float = 0.95
    contact_threshold_n: float = 3.0
    debounce_s: float = 0.004
    timeout_s: float = 30.0
    v_min_mps: float = 0.005
    v_max_mps: float = 0.25
    stable_contact_s: float = 0.15


@dataclass(frozen=True)
class Segment:
    """One minimum-jerk segment of the target trajectory P.

    Attributes:
        position_m: (3,) the segment's end point, world frame [m]. A segment meant to end in
            contact ends a little beyond the surface (P knows nothing of contacts).
        duration_s: nominal duration [s], > 0.
        force_axes: world axes ("x", "y", "z") under force control during this segment.
        force_n: (3,) force the tool applies ON the environment along the force axes [N], world
            frame (e.g. (0, 0, -5) presses down on the table); 0 on the other axes.
        contact: name of the expected contact this segment ends in, or None.
    """

    position_m: tuple[float, float, float]
    duration_s: float
    force_axes: tuple[str, ...] = ()
    force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    contact: str | None = None

    @property
    def force_mask(self) -> tuple[bool, bool, bool]:
        """(3,) bools: which world axes x, y, z are under force control."""
        return tuple(a in self.force_axes for a in AXES)


@dataclass(frozen=True)
class ExpectedContact:
    """An expected contact: the initial belief about where it is and how to approach it.

    Attributes:
        name: unique name, referenced by exactly one segment's ``contact``.
        surface: the environment geom the tool should hit.
        guess_m: (3,) initial belief mean: the end-effector position at contact [m].
        cov_m2: (3, 3) initial belief covariance [m^2], symmetric positive definite (always set;
            diag(std_m^2) when the file gave ``std_m``).
        target_force_n: desired impact force F_d [N], > 0.
        approach_velocity_mps: initial approach velocity [m/s], in [v_min_mps, v_max_mps].
        beta: learning rate of the approach-velocity update [m/s per N], > 0.
        measurement_std_m: Kalman measurement noise floor (encoders, kinematics) [m], > 0; each
            detection adds its own uncertainty (``learning.measurement_std``).
        process_std_m: Kalman process noise per trial, Q = std^2 I [m], >= 0: how far the contact
            may move between trials; keeps the belief from collapsing so a moved surface is found.
        max_impact_force_n: no approach velocity whose predicted impact exceeds this is used [N],
            in [target_force_n, MAX_IMPACT_CEILING_N] (default ``default_max_impact_n``).
        std_m: (3,) the per-axis standard deviation [m] if the file gave one, else None.
    """

    name: str
    surface: str
    guess_m: tuple[float, float, float]
    cov_m2: tuple[tuple[float, float, float], ...]
    target_force_n: float
    approach_velocity_mps: float
    beta: float
    measurement_std_m: float = 0.001
    process_std_m: float = 0.003
    std_m: tuple[float, float, float] | None = None
    max_impact_force_n: float | None = None

    @property
    def impact_limit_n(self) -> float:
        """The maximum impact force [N] (the file's, else the default for the target)."""
        return self.max_impact_force_n if self.max_impact_force_n is not None else default_max_impact_n(
            self.target_force_n)

    def belief(self) -> prediction.Belief:
        """The initial belief (mean, covariance)."""
        return prediction.Belief(np.array(self.guess_m), np.array(self.cov_m2))

    def make_filter(self) -> prediction.ContactFilter:
        """A fresh Kalman filter at the initial belief, with Q and R from this contact."""
        return prediction.ContactFilter(
            np.array(self.guess_m), cov=np.array(self.cov_m2),
            Q=self.process_std_m**2 * np.eye(3), R=self.measurement_std_m**2 * np.eye(3),
        )


@dataclass(frozen=True)
class Move:
    """A scheduled move of an environment geom: the world changes between two trials.

    Only the simulated world moves (the experiment shifts the geom and recompiles the scene); the
    framework is not told, so it must notice from its own detections.

    Attributes:
        after_trial: the geom moves after this many trials, before the next one (int >= 1).
        geom: the environment geom to move.
        shift_m: (3,) its displacement, world frame [m] (each move adds to earlier ones).
    """

    after_trial: int
    geom: str
    shift_m: tuple[float, float, float]


MAX_MOVE_M = 0.5  # a scheduled move longer than this is surely a typo


@dataclass(frozen=True)
class Task:
    """A validated task. Build it with :func:`load_task` or :func:`task_from_dict`.

    (``dataclasses.replace`` on a Task skips validation: edit ``to_dict()`` and call
    :func:`task_from_dict` instead.)

    Attributes:
        name: human-readable name.
        environment: the environment file name as written in the task (not compared).
        environment_path: the resolved, absolute environment file path.
        seed: random seed (sensor noise), >= 0.
        start_position_m: (3,) where the tool starts, at rest, world frame [m].
        orientation_wxyz: (4,) the tool orientation for the whole task, unit quaternion wxyz.
        noise: sensor noise settings.
        controller: controller, detection and safety settings.
        segments: the segments of P, in order (at least one).
        contacts: the expected contacts, in file order.
        moves: scheduled moves of environment geoms between trials (:class:`Move`), file order.
        source: the task file's path, or the label given to :func:`task_from_dict` (not compared).
    """

    name: str
    environment: str = field(compare=False)
    environment_path: pathlib.Path
    seed: int
    start_position_m: tuple[float, float, float]
    orientation_wxyz: tuple[float, float, float, float]
    noise: Noise
    controller: ControllerSettings
    segments: tuple[Segment, ...]
    contacts: tuple[ExpectedContact, ...]
    moves: tuple[Move, ...] = ()
    source: str = field(default="<task>", compare=False)

    # ------------------------------------------------------------------ convenience
    @property
    def lam(self) -> float:
        """Region scale lambda = chi-square ppf of the confidence, 3 DOF (paper Eq. 5)."""
        return prediction.confidence_to_lambda(self.controller.confidence)

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) tool rotation matrix, world frame, from ``orientation_wxyz``."""
        return _quat_to_matrix(self.orientation_wxyz)

    @property
    def duration_s(self) -> float:
        """Nominal duration of P [s] (sum of the segment durations)."""
        return float(sum(s.duration_s for s in self.segments))

    @property
    def contact_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.contacts)

    @property
    def required_geoms(self) -> tuple[str, ...]:
        """The contact surfaces, for ``scene.load_scene(task.environment_path, task.required_geoms)``."""
        return tuple(dict.fromkeys(c.surface for c in self.contacts))

    def contact(self, name: str) -> ExpectedContact:
        """The expected contact called ``name`` (KeyError if there is none)."""
        for c in self.contacts:
            if c.name == name:
                return c
        raise KeyError(f"task {self.name!r} has no contact {name!r}; it has {list(self.contact_names)}")

    def segment_index(self, contact_name: str) -> int:
        """Index of the segment that ends in the contact ``contact_name`` (KeyError if none)."""
        for i, s in enumerate(self.segments):
            if s.contact == contact_name:
                return i
        raise KeyError(f"task {self.name!r} has no segment ending in contact {contact_name!r}")

    def impedance(self) -> controller.Impedance:
        """The default controller's impedance."""
        c = self.controller
        return controller.Impedance(stiffness=c.stiffness, damping_ratio=c.damping_ratio)

    def transition_impedance(self) -> controller.Impedance:
        """The low-gain transition controller's impedance."""
        c = self.controller
        return controller.Impedance(stiffness=c.transition_stiffness, damping_ratio=c.transition_damping_ratio)

    def waypoints(self) -> list[trajectory.Waypoint]:
        """One :class:`trajectory.Waypoint` per segment (constant tool orientation)."""
        return [
            trajectory.Waypoint(
                position=s.position_m, quat_wxyz=self.orientation_wxyz, duration_s=s.duration_s,
                force_axes=s.force_mask, target_force_n=s.force_n,
            )
            for s in self.segments
        ]

    def trajectory(self, dt: float = 0.001) -> trajectory.Trajectory:
        """The nominal target trajectory P sampled every ``dt`` [s]."""
        return trajectory.build_trajectory(self.start_position_m, self.orientation_wxyz, self.waypoints(), dt=dt)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict in the file's layout (every field, defaults filled in); JSON/TOML-ready.

        ``task_from_dict(task.to_dict()) == task``. ``environment`` is written as in the file
        when that name still finds the same file from scenes/, else as the absolute path.
        """
        env = self.environment
        try:
            same = scene.resolve_env_path(env).resolve() == self.environment_path
        except scene.SceneError:
            same = False
        if not same:
            env = str(self.environment_path)
        segments = []
        for s in self.segments:
            d = {"position_m": list(s.position_m), "duration_s": s.duration_s, "force_axes": list(s.force_axes),
                 "force_n": list(s.force_n)}
            if s.contact is not None:
                d["contact"] = s.contact
            segments.append(d)
        contacts = []
        for c in self.contacts:
            d = {"name": c.name, "surface": c.surface, "guess_m": list(c.guess_m)}
            if c.std_m is not None:
                d["std_m"] = list(c.std_m)
            else:
                d["cov_m2"] = [list(r) for r in c.cov_m2]
            d.update(target_force_n=c.target_force_n, approach_velocity_mps=c.approach_velocity_mps, beta=c.beta,
                     measurement_std_m=c.measurement_std_m, process_std_m=c.process_std_m)
            if c.max_impact_force_n is not None:
                d["max_impact_force_n"] = c.max_impact_force_n
            contacts.append(d)
        ctrl = {f.name: (list(v) if isinstance(v, tuple) else v)
                for f in dataclasses.fields(ControllerSettings) for v in [getattr(self.controller, f.name)]}
        out = {
            "name": self.name,
            "environment": env,
            "seed": self.seed,
            "start_position_m": list(self.start_position_m),
            "orientation_wxyz": list(self.orientation_wxyz),
            "noise": dataclasses.asdict(self.noise),
            "controller": ctrl,
            "segment": segments,
            "contact": contacts,
        }
        if self.moves:  # absent when empty: older saved states and tasks stay as they were
            out["move"] = [{"after_trial": m.after_trial, "geom": m.geom, "shift_m": list(m.shift_m)}
                           for m in self.moves]
        return out


# ----------------------------------------------------------------------------- public functions
def builtin_tasks() -> list[str]:
    """Names of the built-in tasks (every ``*.toml`` in scenes/), sorted."""
    return sorted(p.stem for p in scene.SCENES_DIR.glob("*.toml"))


def load_task(name_or_path: str | pathlib.Path) -> Task:
    """Load a built-in task by name (``"zigzag"`` -> scenes/zigzag.toml) or a task file by path.

    A bare file name that does not exist in the working directory is also looked up in scenes/.

    Raises:
        TaskError: the file is missing, is not TOML, or has problems (one line each).
    """
    text = str(name_or_path)
    path = pathlib.Path(name_or_path)
    is_plain_name = isinstance(name_or_path, str) and path.suffix == "" and len(path.parts) == 1
    if is_plain_name:
        builtin = scene.SCENES_DIR / f"{text}.toml"
        if not builtin.is_file():
            names = builtin_tasks()
            close = difflib.get_close_matches(text, names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise TaskError(text, [("", f"no built-in task of that name{hint}; built-in tasks: {names}; "
                                        "or give the path of a .toml file")])
        path = builtin
    elif not path.is_file() and len(path.parts) == 1 and (scene.SCENES_DIR / path).is_file():
        path = scene.SCENES_DIR / path  # "zigzag.toml": a built-in file by its file name
    label = path.name
    if not path.is_file():
        raise TaskError(label, [("", f"task file not found: {path}")])
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise TaskError(label, [("", f"not valid TOML: {e}")]) from None
    except (OSError, UnicodeDecodeError) as e:
        raise TaskError(label, [("", f"cannot read the file: {e}")]) from None
    return _build(data, label=label, task_file=path.resolve())


def task_from_dict(data: dict[str, Any], source: str = "<task>") -> Task:
    """Validate a task given as a dict in the file's layout (what ``tomllib`` returns).

    Args:
        data: the task; sequences may be lists, tuples or numpy arrays; None means "absent".
        source: label used in error messages and stored as ``Task.source``. If it is the path of
            an existing file, a relative ``environment`` is resolved next to it.

    Raises:
        TaskError: one line per problem.
    """
    p = pathlib.Path(source)
    task_file = p.resolve() if p.is_file() else None
    label = p.name if task_file is not None else str(source)
    task = _build(data, label=label, task_file=task_file)
    return dataclasses.replace(task, source=str(source))


# ----------------------------------------------------------------------------- validation
_MISSING = object()
_TOP_KEYS = ("name", "environment", "seed", "start_position_m", "orientation_wxyz", "noise", "controller",
             "segment", "contact", "move")
_SEGMENT_KEYS = tuple(f.name for f in dataclasses.fields(Segment))
_CONTACT_KEYS = ("name", "surface", "guess_m", "std_m", "cov_m2", "target_force_n", "approach_velocity_mps",
                 "beta", "measurement_std_m", "process_std_m", "max_impact_force_n")
_MOVE_KEYS = tuple(f.name for f in dataclasses.fields(Move))


def _defaults(cls) -> dict[str, Any]:
    return {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}


def _fmt(v: Any) -> str:
    """A value as the user wrote it (TOML-ish)."""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "a table {" + ", ".join(f"{k} = {_fmt(x)}" for k, x in v.items()) + "}"
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, numbers.Real):
        return repr(float(v)) if isinstance(v, (float, np.floating)) else repr(int(v))
    return f"{v!r} ({type(v).__name__})"


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _finite(v: Any) -> bool:
    try:
        return math.isfinite(float(v))
    except OverflowError:  # an int too large for a float
        return False


def _as_list(v: Any) -> list | None:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return list(v)
    return None


class _Checker:
    """Collects problems; each getter returns the checked value or None (problem recorded)."""

    def __init__(self) -> None:
        self.problems: list[tuple[str, str]] = []

    def add(self, path: str, msg: str) -> None:
        self.problems.append((path, msg))

    def table(self, value: Any, path: str, allowed: tuple[str, ...], *, optional: bool) -> dict | None:
        """A (sub-)table: must be a dict with only known keys. Unknown keys are reported."""
        if value is _MISSING or value is None:
            return {} if optional else None
        if not isinstance(value, dict):
            self.add(path, f"must be a table, got {_fmt(value)}")
            return None
        for key in value:
            if key not in allowed:
                where = f"{path}.{key}" if path else str(key)
                close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
                hint = f" (did you mean {close[0]!r}?)" if close else f"; allowed fields: {', '.join(allowed)}"
                self.add(where, f"unknown field{hint}")
        return value

    def get(self, tbl: dict, key: str, path: str, default: Any) -> Any:
        v = tbl.get(key, None)
        if v is None:
            if default is _MISSING:
                self.add(path, "missing (required)")
            return _MISSING if default is _MISSING else default
        return v

    def string(self, tbl: dict, key: str, path: str, default: Any = _MISSING) -> str | None:
        v = self.get(tbl, key, path, default)
        if v is _MISSING:
            return None
        if v is default:
            return v
        if not isinstance(v, str) or not v.strip():
            self.add(path, f"must be a non-empty string, got {_fmt(v)}")
            return None
        return v

    def integer(self, tbl: dict, key: str, path: str, default: Any = _MISSING) -> int | None:
        v = self.get(tbl, key, path, default)
        if v is _MISSING:
            return None
        if not isinstance(v, (int, np.integer)) or isinstance(v, (bool, np.bool_)) or v < 0:
            self.add(path, f"must be an integer >= 0, got {_fmt(v)}")
            return None
        return int(v)

    def number(self, tbl: dict, key: str, path: str, default: Any, ok: Callable[[float], bool], desc: str
               ) -> float | None:
        """A finite number satisfying ``ok``; desc completes "must be a finite number ..."."""
        v = self.get(tbl, key, path, default)
        if v is _MISSING:
            return None
        if not _is_number(v) or not _finite(v) or not ok(float(v)):
            self.add(path, f"must be a finite number {desc}, got {_fmt(v)}")
            return None
        return float(v)

    def vector(self, tbl: dict, key: str, path: str, n: int, default: Any = _MISSING,
               ok: Callable[[float], bool] = lambda x: True, desc: str = "finite") -> tuple[float, ...] | None:
        """n finite numbers each satisfying ``ok``; desc as in "must be 3 <desc> numbers"."""
        v = self.get(tbl, key, path, default)
        if v is _MISSING:
            return None
        items = _as_list(v)
        if (items is None or len(items) != n or not all(_is_number(x) for x in items)
                or not all(_finite(x) and ok(float(x)) for x in items)):
            self.add(path, f"must be {n} {desc} numbers, got {_fmt(v)}")
            return None
        return tuple(float(x) for x in items)


def _pos(x: float) -> bool:
    return x > 0


def _nonneg(x: float) -> bool:
    return x >= 0


def _build(data: Any, label: str, task_file: pathlib.Path | None) -> Task:
    c = _Checker()
    top = c.table(data, "", _TOP_KEYS, optional=False)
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
        "ft_force_n": (_nonneg, ">= 0 [N]"),
        "encoder_rad": (_nonneg, ">= 0 [rad]"),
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


def _orientation(c: _Checker, top: dict) -> tuple[float, ...] | None:
    q = c.vector(top, "orientation_wxyz", "orientation_wxyz", 4, default=DOWN_WXYZ)
    if q is None:
        return None
    norm = math.sqrt(sum(x * x for x in q))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        c.add("orientation_wxyz", f"must be a unit quaternion (wxyz, norm 1 +- {QUAT_NORM_TOL}), "
                                  f"got {_fmt(list(q))} with norm {norm:.4g}")
        return None
    if abs(norm - 1.0) > 1e-12:  # normalising twice must give the same floats (round trip)
        q = tuple(x / norm for x in q)
    return q


def _section(c: _Checker, top: dict, key: str, cls, rules: dict[str, tuple[Callable, str]]):
    """A flat table of scalars with defaults (all optional)."""
    defaults = _defaults(cls)
    tbl = c.table(top.get(key, _MISSING), key, tuple(defaults), optional=True)
    if tbl is None:
        return None
    values, ok = {}, True
    for name, (rule, desc) in rules.items():
        v = c.number(tbl, name, f"{key}.{name}", defaults[name], rule, desc)
        ok &= v is not None
        values[name] = v
    return cls(**values) if ok else None


def _controller(c: _Checker, top: dict) -> ControllerSettings | None:
    d = _defaults(ControllerSettings)
    tbl = c.table(top.get("controller", _MISSING), "controller", tuple(d), optional=True)
    if tbl is None:
        return None
    p = "controller."
    v = {
        "stiffness": c.vector(tbl, "stiffness", p + "stiffness", 6, d["stiffness"], _pos,
                              "positive finite (N/m x3, Nm/rad x3)"),
        "damping_ratio": c.number(tbl, "damping_ratio", p + "damping_ratio", d["damping_ratio"], _pos, "> 0"),
        "transition_stiffness": c.vector(tbl, "transition_stiffness", p + "transition_stiffness", 6,
                                         d["transition_stiffness"], _pos, "positive finite (N/m x3, Nm/rad x3)"),
        "transition_damping_ratio": c.number(tbl, "transition_damping_ratio", p + "transition_damping_ratio",
                                             d["transition_damping_ratio"], _pos, "> 0"),
        "transition_time_s": c.number(tbl, "transition_time_s", p + "transition_time_s", d["transition_time_s"],
                                      lambda x: 0 < x <= MAX_TRANSITION_S, f"> 0 and at most {MAX_TRANSITION_S:g} [s]"),
        "confidence": c.number(tbl, "confidence", p + "confidence", d["confidence"], lambda x: 0 < x < 1,
                               "strictly between 0 and 1"),
        "contact_threshold_n": c.number(tbl, "contact_threshold_n", p + "contact_threshold_n",
                                        d["contact_threshold_n"], _pos, "> 0 [N]"),
        "debounce_s": c.number(tbl, "debounce_s", p + "debounce_s", d["debounce_s"], _nonneg, ">= 0 [s]"),
        "timeout_s": c.number(tbl, "timeout_s", p + "timeout_s", d["timeout_s"], lambda x: 0 < x <= MAX_TIMEOUT_S,
                              f"> 0 and at most {MAX_TIMEOUT_S:g} [s]"),
        "v_min_mps": c.number(tbl, "v_min_mps", p + "v_min_mps", d["v_min_mps"], _pos, "> 0 [m/s]"),
        "v_max_mps": c.number(tbl, "v_max_mps", p + "v_max_mps", d["v_max_mps"], _pos, "> 0 [m/s]"),
        "stable_contact_s": c.number(tbl, "stable_contact_s", p + "stable_contact_s", d["stable_contact_s"],
                                     _pos, "> 0 [s]"),
    }
    if v["v_min_mps"] is not None and v["v_max_mps"] is not None and not v["v_min_mps"] < v["v_max_mps"]:
        c.add(p + "v_max_mps", f"must be greater than controller.v_min_mps ({_fmt(v['v_min_mps'])}), "
                               f"got {_fmt(v['v_max_mps'])}")
        return None
    if any(x is None for x in v.values()):
        return None
    return ControllerSettings(**v)


def _environment(c: _Checker, env_name: str | None, task_file: pathlib.Path | None
                 ) -> tuple[pathlib.Path | None, dict[str, bool] | None]:
    """Resolve the environment file and read its geoms: name -> collides?"""
    if env_name is None:
        return None, None
    try:
        path = scene.resolve_env_path(env_name, relative_to=task_file).resolve()
    except scene.SceneError:
        where = [str(task_file.parent)] if task_file is not None else []
        where.append(str(scene.SCENES_DIR))
        c.add("environment", f"file {_fmt(env_name)} not found (looked as given and in {', '.join(where)})")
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


def _segments(c: _Checker, top: dict) -> tuple[list[Segment | None] | None, list]:
    """(segments, contact names): a None segment had a problem; a name is a str, None (the segment
    ends in no contact) or _MISSING (unknown: the field had a problem)."""
    raw = top.get("segment", None)
    if raw is None:
        c.add("segment", "missing (required): at least one [[segment]]")
        return None, []
    items = _as_list(raw)
    if items is None or not items:
        c.add("segment", f"must be a non-empty array of tables ([[segment]]), got {_fmt(raw)}")
        return None, []
    d = _defaults(Segment)
    out: list[Segment | None] = []
    names: list = []
    for i, item in enumerate(items):
        p = f"segment[{i}]"
        tbl = c.table(item, p, _SEGMENT_KEYS, optional=False)
        if tbl is None:
            out.append(None)
            names.append(_MISSING)
            continue
        pos = c.vector(tbl, "position_m", p + ".position_m", 3)
        dur = c.number(tbl, "duration_s", p + ".duration_s", _MISSING, _pos, "> 0 [s]")
        axes = _force_axes(c, tbl, p + ".force_axes")
        force = c.vector(tbl, "force_n", p + ".force_n", 3, d["force_n"])
        if axes is not None and force is not None:
            bad = [a for a, f in zip(AXES, force) if f != 0.0 and a not in axes]
            if bad:
                c.add(p + ".force_n", f"{_fmt(list(force))} is non-zero on axis {', '.join(bad)} which is not in "
                                      f"force_axes {_fmt(list(axes))}")
                force = None
        contact = c.string(tbl, "contact", p + ".contact", default=None)
        bad_contact = contact is None and tbl.get("contact") is not None
        names.append(_MISSING if bad_contact else contact)
        if bad_contact or None in (pos, dur, axes, force):
            out.append(None)
            continue
        out.append(Segment(position_m=pos, duration_s=dur, force_axes=axes, force_n=force, contact=contact))
    return out, names


def _force_axes(c: _Checker, tbl: dict, path: str) -> tuple[str, ...] | None:
    v = tbl.get("force_axes", None)
    if v is None:
        return ()
    items = _as_list(v)
    if items is None or not all(isinstance(a, str) and a in AXES for a in items):
        c.add(path, f"must be a list of axis names from \"x\", \"y\", \"z\", got {_fmt(v)}")
        return None
    if len(set(items)) != len(items):
        c.add(path, f"lists an axis twice: {_fmt(items)}")
        return None
    return tuple(a for a in AXES if a in items)  # canonical order x, y, z


def _contacts(c: _Checker, top: dict, ctrl: ControllerSettings | None, geoms: dict[str, bool] | None
              ) -> tuple[list[ExpectedContact | None], list[str | None] | None]:
    """(contacts, names): a None contact had a problem; a None name is unknown (bad field).
    names is None when the whole [[contact]] array is unusable."""
    raw = top.get("contact", None)
    if raw is None:
        return [], []
    items = _as_list(raw)
    if items is None:
        c.add("contact", f"must be an array of tables ([[contact]]), got {_fmt(raw)}")
        return [], None
    d = _defaults(ExpectedContact)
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
        surface = c.string(tbl, "surface", p + ".surface")
        if surface is not None and geoms is not None:
            if surface not in geoms:
                close = difflib.get_close_matches(surface, list(geoms), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                c.add(p + ".surface", f"no geom {_fmt(surface)} in the environment file{hint}; "
                                      f"its geoms are {sorted(geoms)}")
                surface = None
            elif not geoms[surface]:
                c.add(p + ".surface", f"geom {_fmt(surface)} does not collide (contype = conaffinity = 0), "
                                      "so the tool can never touch it")
                surface = None
        guess = c.vector(tbl, "guess_m", p + ".guess_m", 3)
        if guess is not None:
            (xl, xh), (yl, yh), (zl, zh) = WORKSPACE_BOX_M
            if not all(lo <= g <= hi for g, (lo, hi) in zip(guess, WORKSPACE_BOX_M)):
                c.add(p + ".guess_m", f"{_fmt(list(guess))} is outside the workspace box "
                                      f"x in [{xl}, {xh}], y in [{yl}, {yh}], z in [{zl}, {zh}] m")
                guess = None
        std, cov = _covariance(c, tbl, p)
        force = c.number(tbl, "target_force_n", p + ".target_force_n", _MISSING,
                         lambda x: 0 < x <= MAX_IMPACT_CEILING_N, f"> 0 and at most {MAX_IMPACT_CEILING_N:g} [N]")
        f_max = None  # optional: absent means the default for the target
        if tbl.get("max_impact_force_n") is not None:
            f_max = c.number(tbl, "max_impact_force_n", p + ".max_impact_force_n", _MISSING,
                             lambda x: 0 < x <= MAX_IMPACT_CEILING_N, f"> 0 and at most {MAX_IMPACT_CEILING_N:g} [N]")
            f_max = _MISSING if f_max is None else f_max
        if f_max not in (None, _MISSING) and force is not None and f_max < force:
            c.add(p + ".max_impact_force_n", f"must be at least target_force_n ({_fmt(force)}), got {_fmt(f_max)}")
            force = None
        vel = c.number(tbl, "approach_velocity_mps", p + ".approach_velocity_mps", _MISSING, _pos, "> 0 [m/s]")
        if vel is not None and ctrl is not None and not ctrl.v_min_mps <= vel <= ctrl.v_max_mps:
            c.add(p + ".approach_velocity_mps", f"must lie in the safe range [controller.v_min_mps, "
                                                f"controller.v_max_mps] = [{ctrl.v_min_mps}, {ctrl.v_max_mps}], "
                                                f"got {_fmt(vel)}")
            vel = None
        beta = c.number(tbl, "beta", p + ".beta", _MISSING, _pos, "> 0 [m/s per N]")
        r = c.number(tbl, "measurement_std_m", p + ".measurement_std_m", d["measurement_std_m"], _pos, "> 0 [m]")
        q = c.number(tbl, "process_std_m", p + ".process_std_m", d["process_std_m"], _nonneg, ">= 0 [m]")
        if None in (name, surface, guess, cov, force, vel, beta, r, q) or f_max is _MISSING:
            out.append(None)
            continue
        out.append(ExpectedContact(name=name, surface=surface, guess_m=guess, cov_m2=cov, target_force_n=force,
                                   approach_velocity_mps=vel, beta=beta, measurement_std_m=r, process_std_m=q,
                                   std_m=std, max_impact_force_n=f_max))
    return out, names


def _moves(c: _Checker, top: dict, geoms: dict[str, bool] | None) -> list[Move]:
    """The [[move]] tables (a problem is recorded; the move is then left out)."""
    raw = top.get("move", None)
    if raw is None:
        return []
    items = _as_list(raw)
    if items is None:
        c.add("move", f"must be an array of tables ([[move]]), got {_fmt(raw)}")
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
            c.add(p + ".geom", f"no geom {_fmt(geom)} in the environment file{hint}; its geoms are {sorted(geoms)}")
            geom = None
        shift = c.vector(tbl, "shift_m", p + ".shift_m", 3)
        if shift is not None and not math.sqrt(sum(x * x for x in shift)) <= MAX_MOVE_M:
            c.add(p + ".shift_m", f"must be at most {MAX_MOVE_M:g} m long, got {_fmt(list(shift))}")
            shift = None
        if None not in (after, geom, shift):
            out.append(Move(after_trial=after, geom=geom, shift_m=shift))
    return out


def _covariance(c: _Checker, tbl: dict, p: str) -> tuple[tuple | None, tuple | None]:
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
        std = c.vector(tbl, "std_m", p + ".std_m", 3, ok=_pos, desc="positive finite")
        if std is None:
            return None, None
        cov = tuple(tuple(s * s if i == j else 0.0 for j in range(3)) for i, s in enumerate(std))
        return std, cov
    raw = tbl["cov_m2"]
    rows = _as_list(raw)
    if (rows is None or len(rows) != 3 or any(_as_list(r) is None or len(_as_list(r)) != 3 for r in rows)
            or not all(_is_number(x) and _finite(x) for r in rows for x in _as_list(r))):
        c.add(p + ".cov_m2", f"must be a 3x3 matrix of finite numbers [m^2] (3 rows of 3), got {_fmt(raw)}")
        return None, None
    cov = np.array([[float(x) for x in _as_list(r)] for r in rows])
    if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-15):
        c.add(p + ".cov_m2", f"must be symmetric, got {_fmt(cov.tolist())}")
        return None, None
    eig_min = float(np.linalg.eigvalsh(cov).min())
    if eig_min <= 0.0:
        c.add(p + ".cov_m2", f"must be positive definite, got {_fmt(cov.tolist())} "
                             f"(smallest eigenvalue {eig_min:.3g})")
        return None, None
    return None, tuple(tuple(r) for r in cov.tolist())


def _cross_check(c: _Checker, segments: list | None, seg_names: list, contact_names: list | None,
                 ctrl: ControllerSettings | None) -> None:
    """Contact names unique; segments' contacts defined; each contact ends exactly one segment.

    A check is skipped when a field it depends on already had a problem (no knock-on errors).
    """
    defined: dict[str, int] = {}
    for i, name in enumerate(contact_names or []):
        if name is None:
            continue
        if name in defined:
            c.add(f"contact[{i}].name", f"duplicate name {_fmt(name)} (also contact[{defined[name]}])")
        else:
            defined[name] = i
    all_contacts_known = contact_names is not None and None not in contact_names
    named_by: dict[str, int] = {}
    hinted: set[str] = set()  # contacts a misspelt segment contact probably meant
    for i, name in enumerate(seg_names):
        if name is None or name is _MISSING:
            continue
        if name in named_by:
            c.add(f"segment[{i}].contact", f"contact {_fmt(name)} already ends segment[{named_by[name]}]; "
                                           "each contact ends exactly one segment")
            continue
        named_by[name] = i
        if name not in defined and all_contacts_known:
            close = difflib.get_close_matches(name, list(defined), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            hinted.update(close)
            c.add(f"segment[{i}].contact", f"no [[contact]] named {_fmt(name)}{hint}; defined: {list(defined)}")
    if segments is not None and _MISSING not in seg_names:
        for name, i in defined.items():
            if name not in named_by and name not in hinted:
                c.add(f"contact[{i}].name", f"contact {_fmt(name)} is not named by any segment's contact field "
                                            "(the segment expected to end in it)")
    if ctrl is not None and segments is not None and None not in segments:
        total = sum(s.duration_s for s in segments)
        if ctrl.timeout_s <= total:
            c.add("controller.timeout_s", f"must exceed the nominal duration of the trajectory ({total:g} s), "
                                          f"got {_fmt(ctrl.timeout_s)}")


# ----------------------------------------------------------------------------- reachability
_ARM = None
_ARM_LOCK = threading.Lock()  # tasks may be validated from GUI callback threads; one shared model
_REACH_CACHE: dict[tuple[tuple[float, ...], tuple[float, ...]], float] = {}


def _arm():
    global _ARM
    if _ARM is None:
        from cc_viz.dynamics import ArmDynamics  # Pinocchio, loaded only when a task is checked

        _ARM = ArmDynamics()
    return _ARM


def reach_error(p: Any, quat_wxyz: Any) -> float:
    """Smallest IK pose error (position [m] + rotation [rad]) for the tool at p with quat_wxyz.

    Cached per distinct (point, orientation) for the life of the process; one shared ArmDynamics,
    used under a lock (thread-safe).
    """
    key = (tuple(float(x) for x in p), tuple(float(x) for x in quat_wxyz))
    with _ARM_LOCK:
        return _reach_error_locked(key)


def _reach_error_locked(key: tuple[tuple[float, ...], tuple[float, ...]]) -> float:
    if key not in _REACH_CACHE:
        arm, pt, R = _arm(), np.array(key[0]), _quat_to_matrix(key[1])
        _REACH_CACHE[key] = float(arm.solve_ik_seeded(pt, R, tol=REACH_TOL)[1])
    return _REACH_CACHE[key]


def _check_reach(c: _Checker, points: list[tuple[str, tuple | None]], quat: tuple[float, ...]) -> None:
    for path, p in points:
        if p is None:
            continue
        err = reach_error(p, quat)
        if not err < REACH_TOL:
            c.add(path, f"{_fmt(list(p))} is outside the Panda's reachable workspace with the tool at "
                        f"orientation_wxyz {_fmt(list(quat))} (inverse kinematics error {err:.3g} >= {REACH_TOL:g})")


def _quat_to_matrix(q: Any) -> np.ndarray:
    """Unit quaternion wxyz -> (3, 3) rotation matrix."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
