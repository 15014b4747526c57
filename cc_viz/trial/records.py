"""What a trial records: per contact (``ContactResult``), the trial (``TrialRecord``) and its
1 kHz time series (``Recorder``, whose FIELDS table is the one place their units are stated)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np


@dataclass
class ContactResult:
    """What one trial learned about one expected contact (positions world frame [m])."""

    name: str
    detected: bool = False
    time_s: float = float("nan")
    measured_position_m: np.ndarray | None = None  # FK of the noisy encoders: the Kalman measurement
    true_position_m: np.ndarray | None = None      # true end-effector position at first contact
    contact_point_m: np.ndarray | None = None      # MuJoCo's contact point on the surface
    surface: str | None = None                     # which environment geom was hit
    impact_force_n: float = float("nan")           # along the motion, existing contact subtracted
    approach_velocity_mps: float = float("nan")
    approach_cap_mps: float = float("nan")         # P's speed where its region started, when that
                                                   # capped the approach (controller.cap_at_path_speed)
    belief_mean_m: np.ndarray | None = None        # the belief the trial planned with
    belief_std_m: np.ndarray | None = None
    entered_region: bool = False
    touch_time_s: float = float("nan")             # first touch (filtered force > touch level)
    touch_velocity_mps: float = float("nan")       # measured speed along the approach at first touch
    outside_gate: bool = False                     # detected, but far outside the belief's gate
    reflex: bool = False                           # its first touch came before the path slowed for it
                                                   # (the touch reflex took over): no approach's impact
    peak_force_n: float = 0.0                      # highest filtered force along its approach [N]
    normal: np.ndarray | None = None               # the surface normal force control used after it
    measured_normal: np.ndarray | None = None      # the force's direction from contact to the press
    released_s: float = float("nan")               # when a segment broke it (made: time_s)
    hold_force_n: float = float("nan")             # pressed along its normal at the end of the final hold
    hold_target_n: float = float("nan")            # ... what the target asked there [N] (trial.hold)
    hold_error_m: float = float("nan")             # ... the tool's distance from where it was made [m]
    rejected: list = field(default_factory=list)   # (time [s], reason) of refused detections


@dataclass
class TrialRecord:
    """Everything a trial measured. Time series are trimmed to the steps actually run."""

    status: str
    controller: str
    completion_time_s: float
    transition_time_s: float
    tracking_error_m: float            # mean |p_target - p| per step (the retimed target)
    timeline_error_m: float            # mean |P(t) - p| per step (P's original timeline)
    peak_acceleration_mps2: float
    peak_jerk_mps3: float
    peak_force_n: float
    contacts: list[ContactResult]
    series: dict[str, np.ndarray] = field(repr=False, default_factory=dict)  # units: Recorder.FIELDS
    region_entries: list[tuple[str, float]] = field(default_factory=list)  # (contact, time) entered


#: A trial's metrics, the scalar fields of :class:`TrialRecord` (status and controller included):
#: the one list of them, which ``history.TrialEntry`` copies and summary.json writes in this order.
METRICS = tuple(f.name for f in dataclasses.fields(TrialRecord) if f.name not in ("contacts", "series", "region_entries"))


class Recorder:
    """Per-step arrays, preallocated and doubled when full (up to the timeout), trimmed at the end."""

    #: Every recorded time series: name -> (columns, unit, meaning). The one place their units live.
    FIELDS = {
        "t": (1, "s", "simulated time at the end of the step"),
        "p_cmd": (3, "m", "target position of the retimed plan, world frame"),
        "p": (3, "m", "end-effector position (true), world frame"),
        "p_nominal": (3, "m", "P on its original timeline"),
        "v_cmd": (1, "m/s", "path speed commanded (the plan's; kept for readers of both names)"),
        "v_plan": (1, "m/s", "path speed of the retimed plan"),
        "v_nominal": (1, "m/s", "P's speed on its original timeline"),
        "v": (1, "m/s", "end-effector speed |xd|"),
        "a": (1, "m/s^2", "end-effector acceleration: |dv|/dt while running, record() replaces it by |xdd| "
                            "smoothed over 5 ms"),
        "force": (3, "N", "force the tool exerts on the environment (noise-free sensor), world frame"),
        "alpha": (1, "1", "controller activation: 0 default, 1 transition (Eq. 6)"),
        "phase": (1, "-", "phase id (cc_viz.control.phases)"),
        "q": (7, "rad", "true joint angles at the start of the step (p is their forward kinematics): what a "
                        "replay poses the robot from (56 bytes a step; older trials keep every 20th)"),
        "stiffness": (6, "N/m, Nm/rad", "stiffness the control law applied (x, y, z, then rotational): the "
                                        "default law's (times the forward model's scale) and the transition law's, "
                                        "blended by alpha as their torques are (Eq. 6)"),
    }
    INITIAL_STEPS = 16384  # ~16 s at 1 kHz: most trials never grow
    #: Columns known before the trial runs (the clock, P's original timeline): given whole.
    KNOWN = ("t", "p_nominal", "v_nominal")

    def __init__(self, n: int, known: dict[str, np.ndarray], dt: float):
        """n: most steps; known: the KNOWN columns for all n steps (filled in, never added);
        dt: the step [s] (the acceleration is a difference of speeds over it)."""
        self.n, self.k, self.dt = n, 0, float(dt)
        self._known = {k: np.asarray(known[k], float)[:n].copy() for k in self.KNOWN}
        # The other columns are one row per step of one array, which one compiled call fills.
        self._rows = np.zeros((min(n, self.INITIAL_STEPS), sum(d for key, (d, _, _) in self.FIELDS.items()
                                                                if key not in self.KNOWN)))
        self._prev_v = np.zeros(3)  # the last step's velocity [m/s]
        self._views()

    def _views(self) -> None:
        self.data, at = {}, 0
        for key, (d, _, _) in self.FIELDS.items():
            if key in self.KNOWN:
                self.data[key] = self._known[key]
            else:
                self.data[key] = self._rows[:, at] if d == 1 else self._rows[:, at:at + d]
                at += d

    def grow(self) -> None:
        """Room for more rows (doubled, up to n): the compiled step stops when they are used up."""
        k = self._rows.shape[0]
        if k < self.n:
            self._rows = np.concatenate([self._rows, np.zeros((min(2 * k, self.n) - k, self._rows.shape[1]))])
            self._views()

    def buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """(the rows, the last step's velocity) for the compiled step, which adds rows k, k + 1, ...
        (``kernels.record_row``); then k is set."""
        return self._rows, self._prev_v

    def trimmed(self) -> dict[str, np.ndarray]:
        return {key: arr[: self.k].copy() for key, arr in self.data.items()}


#: Steps each derivative is smoothed over (5 ms at 1 kHz).
SMOOTH_STEPS = 5


def motion_derivatives(p: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(acceleration, jerk) (N, 3) [m/s^2, m/s^3] of the end-effector positions p (N, 3) [m] at
    step dt [s]: velocity and acceleration each smoothed over 5 ms (sensor-free numbers)."""
    kernel = np.ones(SMOOTH_STEPS) / SMOOTH_STEPS
    smooth = (lambda x: np.stack([np.convolve(x[:, i], kernel, "same") for i in range(3)], 1)) \
        if len(p) > 2 * SMOOTH_STEPS else (lambda x: x)  # a trial that failed at once has no samples
    vel = smooth(np.gradient(p, dt, axis=0) if len(p) > 2 else np.zeros_like(p))
    a3 = smooth(np.gradient(vel, dt, axis=0) if len(p) > 2 else np.zeros_like(vel))
    return a3, (np.gradient(a3, dt, axis=0) if len(p) > 2 else np.zeros_like(a3))


def motion_peaks(s: dict[str, np.ndarray], dt: float) -> tuple[float, float]:
    """(peak acceleration [m/s^2], peak jerk [m/s^3]) of the end-effector from a trial's recorded
    positions ``s["p"]`` (step dt [s]; :func:`motion_derivatives`), without the first and last
    5 ms; ``s["a"]`` is replaced by |xdd| (Recorder.FIELDS)."""
    k = SMOOTH_STEPS
    a3, j3 = motion_derivatives(s["p"], dt)
    s["a"] = np.linalg.norm(a3, axis=1)
    edge = slice(k, -k) if len(s["p"]) > 2 * k + 2 else slice(None)
    return (float(np.max(np.linalg.norm(a3[edge], axis=1), initial=0.0)),
            float(np.max(np.linalg.norm(j3[edge], axis=1), initial=0.0)))
