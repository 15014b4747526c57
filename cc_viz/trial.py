"""One trial of a changing-contact task at 1 kHz: plan, phase machine, contact detection, record.

Per segment of the target trajectory P the trial plans, from the current beliefs, where the path
enters each pending contact's anticipated region (p_c, Eq. 5) and retimes the segment (Eq. 7) so
the path speed reaches the approach velocity exactly at p_c while the controller output blends
into the low-gain transition controller over the same window (Eq. 6). Then, per contact:

    default -> blending in -> transition (approach velocity) -> contact detected (F/T, debounced)
    -> impact force measured -> stable contact -> blending out, force control on the contact normal

An early contact cuts its segment short (the next segment starts where the tool stopped); a late
one extends the segment along its direction at the approach velocity until contact; leaving the
region without contact blends back out. A trial that exceeds its timeout (simulated time) ends
with a status saying which contact never came; one whose simulation diverges (non-finite or
exploding joint state) or whose torques stay saturated ends at once with status "aborted: why".

Learning is not done here: the trial returns a ``TrialRecord`` (measurements, impact forces,
metrics, time series) and ``experiment`` updates the beliefs and approach velocities from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cc_viz import prediction, retiming, robot
from cc_viz.controller import Impedance, Reference, TaskSpaceController, blend, clip_torque
from cc_viz.dynamics import ArmDynamics
from cc_viz.forward_model import ForwardModel
from cc_viz.phases import BLENDING, CONTACT, DEFAULT, PHASE_NAMES, TRANSITION  # noqa: F401 (re-exported)
from cc_viz.rotations import quat_to_matrix
from cc_viz.sim import Simulator
from cc_viz.trajectory import Waypoint, build_trajectory

CONTROLLERS = ("framework", "reactive", "cautious")
# Faults that abort a trial: joint speeds (norm of all seven) far beyond the Panda's limits (all
# seven at their limits make 6.3 rad/s), or every step at a torque limit for this long (the
# controller has lost the arm).
MAX_JOINT_SPEED_RADPS = 10.0
MAX_SATURATION_S = 0.05
SATURATED = 0.999 * robot.TORQUE_LIMITS_NM
_ZERO3 = np.zeros(3)
HIGH_FORCE_FACTOR = 3.0  # a force this many times the threshold blocks the tool: no gate asked
TOUCH_TRAVEL_M = 0.005  # a "touch" the tool moves on from by this much was none [m]
TOUCH_LOOKBACK = 150  # steps (ms) before first touch the touch speed is taken from (the settle time)
BASELINE_S = 0.1  # time constant of the force baseline that first touch is measured against [s]


@dataclass(frozen=True)
class Segment:
    """One segment of P and the contact it is expected to end in (None: free motion)."""

    waypoint: Waypoint
    contact: str | None = None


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
    settle_s: float = 0.1
    gate_chi2: float = 16.27
    gate_slack_m: float = 0.02
    confirm_s: float = 0.1
    late_limit_m: float = 0.15
    slide_start_m: float = 0.01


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
    belief_mean_m: np.ndarray | None = None        # the belief the trial planned with
    belief_std_m: np.ndarray | None = None
    entered_region: bool = False
    touch_time_s: float = float("nan")             # first touch (filtered force > touch level)
    touch_velocity_mps: float = float("nan")       # measured speed along the approach at first touch
    outside_gate: bool = False                     # detected, but far outside the belief's gate
    peak_force_n: float = 0.0                      # highest filtered force along its approach [N]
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
    series: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    region_entries: list[tuple[str, float]] = field(default_factory=list)  # (contact, time) entered


class _Recorder:
    """Per-step arrays, preallocated and doubled when full (up to the timeout), trimmed at the end."""

    FIELDS = {"t": 1, "p_cmd": 3, "p": 3, "p_nominal": 3, "v_cmd": 1, "v_plan": 1, "v_nominal": 1, "v": 1,
              "a": 1, "force": 3, "alpha": 1, "phase": 1}
    INITIAL_STEPS = 16384  # ~16 s at 1 kHz: most trials never grow

    def __init__(self, n: int):
        self.n, self.k = n, 0
        size = min(n, self.INITIAL_STEPS)
        self.data = {k: np.zeros((size, d)) if d > 1 else np.zeros(size) for k, d in self.FIELDS.items()}

    def add(self, t, p_cmd, p, p_nominal, v_plan, v_nominal, v, a, force, alpha, phase) -> None:
        """One step's values (positional: this runs every step)."""
        k = self.k
        if k >= self.n:
            return
        d = self.data
        if k == len(d["t"]):
            size = min(2 * k, self.n)
            d = self.data = {key: np.concatenate([arr, np.zeros((size - k,) + arr.shape[1:])])
                             for key, arr in d.items()}
        d["t"][k] = t
        d["p_cmd"][k] = p_cmd
        d["p"][k] = p
        d["p_nominal"][k] = p_nominal
        d["v_cmd"][k] = d["v_plan"][k] = v_plan  # the command is the plan (kept for readers of both)
        d["v_nominal"][k] = v_nominal
        d["v"][k] = v
        d["a"][k] = a
        d["force"][k] = force
        d["alpha"][k] = alpha
        d["phase"][k] = phase
        self.k = k + 1

    def trimmed(self) -> dict[str, np.ndarray]:
        return {key: arr[: self.k].copy() for key, arr in self.data.items()}


