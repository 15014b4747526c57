"""What a trial is given: the segments of P (``TrialSegment``) and its parameters (``Settings``), and
how a task's segments and [controller] table make them (``trial_segments``, ``trial_settings``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from cc_viz.planning import plan
from cc_viz.planning.trajectory import Waypoint
from cc_viz.task.schema import ControllerSettings, Segment, Task


@dataclass(frozen=True)
class TrialSegment:
    """One segment of P as a trial runs it: the task's segment (``schema.Segment``, the one owner
    of its contact and releases), its end pose and control mode as a ``Waypoint``, its contact's
    normal and press (None: the defaults, ``schema.ExpectedContact``), the surface the task
    says the contact is on (the forward model's mode: what the robot knows, not what it hit), and
    its contact's tool-calibration std [m] (``measurement_std_m``: what a turn adds, ``plan.Turn``)."""

    segment: Segment
    waypoint: Waypoint
    normal: tuple[float, float, float] | None = None
    press_n: float | None = None
    surface: str | None = None
    calibration_m: float | None = None

    @property
    def contact(self) -> str | None:
        """The contact it is expected to end in (None: free motion)."""
        return self.segment.contact

    @property
    def release(self) -> tuple[str, ...]:
        """The contacts it releases at its start."""
        return self.segment.release


@dataclass(frozen=True)
class Settings(ControllerSettings):
    """Trial parameters: the task's [controller] table (:class:`ControllerSettings`, whose fields
    and defaults are the one source of what a task file sets; with its ``impedance``,
    ``transition_impedance`` and ``lam``), and the trial's own constants below.

    Attributes:
        impact_window_s: the impact force is the peak of the filtered force along the motion
            within this window after first touch [s].
        hold_force_n: force along a new contact's normal while the next segment does not say [N].
        touch_level_n: first touch = the filtered force along the motion first exceeds this [N]
            (the 0.3 N sensor noise, filtered, stays far below it).
        force_filter_s: time constant of that first-order force filter [s].
        settle_s: the path runs at the approach velocity for at least this long before the
            belief's mean (the region is never planned smaller), so the arm has settled into the
            transition phase when it touches and repeated impacts at one velocity agree [s].
        gate_chi2, gate_slack_m: innovation gate of a detection: (y - mu)^T (Sigma + slack^2 I)^-1
            (y - mu) <= gate_chi2 (chi-square 99.9 %, 3 dof; the slack keeps a tight belief from
            refusing a surface that moved a few cm).
        confirm_s: a detection outside the gate is accepted only if the tool stays blocked by it
            this long (a surface far from where it was believed), else it is rejected [s].
        late_limit_m: a late contact is searched for this far past its segment's end [m].
        slide_start_m: while in contact, no new contact is detected before the tool has moved
            this far along a segment [m] (a tool held by friction looks stopped too), unless the
            force is one no friction makes (HIGH_FORCE_FACTOR x the threshold).
    """

    impact_window_s: float = 0.08
    hold_force_n: float = 5.0
    touch_level_n: float = 1.0
    force_filter_s: float = 0.003
    settle_s: float = plan.SETTLE_S
    gate_chi2: float = 16.27
    gate_slack_m: float = 0.02
    confirm_s: float = 0.1
    late_limit_m: float = 0.15
    slide_start_m: float = 0.01
    cap_at_path_speed: bool = False  # the task's controller.cap_at_path_speed (plan.region_events)


def trial_settings(task: Task) -> Settings:
    """The trial parameters of a task's [controller] table."""
    return Settings(**{f.name: getattr(task.controller, f.name) for f in dataclasses.fields(ControllerSettings)})


def trial_segments(task: Task, face_normal=None) -> list[TrialSegment]:
    """The task's segments of P, each with the contact it ends in. A contact's normal is its task
    file's, else ``face_normal(surface, start, end)``'s (the face of its surface in the environment
    file that the segment's motion enters first; ``Scene.face_normal``), else None (the approach's axis)."""
    contacts = {c.name: c for c in task.contacts}
    out, prev = [], np.asarray(task.start_position_m, float)
    for w, s in zip(task.waypoints(), task.segments):
        c = contacts.get(s.contact) if s.contact else None
        normal = c.normal if c is not None else None
        if c is not None and normal is None and face_normal is not None:
            n = face_normal(c.surface, prev, np.asarray(w.position))
            normal = None if n is None else tuple(float(v) for v in np.round(n, 12) + 0.0)
        out.append(TrialSegment(s, w, normal, c.press_n if c is not None else None,
                                c.surface if c is not None else None, c.measurement_std_m if c is not None else None))
        prev = np.asarray(w.position, float)
    return out
