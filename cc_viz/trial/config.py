"""What a trial is given: the segments of P (``Segment``) and its parameters (``Settings``), and
how a task's segments and [controller] table make them (``trial_segments``, ``trial_settings``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cc_viz.control.controller import Impedance
from cc_viz.planning import plan
from cc_viz.planning.trajectory import Waypoint
from cc_viz.task.schema import Task


@dataclass(frozen=True)
class Segment:
    """One segment of P, the contact it is expected to end in (None: free motion) with that
    contact's normal and press (None: the defaults, ``task_schema.ExpectedContact``), and the
    contacts it releases at its start, and the surface the task says the contact is on (the
    forward model's mode: what the robot knows, not what it hit)."""

    waypoint: Waypoint
    contact: str | None = None
    release: tuple[str, ...] = ()
    normal: tuple[float, float, float] | None = None
    press_n: float | None = None
    surface: str | None = None


@dataclass(frozen=True)
class Settings:
    """Trial parameters (from the task's [controller] table).

    Attributes:
        impedance / transition_impedance: default gains and the transition phase's Kp*, Kd*.
        transition_time_s: T of Eqs. 6 and 7 [s].
        lam: region scale lambda (chi-square ppf of the confidence, 3 dof).
        contact_threshold_n: bias-corrected force along the motion that means contact [N].
        debounce_s: the force must stay above the threshold this long [s].
        stable_contact_s: time in contact before blending back out [s].
        impact_window_s: the impact force is the peak of the filtered force along the motion
            within this window after first touch [s].
        timeout_s: simulated time after which the trial gives up [s].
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

    # No defaults here for what a task file sets: task.ControllerSettings is their one source
    # (experiment.trial_settings builds this from it).
    impedance: Impedance
    transition_impedance: Impedance
    transition_time_s: float
    lam: float
    contact_threshold_n: float
    debounce_s: float
    stable_contact_s: float
    timeout_s: float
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
    c = task.controller
    return Settings(impedance=task.impedance(), transition_impedance=task.transition_impedance(),
                    transition_time_s=c.transition_time_s, lam=task.lam, contact_threshold_n=c.contact_threshold_n,
                    debounce_s=c.debounce_s, stable_contact_s=c.stable_contact_s, timeout_s=c.timeout_s,
                    cap_at_path_speed=c.cap_at_path_speed)


def trial_segments(task: Task, face_normal=None) -> list[Segment]:
    """The task's segments of P, each with the contact it ends in. A contact's normal is its task
    file's, else ``face_normal(surface, direction)``'s (the face of its surface in the environment
    file that the segment's motion meets; ``Scene.face_normal``), else None (the approach's axis)."""
    contacts = {c.name: c for c in task.contacts}
    out, prev = [], np.asarray(task.start_position_m, float)
    for w, s in zip(task.waypoints(), task.segments):
        c = contacts.get(s.contact) if s.contact else None
        normal = c.normal if c is not None else None
        if c is not None and normal is None and face_normal is not None:
            n = face_normal(c.surface, np.asarray(w.position) - prev)
            normal = None if n is None else tuple(float(v) for v in np.round(n, 12) + 0.0)
        out.append(Segment(w, s.contact, s.release, normal, c.press_n if c is not None else None,
                           c.surface if c is not None else None))
        prev = np.asarray(w.position, float)
    return out