@dataclass(frozen=True)
class _ContactState:
    """Force axes and contact mode of the current segment and the contacts made so far."""

    axes: np.ndarray         # (3,) bool: force-controlled world axes
    any_axes: bool
    motion_axes: np.ndarray  # (3,) bool: the others
    in_contact: bool         # any earlier contact made (its friction is predicted and cancelled)
    force: np.ndarray        # (3,) force to apply along the axes [N]
    mode: str                # forward-model mode: the surfaces touched, e.g. "table+wall"



class _Alpha:
    """Controller activation alpha in [0, 1] as a linear ramp between two levels (Eq. 6)."""

    def __init__(self) -> None:
        self.a0, self.a1, self.t0, self.T = 0.0, 0.0, 0.0, 1.0

    def value(self, t: float) -> float:
        u = min(max((t - self.t0) / self.T, 0.0), 1.0) if self.T > 0 else 1.0
        return self.a0 + (self.a1 - self.a0) * u

    def ramp(self, t: float, target: float, duration: float) -> None:
        self.a0, self.a1, self.t0, self.T = self.value(t), target, t, max(duration, 0.0)

    def set(self, target: float, t: float = 0.0) -> None:
        self.a0 = self.a1 = target
        self.t0, self.T = t, 0.0


def _axis_of(direction: np.ndarray) -> int:
    return int(np.argmax(np.abs(direction)))


