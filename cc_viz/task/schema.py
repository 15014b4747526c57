"""The task's schema: frozen dataclasses of a validated task, its limits, and :class:`TaskError`.

Their defaults are the single source of truth for every optional field of a task file;
:mod:`cc_viz.task.load` documents the file format and loads files, :mod:`cc_viz.task.validation`
checks them.
"""

from __future__ import annotations

import dataclasses
import pathlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cc_viz.belief import prediction
from cc_viz.control import controller
from cc_viz.model import rotations, scene
from cc_viz.planning import trajectory

#: Names of the translational world axes that can be put under force control.
AXES = ("x", "y", "z")
#: Box that contact guesses must lie in, world frame [m]: ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi)).
WORKSPACE_BOX_M = ((-0.2, 1.0), (-0.8, 0.8), (-0.1, 1.0))
MAX_TRANSITION_S = 10.0  # T: the velocity change and blend; longer windows make no sense and cost memory
MAX_TIMEOUT_S = 600.0  # simulated seconds per trial: bounds the trajectory and every trial's memory
#: A quaternion is accepted (and normalised) when its norm is within this of 1.
QUAT_NORM_TOL = 0.01
#: Default tool orientation: pointing straight down, R = diag(1, -1, -1) (wxyz).
DOWN_WXYZ = (0.0, 1.0, 0.0, 0.0)
#: Upper bounds of a task's numbers: physically sensible, so nothing downstream overflows (a
#: std of 1e200 squares to inf) and a typo's magnitude is refused with the field's name.
MAX_COORD_M = 2.0          # any coordinate of a start or segment point [m] (the Panda reaches 0.86 m)
MAX_STD_M = 1.0            # any standard deviation of a position [m] (guess, measurement, process)
MAX_STIFFNESS = 1e5        # controller stiffness [N/m or Nm/rad]
MAX_DAMPING_RATIO = 10.0
MAX_SPEED_MPS = 2.0        # v_min/v_max [m/s] (a Panda's end effector: 1.7 m/s at most)
MAX_BETA = 1.0             # learning rate [m/s per N]
MAX_FT_NOISE_N = 10.0      # F/T sensor noise std [N]
MAX_ENCODER_NOISE_RAD = 0.01
MAX_DEBOUNCE_S = 1.0
MAX_STABLE_CONTACT_S = 10.0
MAX_SEED = 2**63 - 1
MAX_AFTER_TRIAL = 1_000_000
#: Task and contact names: a safe character set (they label files, pages and run directories).
NAME_CHARS = "characters: letters, digits, ' ', '_', '.' or '-' (not starting with '.')"
MAX_NAME_LEN = 64
#: Hard ceiling of any impact force [N]: no target and no contact's max_impact_force_n above it
#: (a Panda's collision reflex trips at a few tens of N; more than this is a crash, not a contact).
MAX_IMPACT_CEILING_N = 50.0


def default_max_impact_n(target_force_n: float) -> float:
    """A contact's default maximum impact force [N]: twice its target, at least 5 N above it,
    never above the ceiling."""
    return min(MAX_IMPACT_CEILING_N, max(2.0 * target_force_n, target_force_n + 5.0))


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
        velocity_rule: how approach velocities are learned: "auto" (the force-velocity line once
            it is trusted, else Eq. 4) or "eq4" (the paper's Eq. 4 alone, Delta v = beta (F_d - F_m)).
        cap_at_path_speed: the approach velocity is never above P's own speed where the path enters
            a contact's region (the transition only slows the tool); default False (see the README).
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
    velocity_rule: str = "auto"
    cap_at_path_speed: bool = False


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
        release: names of contacts made by earlier segments that this one breaks (lift off, slide
            off an edge): from its start nothing presses on them and they are no longer active.
        orientation_wxyz: the tool's orientation at the segment's end (unit quaternion wxyz), or
            None: the previous segment's (the task's ``orientation_wxyz`` for the first). Along
            the segment it turns by SLERP with the path position, on the retimed timeline.
    """

    position_m: tuple[float, float, float]
    duration_s: float
    force_axes: tuple[str, ...] = ()
    force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    contact: str | None = None
    release: tuple[str, ...] = ()
    orientation_wxyz: tuple[float, float, float, float] | None = None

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
        measurement_std_m: the tool-calibration and kinematic-model term of the Kalman measurement
            noise [m], > 0; each detection's R adds the encoder noise, the touch speed x the
            detection delay and the tip's deflection (``learning.measurement_noise``).
        process_std_m: Kalman process noise per trial, Q = std^2 I [m], >= 0: how far the contact
            may move between trials; keeps the belief from collapsing so a moved surface is found.
        max_impact_force_n: no approach velocity whose predicted impact exceeds this is used [N],
            in [target_force_n, MAX_IMPACT_CEILING_N] (default ``default_max_impact_n``).
        std_m: (3,) the per-axis standard deviation [m] if the file gave one, else None.
        normal: (3,) unit surface normal (from the surface towards the tool), world frame, or None:
            then the world axis the approach runs along (``plan.default_normal``). After contact
            force control acts along it.
        press_n: the force pressed along the normal after contact [N] while no segment's world
            force axes say otherwise, or None (the trial's ``hold_force_n``).
    """

    name: str
    surface: str
    guess_m: tuple[float, float, float]
    cov_m2: tuple[tuple[float, float, float], ...]
    target_force_n: float
    approach_velocity_mps: float
    beta: float
    measurement_std_m: float = prediction.DEFAULT_MEASUREMENT_STD_M
    process_std_m: float = 0.002
    std_m: tuple[float, float, float] | None = None
    max_impact_force_n: float | None = None
    normal: tuple[float, float, float] | None = None
    press_n: float | None = None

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
        return rotations.quat_to_matrix(self.orientation_wxyz)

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

    def orientations(self) -> list[tuple[float, float, float, float]]:
        """Each segment's end orientation (wxyz): its own, else the one before it."""
        out, q = [], self.orientation_wxyz
        for s in self.segments:
            q = s.orientation_wxyz if s.orientation_wxyz is not None else q
            out.append(q)
        return out

    def waypoints(self) -> list[trajectory.Waypoint]:
        """One :class:`trajectory.Waypoint` per segment (its end pose)."""
        return [
            trajectory.Waypoint(
                position=s.position_m, quat_wxyz=q, duration_s=s.duration_s,
                force_axes=s.force_mask, target_force_n=s.force_n,
            )
            for s, q in zip(self.segments, self.orientations())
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
            if s.release:
                d["release"] = list(s.release)
            if s.orientation_wxyz is not None:
                d["orientation_wxyz"] = list(s.orientation_wxyz)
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
            if c.normal is not None:
                d["normal"] = list(c.normal)
            if c.press_n is not None:
                d["press_n"] = c.press_n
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