class Trial:
    """Runs one trial on a simulator. Construct, then ``run()`` (or ``step()`` repeatedly).

    Args:
        sim: the simulator, reset to the start configuration by the caller.
        dyn: Pinocchio dynamics of the arm.
        segments: the target trajectory P as segments.
        start_position, start_quat_wxyz: the pose P starts from.
        beliefs: contact name -> Belief the trial plans with.
        approach_velocity: contact name -> approach velocity [m/s] for this trial.
        settings: trial parameters.
        controller: "framework" | "reactive" | "cautious".
        posture: null-space posture [rad] (the start configuration).
        forward_model: carried across trials (it is learned online, per contact mode).
    """

    def __init__(self, sim: Simulator, dyn: ArmDynamics, segments: list[Segment], start_position, start_quat_wxyz,
                 beliefs: dict[str, prediction.Belief], approach_velocity: dict[str, float],
                 settings: Settings, controller: str = "framework", posture=None,
                 forward_model: ForwardModel | None = None):
        if controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
        self.sim, self.dyn, self.segments, self.settings, self.kind = sim, dyn, segments, settings, controller
        self.beliefs, self.v_approach = beliefs, approach_velocity
        posture = sim.joint_state()[0] if posture is None else posture
        self.ctl_default = TaskSpaceController(settings.impedance, posture=posture)
        self.ctl_transition = TaskSpaceController(settings.transition_impedance, posture=posture)
        self.fm = forward_model if forward_model is not None else ForwardModel()
        self._uses_fm = controller == "framework"
        self.nominal = build_trajectory(start_position, start_quat_wxyz, [s.waypoint for s in segments], dt=sim.dt)
        self.order = [s.contact for s in segments if s.contact]
        self.results = {name: ContactResult(name=name, approach_velocity_mps=approach_velocity[name],
                                            belief_mean_m=beliefs[name].mean.copy(), belief_std_m=beliefs[name].std.copy())
                        for name in self.order}
        self.rec = _Recorder(int(settings.timeout_s / sim.dt) + 2)
        self.alpha = _Alpha()
        if controller == "cautious":
            self.alpha.set(1.0)
        self.contact_axes = np.zeros(3, dtype=bool)   # normals of contacts made so far
        self.contact_force = np.zeros(3)              # force applied along them [N]
        self.region_entries: list[tuple[str, float]] = []
        self.status: str | None = None
        self.t = 0.0
        self.seg_index = -1
        self.p_target = np.asarray(start_position, float).copy()
        self.R_target = quat_to_matrix(np.asarray(start_quat_wxyz, float))
        self._above_since: float | None = None
        self._prev_v = np.zeros(3)
        self._prev_a = None
        self._time_in_transition = 0.0
        self._saturated_steps = 0
        self._f_filt = self._f_base = 0.0  # filtered force along the motion, its baseline [N]
        self._v_along = 0.0                # measured speed along the segment [m/s]
        self._v_free = 0.0                 # ... coming in, before first touch [m/s]
        self._p_along = self._touch_p = 0.0  # tool position along the segment, now and at touch [m]
        self._v_recent = np.zeros(TOUCH_LOOKBACK)
        self._v_k = 0
        self._f_before = np.zeros(3)       # the correction of the force before this contact [N]
        self._touch_q: np.ndarray | None = None  # measured joint angles at first touch
        self._candidate_rejected: str | None = None
        self._ext_s = self._ext_v = 0.0    # late-contact extension: distance [m], speed [m/s]
        self._ext_started = False
        self._cstate: _ContactState | None = None
        self._ref = Reference(position=self.p_target, rotation=self.R_target)  # updated in place each step
        self._start_segment(0)

    # ------------------------------------------------------------------ planning
    def _pending(self) -> str | None:
        for name in self.order:
            if not self.results[name].detected:
                return name
        return None

    def _start_segment(self, i: int) -> None:
        self.seg_index = i
        self._cstate = None
        if i >= len(self.segments):
            return
        seg = self.segments[i]
        self.seg_start_t = self.t
        self.seg_start_p = self.p_target.copy()
        self.seg_R = quat_to_matrix(seg.waypoint.quat_wxyz)
        delta = seg.waypoint.position - self.seg_start_p
        self.seg_length = float(np.linalg.norm(delta))
        self.seg_dir = delta / self.seg_length if self.seg_length > 1e-9 else np.zeros(3)
        self.seg_expects = seg.contact if (seg.contact and not self.results[seg.contact].detected) else None
        self.seg_contact_t: float | None = None
        self.seg_timing = None
        self._reset_touch()
        self._ext_s = self._ext_v = 0.0
        self._ext_started = False
        self._s_path = 0.0
        self._seg_p0: float | None = None  # tool position along the segment at its start [m]
        if self.seg_length <= 1e-9:
            return  # a hold: stay put for the segment's duration
        one = build_trajectory(self.seg_start_p, seg.waypoint.quat_wxyz, [seg.waypoint], dt=self.sim.dt)
        events, self.seg_regions = self._events(one)
        end = "clip" if self.seg_expects else "stop"
        self.seg_timing = retiming.retime(one.t, one.s, events, v_nom=one.speed, dt=self.sim.dt, end=end)
        self._windows = [self._release_on_time(w, events) for w in self.seg_timing.windows]
        if self.kind == "cautious":
            self._windows = []

    def _release_on_time(self, w: retiming.Window, events: list) -> retiming.Window:
        """A release the retimer skipped or squeezed (no speed change needed, or no room before
        the path's end) still blends the controller back out: over T from where the path leaves
        the region."""
        if w.kind != "release" or w.duration >= self.settings.transition_time_s:
            return w
        timing = self.seg_timing
        s_e = events[w.event_index].s_e
        t0 = float(timing.t[min(int(np.searchsorted(timing.s, s_e)), len(timing.t) - 1)])
        T = self.settings.transition_time_s
        return w._replace(t_start=t0, t_end=t0 + T, duration=T)

    def _events(self, one) -> tuple[list, list]:
        """Approach/Release events for this segment from the pending contact's region."""
        pending = self._pending()
        T = self.settings.transition_time_s
        if pending is None or self.kind == "reactive":
            return [], []
        v2 = self.v_approach[pending]
        if self.kind == "cautious":
            return [retiming.Approach(s_c=float(one.s[1]), v2=v2, T=T)], []
        belief = planning_belief(self.beliefs[pending], v2 * self.settings.settle_s, self.settings.lam)
        events, regions, start = [], [], 0
        path = prediction.along_motion_axes(one.position, belief,
                                            self.segments[self.seg_index].waypoint.force_axes | self.contact_axes)
        while start < len(one.s):
            cross = prediction.region_crossing(path, belief, self.settings.lam, start)
            if cross.enter is None:
                break
            regions.append((pending, cross.enter, cross.exit))
            # Entering at the segment's start (still or already inside) also caps the speed at v2.
            events.append(retiming.Approach(s_c=float(one.s[cross.enter]), v2=v2, T=T))
            if cross.exit is None:
                break
            events.append(retiming.Release(s_e=float(one.s[cross.exit]), T=T))
            start = cross.exit + 1
        return events, regions

    # ------------------------------------------------------------------ one control step
    def _reference(self) -> tuple[np.ndarray, float, float]:
        """Target position [m], path speed [m/s] and path acceleration [m/s^2] from the plan."""
        tau = self.t - self.seg_start_t
        if self.seg_contact_t is not None or self.seg_length <= 1e-9:
            return self.p_target, 0.0, 0.0
        timing = self.seg_timing
        if tau <= timing.t_end:
            # The plan is sampled on the control grid (step dt from the segment's start): read the
            # sample, no interpolation.
            k = min(int(round(tau / timing.dt)), len(timing.t) - 1)
            s, v, a = float(timing.s[k]), float(timing.v[k]), float(timing.a[k])
            self._s_path = s
        elif self.seg_expects is not None:
            s, v, a = self._extend(tau - timing.t_end)
        else:
            s, v, a = timing.s_total, 0.0, 0.0
        return self.seg_start_p + self.seg_dir * s, v, a

    def _extend(self, t_ext: float) -> tuple[float, float, float]:
        """Late contact: past the segment's end, go on along it, the speed changing smoothly
        (Eq. 7) from the plan's last to the approach velocity over T, in the transition phase."""
        st, timing = self.settings, self.seg_timing
        v_end, v2 = float(timing.v[-1]), self.v_approach[self.seg_expects]
        if not self._ext_started:
            self._ext_started = True
            self._ext_v = v_end
            if self.kind == "framework" and self.alpha.a1 < 1.0:
                self.alpha.ramp(self.t, 1.0, st.transition_time_s)
                self.results[self.seg_expects].entered_region = True
        u = min(t_ext / st.transition_time_s, 1.0)
        v = float(retiming.velocity_profile(u, v_end, v2)) if 0.0 < u < 1.0 else (v_end if u <= 0.0 else v2)
        a = (v - self._ext_v) / self.sim.dt
        self._ext_v = v
        self._ext_s += v * self.sim.dt
        return timing.s_total + self._ext_s, v, a

    def _update_alpha_from_plan(self) -> None:
        """Start the ramps of the plan's windows when their time comes (framework only)."""
        if self.kind != "framework" or self.seg_timing is None or self.seg_contact_t is not None:
            return
        tau = self.t - self.seg_start_t
        while self._windows and self._windows[0].t_start <= tau + 1e-12:
            w = self._windows.pop(0)
            if w.kind == "approach":
                if self.alpha.a1 >= 1.0:  # already in (or blending into) the transition phase
                    continue
                self.alpha.ramp(self.t, 1.0, w.t_end - w.t_start)
                self.region_entries.append((self._pending() or "", self.t + (w.t_end - w.t_start)))
                if self._pending():
                    self.results[self._pending()].entered_region = True
            elif w.kind == "release":
                self.alpha.ramp(self.t, 0.0, w.t_end - w.t_start)

    def step(self) -> bool:
        """One 1 ms control step; returns False when the trial is over."""
        if self.status is not None:
            return False
        sim, st = self.sim, self.settings
        if self.seg_index >= len(self.segments):
            self.status = "ok"
            return False
        if self.t > st.timeout_s:
            missing = [n for n in self.order if not self.results[n].detected]
            self.status = (f"timeout after {st.timeout_s:.1f} s: contact {missing[0]!r} never detected" if missing
                           else f"timeout after {st.timeout_s:.1f} s")
            return False
        if self._ext_s > st.late_limit_m:
            self.status = (f"missed: contact {self.seg_expects!r} not found within {st.late_limit_m:.2f} m "
                           "past its segment's end")
            return False
        q, qd = sim.joint_state()
        fault = self._fault(q, qd)
        if fault:
            self.status = f"aborted: {fault}"
            return False

        self._update_alpha_from_plan()
        p_ref, v_path, a_path = self._reference()
        c = self._contact_state()
        ref = self._ref
        ref.position = p_ref
        ref.rotation = self.seg_R
        ref.velocity[:3] = self.seg_dir * v_path
        ref.acceleration[:3] = self.seg_dir * a_path
        ref.force_axes, ref.force_n = c.axes, c.force

        terms = self.dyn.update(q, qd)
        xd = terms.xd[:3]
        f_meas = sim.measured_force()
        alpha = self.alpha.value(self.t)
        # Learn only while no contact change is expected (paper Sec. 5): in the transition phase the
        # tool may be pushing on the very surface it is looking for, and the model would absorb it.
        # The forward model is the framework's (Sec. 5): the baselines are plain impedance control.
        if self._uses_fm:
            learn = self.seg_contact_t is None and alpha == 0.0
            f_hat = self.fm.step(c.mode, xd, float(np.abs(f_meas[c.axes]).sum()) if c.any_axes else 0.0,
                                 f_meas, sim.dt, learn=learn)
            h_ff = self.fm.feed_forward(f_hat, c.motion_axes) if c.in_contact else None
        else:
            f_hat, h_ff = _ZERO3, None
        if alpha < 1.0:
            u1 = self.ctl_default.compute(terms, q, qd, ref, f_meas, sim.dt, h_ff=h_ff,
                                          stiffness_scale=self.fm.stiffness_scale if self._uses_fm else 1.0)
        if alpha > 0.0:
            u2 = self.ctl_transition.compute(terms, q, qd, ref, f_meas, sim.dt, h_ff=h_ff)
        u = u1 if alpha == 0.0 else u2 if alpha == 1.0 else clip_torque(blend(u1, u2, alpha))
        self._saturated_steps = self._saturated_steps + 1 if np.count_nonzero(np.abs(u) >= SATURATED) else 0
        sim.step(u)
        self.t += sim.dt

        # Contact detection along the motion, with the force predicted for existing contacts removed.
        self._f_corrected = f_meas - f_hat if c.in_contact else f_meas
        if self.seg_contact_t is None:  # after detection the model of the new mode would skew it
            self._f_before = self._f_corrected - f_meas
        self._p_along = float(terms.p.dot(self.seg_dir))
        if self._seg_p0 is None:
            self._seg_p0 = self._p_along
        self._measure_touch(f_meas + self._f_before, float(xd.dot(self.seg_dir)), v_path)
        self._detect(self._f_corrected, v_path, float(xd.dot(self.seg_dir)))
        self._advance_segment()

        phase = (CONTACT if self.seg_contact_t is not None else
                 TRANSITION if alpha >= 1.0 else BLENDING if alpha > 0.0 else DEFAULT)
        if alpha > 0.0:
            self._time_in_transition += sim.dt
        p_nominal, v_nominal = self._nominal_at(self.t)
        dv = xd - self._prev_v
        self.rec.add(self.t, p_ref, terms.p, p_nominal, v_path, v_nominal, math.sqrt(xd.dot(xd)),
                     math.sqrt(dv.dot(dv)) / sim.dt if self.rec.k else 0.0,
                     -sim.scene.external_force_world(sim.data), alpha, phase)
        self._prev_v = xd.copy()
        return True

    def _contact_state(self) -> "_ContactState":
        """What changes only when a segment starts or a contact is made (both reset the cache)."""
        if self._cstate is None:
            wp = self.segments[self.seg_index].waypoint
            axes = wp.force_axes | self.contact_axes
            self._cstate = _ContactState(
                axes=axes, any_axes=bool(axes.any()), motion_axes=~axes, in_contact=bool(self.contact_axes.any()),
                force=np.where(wp.force_axes, wp.target_force_n, self.contact_force),
                mode="+".join(sorted(self._surfaces_in_contact())) or "free")
        return self._cstate

    def _fault(self, q: np.ndarray, qd: np.ndarray) -> str | None:
        """Why the simulation cannot go on (checked every step), or None."""
        speed2 = qd.dot(qd)
        if not (math.isfinite(q.dot(q)) and math.isfinite(speed2)):  # a NaN or inf anywhere
            return "simulation diverged (non-finite joint state)"
        if speed2 > MAX_JOINT_SPEED_RADPS**2:
            return (f"simulation diverged (joint speed {math.sqrt(speed2):.1f} rad/s > "
                    f"{MAX_JOINT_SPEED_RADPS:g})")
        if self._saturated_steps * self.sim.dt >= MAX_SATURATION_S:
            return f"torques saturated for {MAX_SATURATION_S * 1000:.0f} ms"
        return None

    def _nominal_at(self, t: float) -> tuple[np.ndarray, float]:
        """P's position [m] and speed [m/s] on its original timeline at t [s].

        Interpolates P's own samples (its closed-form ``sample`` costs more than a control
        step). They are uniform only within a segment (step D_k / round(D_k / dt)), so the
        sample is searched for, not computed from t / dt.
        """
        nom = self.nominal
        i = int(nom.t.searchsorted(t))
        if i <= 0:
            return nom.position[0], float(nom.speed[0])
        if i >= len(nom.t):
            return nom.position[-1], float(nom.speed[-1])
        w = (t - nom.t[i - 1]) / (nom.t[i] - nom.t[i - 1])
        return ((1 - w) * nom.position[i - 1] + w * nom.position[i],
                float((1 - w) * nom.speed[i - 1] + w * nom.speed[i]))

    def _surfaces_in_contact(self) -> list[str]:
        return [r.surface for r in self.results.values() if r.detected and r.surface]

    def _reset_touch(self) -> None:
        self._f_filt = self._f_base = 0.0
        self._v_recent[:] = 0.0
        self._touch_q = None
        self._above_since = None
        self._candidate_rejected = None

    def _measure_touch(self, f_corrected: np.ndarray, v_along: float, v_path: float) -> None:
        """The one impact-force measurement. The force along the motion (existing contacts'
        prediction removed) is low-pass filtered; a slow baseline of it follows what sliding on the
        existing contacts leaves (friction the forward model has not learned yet) while the tool
        slides freely (in free space it is zero: the sensor is bias-corrected). First touch is
        where the filtered force first rises ``touch_level_n`` above the baseline; the impact force
        is the peak of that rise over ``impact_window_s`` from first touch. A touch after which the
        tool moves on by more than TOUCH_TRAVEL_M was not one (noise, friction)."""
        name = self.seg_expects
        if name is None:
            return
        st, r = self.settings, self.results[name]
        self._v_along = v_along
        along = -float(f_corrected @ self.seg_dir)
        self._f_filt += (along - self._f_filt) * min(self.sim.dt / st.force_filter_s, 1.0)
        rise = self._f_filt - self._f_base
        if self.seg_contact_t is None:
            if self._touch_q is None:
                # The speed it comes in with: the fastest of the last TOUCH_LOOKBACK steps (a
                # slow touch may stop the tool before the force reaches the touch level).
                self._v_recent[self._v_k % TOUCH_LOOKBACK] = v_along
                self._v_k += 1
                self._v_free = float(self._v_recent.max())
                if rise > st.touch_level_n:
                    r.touch_time_s, r.touch_velocity_mps, r.impact_force_n = self.t, self._v_free, rise
                    self._touch_q = self.sim.measured_joint_angles()
                    self._touch_p = self._p_along
                elif self.contact_axes.any() and v_along >= 0.5 * v_path:
                    self._f_base += (self._f_filt - self._f_base) * min(self.sim.dt / BASELINE_S, 1.0)
            elif self._above_since is None and self._p_along - self._touch_p > TOUCH_TRAVEL_M:
                self._touch_q = None
                self._f_base = min(self._f_filt, self._f_base + rise)
                r.touch_time_s = r.touch_velocity_mps = r.impact_force_n = float("nan")
        if rise > r.peak_force_n:
            r.peak_force_n = rise
        if self._touch_q is not None and self.t - r.touch_time_s <= st.impact_window_s:
            r.impact_force_n = max(r.impact_force_n, rise)

    def _detect(self, f_corrected: np.ndarray, v_path: float, v_along: float) -> None:
        """Contact = a force along the motion above the threshold (debounced) that existing
        contacts do not explain, with the tool stopped by it, near where the belief expects it;
        one far from the belief must block the tool for ``confirm_s`` to count."""
        st, name = self.settings, self.seg_expects
        if name is None or self.seg_contact_t is not None:
            return
        # The environment's reaction opposes the motion. While already in contact friction does
        # too; an obstacle, unlike friction, stops the tool: it must lag the path speed by half.
        along = -float(f_corrected @ self.seg_dir)
        in_contact = bool(self.contact_axes.any())
        stopped = not in_contact or (v_path > 1e-3 and v_along < 0.5 * v_path)
        # A force no friction makes: the tool is blocked, wherever the belief says (a slide's start
        # included, where a tool held by friction also looks stopped).
        blocked = along > HIGH_FORCE_FACTOR * st.contact_threshold_n
        if in_contact and self._p_along - self._seg_p0 < st.slide_start_m and not blocked:
            self._above_since = None
            return
        if along > st.contact_threshold_n and stopped:
            if self._above_since is None:
                self._above_since = self.t
            held = self.t - self._above_since
            if held >= st.debounce_s:
                d2 = self._innovation(name)
                if blocked and d2 > st.gate_chi2:
                    self.results[name].outside_gate = True
                    self._on_contact(name)
                elif d2 <= st.lam or blocked:  # where the belief expects it
                    self._on_contact(name)
                elif d2 <= st.gate_chi2 and held >= 0.5 * st.confirm_s:  # away from it: held longer
                    self._on_contact(name)
                elif held >= st.confirm_s:  # far outside the gate: only a tool blocked this long
                    self.results[name].outside_gate = True
                    self._on_contact(name)
                else:
                    self._candidate_rejected = ("outside the belief's gate, and the tool moved on" if d2 > st.gate_chi2
                                                else "outside the region, and the tool moved on")
            return
        if self._above_since is not None and self.t - self._above_since >= st.debounce_s:
            self._reject(name, self._candidate_rejected or "force without the tool stopped")
        self._above_since = None
        self._candidate_rejected = None

    def _reject(self, name: str, reason: str) -> None:
        rejected = self.results[name].rejected
        if len(rejected) < 20:  # a bounded log: sliding friction can do this repeatedly
            rejected.append((round(self.t, 4), reason))

    def _innovation(self, name: str) -> float:
        """Squared Mahalanobis distance of the measured tool position from the belief the trial
        planned with, its covariance widened by the gate's slack."""
        b = self.beliefs[name]
        y = self.dyn.forward(self.sim.measured_joint_angles())[0]
        v = y - b.mean
        S = b.cov + self.settings.gate_slack_m**2 * np.eye(3)
        return float(v @ np.linalg.solve(S, v))

    def _on_contact(self, name: str) -> None:
        sim, r = self.sim, self.results[name]
        r.detected, r.time_s = True, self.t
        if self._touch_q is None:  # the filtered force had not reached the touch level yet
            r.touch_time_s, r.impact_force_n = self.t, max(self._f_filt - self._f_base, 0.0)
            r.touch_velocity_mps = self._v_free
            self._touch_q = sim.measured_joint_angles()  # the impact window runs from here
        q_meas = self._touch_q if self._touch_q is not None else sim.measured_joint_angles()
        r.measured_position_m = self.dyn.forward(q_meas)[0]  # where it first touched
        r.true_position_m = sim.ee_position()
        known = set(self._surfaces_in_contact())
        for surface, point in sim.tool_contacts():  # the surface just hit: one not touched before
            if surface not in known:
                r.surface, r.contact_point_m = surface, point
                break
        self.seg_contact_t = self.t
        self._cstate = None  # a new surface and force axis
        self.p_target = sim.ee_position()  # hold where the tool stopped (cuts the segment short)
        ax = _axis_of(self.seg_dir)
        self.contact_axes[ax] = True
        nxt = self.segments[self.seg_index + 1].waypoint if self.seg_index + 1 < len(self.segments) else None
        push = np.sign(self.seg_dir[ax]) * self.settings.hold_force_n
        self.contact_force[ax] = nxt.target_force_n[ax] if nxt is not None and nxt.force_axes[ax] else push
        if self.kind == "reactive":
            self.alpha.set(1.0, self.t)  # hard switch to the low gains on detection

    def _advance_segment(self) -> None:
        st = self.settings
        tau = self.t - self.seg_start_t
        if self.seg_contact_t is not None:
            dt_c = self.t - self.seg_contact_t
            if dt_c >= st.stable_contact_s:
                if self.kind == "reactive":
                    self.alpha.set(0.0, self.t)
                elif self.kind == "framework":
                    self.alpha.ramp(self.t, 0.0, st.transition_time_s)
                self._start_segment(self.seg_index + 1)
            return
        if self.seg_length <= 1e-9:
            if tau >= self.segments[self.seg_index].waypoint.duration_s:
                self._start_segment(self.seg_index + 1)
            return
        if self.seg_expects is None and tau >= self.seg_timing.t_end:
            self.p_target = self.segments[self.seg_index].waypoint.position.copy()
            self._start_segment(self.seg_index + 1)

    def run(self) -> TrialRecord:
        while self.step():
            pass
        return self.record()

    def record(self) -> TrialRecord:
        s = self.rec.trimmed()
        dt = self.sim.dt
        speed = s["v"]
        # Acceleration and jerk of the end-effector, smoothed over 5 ms to keep sensor-free numbers.
        k = 5
        kernel = np.ones(k) / k
        smooth = (lambda x: np.stack([np.convolve(x[:, i], kernel, "same") for i in range(3)], 1)) \
            if len(speed) > 2 * k else (lambda x: x)  # a trial that failed at once has no samples
        vel = smooth(np.gradient(s["p"], dt, axis=0) if len(speed) > 2 else np.zeros_like(s["p"]))
        a3 = smooth(np.gradient(vel, dt, axis=0) if len(speed) > 2 else np.zeros_like(vel))
        j3 = np.gradient(a3, dt, axis=0) if len(speed) > 2 else np.zeros_like(a3)
        s["a"] = np.linalg.norm(a3, axis=1)
        edge = slice(k, -k) if len(speed) > 2 * k + 2 else slice(None)
        return TrialRecord(
            status=self.status or "running",
            controller=self.kind,
            completion_time_s=self.t,
            transition_time_s=self._time_in_transition,
            tracking_error_m=float(np.mean(np.linalg.norm(s["p_cmd"] - s["p"], axis=1))) if len(speed) else 0.0,
            timeline_error_m=float(np.mean(np.linalg.norm(s["p_nominal"] - s["p"], axis=1))) if len(speed) else 0.0,
            peak_acceleration_mps2=float(np.max(np.linalg.norm(a3[edge], axis=1), initial=0.0)),
            peak_jerk_mps3=float(np.max(np.linalg.norm(j3[edge], axis=1), initial=0.0)),
            peak_force_n=float(np.max(np.linalg.norm(s["force"], axis=1), initial=0.0)),
            contacts=[self.results[n] for n in self.order],
            series=s,
            region_entries=list(self.region_entries),
        )


def planning_belief(belief: prediction.Belief, floor_m: float, lam: float) -> prediction.Belief:
    """The belief the plan tests the path against: its covariance widened so that the region's
    radius is at least ``floor_m`` [m] (the settle distance at the approach velocity)."""
    return prediction.Belief(belief.mean, belief.cov + (floor_m**2 / lam) * np.eye(3))
