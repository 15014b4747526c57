"""One trial of a changing-contact task at 1 kHz: plan, phase machine, contact detection, record.

Per segment of the target trajectory P the trial plans, from the current beliefs, where the path
enters each pending contact's anticipated region (p_c, Eq. 5) and retimes the segment (Eq. 7) so
the path speed reaches the approach velocity exactly at p_c while the controller output blends
into the low-gain transition controller over the same window (Eq. 6). Then, per contact:

    default -> blending in -> transition (approach velocity) -> contact detected (F/T, debounced)
    -> impact force measured (then the press on the contact normal) -> stable contact
    -> blending out, force control on the contact normal

An early contact cuts its segment short (the next segment starts where the tool stopped); a late
one extends the segment along its direction at the approach velocity until contact (at most
``late_limit_m``, and not where the stretched arm's task-space inertia passes
MAX_SEARCH_INERTIA_KG: then the contact is missed); leaving the
region without contact blends back out. A touch before the blend into the low gains is complete
(a contact the plan did not expect there) starts the framework's touch reflex: the low gains at
once, and on at the approach velocity until detection. A trial that exceeds its timeout (simulated time) ends
with a status saying which contact never came; one whose simulation diverges (non-finite or
exploding joint state) or whose torques stay saturated ends at once with status "aborted: why".

The plan of a segment is ``plan``'s (shared with the viewer), what differs between the
controllers is ``policies``', detection and the impact measurement are ``detection``'s. Learning
is not done here: the trial returns a ``TrialRecord`` (``records``: measurements, impact forces,
metrics, time series) and ``experiment`` updates the beliefs and approach velocities from it.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from cc_viz import detection, plan, policies, prediction, retiming, robot
from cc_viz.controller import Activation, BlendedLaw, TaskSpaceController
from cc_viz.dynamics import ArmDynamics
from cc_viz.fast import kernels
from cc_viz.forward_model import ForwardModel
from cc_viz.policies import CONTROLLERS  # noqa: F401 (re-exported)
from cc_viz.records import ContactResult, Recorder, TrialRecord, motion_peaks  # noqa: F401 (re-exported)
from cc_viz.phases import BLENDING, CONTACT, DEFAULT, PHASE_NAMES, TRANSITION  # noqa: F401 (re-exported)
from cc_viz.rotations import quat_to_matrix
from cc_viz.sim import Simulator
from cc_viz.trial_config import Segment, Settings  # noqa: F401 (re-exported)
from cc_viz.trajectory import build_trajectory

# Faults that abort a trial: joint speeds (norm of all seven) far beyond the Panda's limits (all
# seven at their limits make 6.3 rad/s), or every step at a torque limit for this long (the
# controller has lost the arm).
MAX_JOINT_SPEED_RADPS = 10.0
MAX_SATURATION_S = 0.05
# An unforeseen touch (before the plan's blend into the low gains is complete) is met faster than
# the approach velocity with stiff gains, which push on until detection confirms it (tens of ms):
# the collision reflex blends into the low gains in REFLEX_S [s] and goes on at the approach
# velocity instead. While sliding on earlier contacts friction can look like a touch, so there
# the tool must also lag the path (below REFLEX_LAG x its speed): an obstacle slows it at once.
# Only a fresh touch (at most REFLEX_FRESH_S old) starts it: a slow touch in the region that has
# not yet been detected when the plan blends back out is no unforeseen contact.
# Past its segment's end (the late-contact search, the reflex going on) the path is no part of
# P, which the task checks for reach: there the search stops where the arm's task-space inertia
# exceeds this [kg] (the arm stretched towards a singular pose: ~12 kg in the middle of the
# workspace; three_contacts' search past its obstacle diverged as it passed 1000).
MAX_SEARCH_INERTIA_KG = 100.0
REFLEX_S = 0.01
REFLEX_LAG = 0.85
REFLEX_FRESH_S = 0.02
SATURATED = 0.999 * robot.TORQUE_LIMITS_NM
_MAX_SPEED2 = MAX_JOINT_SPEED_RADPS**2
# Placeholders for what a plain-steps call does not read (typed as what it reads when it does).
_NO_PLAN_P, _NO_PLAN, _NO_DETECTOR = np.zeros((1, 3)), np.zeros(1), np.zeros(1)
_NO_PLAN.flags.writeable = False  # as the plan's samples are passed: one compiled signature


def _read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view of a (a plan's samples are read-only or not, as they were made: a
    compiled call types the two apart)."""
    v = a.view()
    v.flags.writeable = False
    return v


@dataclass(frozen=True)
class _ContactState:
    """Force axes and contact mode of the current segment and the contacts made so far."""

    axes: np.ndarray         # (3,) bool: force-controlled world axes
    in_contact: bool         # any earlier contact made (its friction is predicted and cancelled)
    force: np.ndarray        # (3,) force to apply along the axes [N]
    mode: str                # forward-model mode: the surfaces touched, e.g. "table+wall"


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

    #: Whether ``advance`` (and so ``run``) runs the plain steps compiled (``kernels.plain_steps``);
    #: False: every step by ``step``, whose Python calls a test can intercept (the same record).
    compiled_steps = True

    def __init__(self, sim: Simulator, dyn: ArmDynamics, segments: list[Segment], start_position, start_quat_wxyz,
                 beliefs: dict[str, prediction.Belief], approach_velocity: dict[str, float],
                 settings: Settings, controller: str = "framework", posture=None,
                 forward_model: ForwardModel | None = None):
        self.policy = policies.policy(controller)
        self.sim, self.dyn, self.segments, self.settings = sim, dyn, segments, settings
        self.beliefs, self.v_approach = beliefs, approach_velocity
        posture = sim.joint_state()[0] if posture is None else posture
        self.ctl_default = TaskSpaceController(settings.impedance, posture=posture)
        self.ctl_transition = TaskSpaceController(settings.transition_impedance, posture=posture)
        self.law = BlendedLaw(dyn, self.ctl_default, self.ctl_transition, SATURATED)
        self.fm = forward_model if forward_model is not None else ForwardModel()
        self._uses_fm = self.policy.uses_forward_model
        self.order = [s.contact for s in segments if s.contact]
        self.results = {name: ContactResult(name=name, approach_velocity_mps=approach_velocity[name],
                                            belief_mean_m=beliefs[name].mean.copy(), belief_std_m=beliefs[name].std.copy())
                        for name in self.order}
        n = int(settings.timeout_s / sim.dt) + 2
        self._dt = sim.dt  # read several times a step
        self.rec = Recorder(n, _known_columns(start_position, start_quat_wxyz, [s.waypoint for s in segments],
                                              self._dt, n), self._dt)
        self.alpha = Activation()
        self.alpha.set(self.policy.initial_alpha)
        self.contact_axes = np.zeros(3, dtype=bool)   # normals of contacts made so far
        self.contact_force = np.zeros(3)              # force applied along them [N]
        # A new contact's press (axis, force [N], from [s]): it waits for the impact window to end.
        self._press: tuple[int, float, float] | None = None
        self.region_entries: list[tuple[str, float]] = []
        self.status: str | None = None
        self.t = 0.0
        self.seg_index = -1
        self.p_target = np.asarray(start_position, float).copy()
        self.R_target = quat_to_matrix(np.asarray(start_quat_wxyz, float))
        self._time_in_transition = 0.0
        self._saturated_steps = 0
        self._f_before = np.zeros(3)       # the correction of the force before this contact [N]
        self._ext_s = self._ext_v = 0.0    # late-contact extension: distance [m], speed [m/s]
        self._ext_started = False
        self._reflex_s: float | None = None  # path position [m] of the touch reflex, once started
        self._reflex_touch_s = float("nan")   # the first touch that started it [s]
        self._s = 0.0                         # the reference's path position this step [m]
        self._cstate: _ContactState | None = None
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
        self.seg_expects = seg.contact if (seg.contact and not self.results[seg.contact].detected) else None
        self.seg_contact_t: float | None = None
        self._ext_s = self._ext_v = 0.0
        self._ext_started = False
        self._reflex_s = None
        self.seg_plan = p = plan.plan_segment(self.p_target.copy(), seg.waypoint, quat_to_matrix(seg.waypoint.quat_wxyz),
                                          self.seg_expects, self._events, self.settings.transition_time_s, self.sim.dt)
        # Read every step: plain attributes, not lookups through the plan.
        self.seg_start_p, self.seg_R, self.seg_dir, self.seg_length = p.start_m, p.rotation, p.direction, p.length_m
        self.seg_timing, self._windows = p.timing, list(p.windows)
        # The plan's samples as the reference reads them each step: the target positions of the
        # whole segment at once (the same products and sums), the rest as Python floats.
        tm = p.timing
        self._plan_p = self.seg_start_p + self.seg_dir * tm.s[:, None] if tm is not None and len(tm.s) else None
        self._plan_sva = (tm.s.tolist(), tm.v.tolist(), tm.a.tolist(), len(tm.t) - 1) if tm is not None else None
        e = self.seg_expects
        self.detector = None if e is None else detection.Detector(self.sim, self.dyn, self.settings, self.results[e],
                                                                   self.beliefs[e], p.direction)

    def _events(self, one) -> tuple[list, list, bool]:
        """The controller's retiming events and region intervals for the pending contact."""
        pending = self._pending()
        if pending is None:
            return [], [], True
        st = self.settings
        axes = plan.force_axes(self.segments[self.seg_index].waypoint, self.contact_axes)
        events, intervals, follow = self.policy.events_and_intervals(
            one, self.beliefs[pending], self.v_approach[pending], st.lam, axes, st.transition_time_s, st.settle_s)
        # The contact this segment ends in is believed past P's end: arrive there at the approach
        # velocity (the late-contact search goes on at it) instead of stopping and starting again.
        ends_inside = bool(intervals) and intervals[-1][1] is None
        if self.policy.approaches_past_end and pending == self.seg_expects and not ends_inside:
            if plan.region_beyond_end(one, self.beliefs[pending], self.v_approach[pending], st.lam, axes,
                                      st.late_limit_m, st.settle_s):
                events = [*events, retiming.Approach(s_c=float(one.s[-1]), v2=self.v_approach[pending],
                                                     T=st.transition_time_s)]
        return events, intervals, follow

    # ------------------------------------------------------------------ one control step
    def _reference(self) -> tuple[np.ndarray, float, float]:
        """Target position [m], path speed [m/s] and path acceleration [m/s^2] from the plan."""
        tau = self.t - self.seg_start_t
        if self._holding():
            return self.p_target, 0.0, 0.0
        timing = self.seg_timing
        if self._reflex_s is not None:  # the touch reflex: on at the approach velocity
            v = self.v_approach[self.seg_expects]
            self._reflex_s += v * self._dt
            return self.seg_start_p + self.seg_dir * self._reflex_s, v, 0.0
        if tau <= timing.t_end:
            # The plan is sampled on the control grid (step dt from the segment's start): read the
            # sample, no interpolation.
            ss, vs, as_, last = self._plan_sva
            k = round(tau / timing.dt)  # an int
            if k > last:
                k = last
            self._s = ss[k]
            return self._plan_p[k], vs[k], as_[k]
        elif self.seg_expects is not None:
            s, v, a = self._extend(tau - timing.t_end)
        else:
            s, v, a = timing.s_total, 0.0, 0.0
        self._s = s
        return self.seg_start_p + self.seg_dir * s, v, a

    def _holding(self) -> bool:
        """Whether the reference holds p_target (a contact made in the segment, or no length)."""
        return self.seg_contact_t is not None or self.seg_length <= 1e-9

    def _extend(self, t_ext: float) -> tuple[float, float, float]:
        """Late contact: past the segment's end, go on along it, the speed changing smoothly
        (Eq. 7) from the plan's last to the approach velocity over T, in the transition phase."""
        st, timing = self.settings, self.seg_timing
        v_end, v2 = float(timing.v[-1]), self.v_approach[self.seg_expects]
        if not self._ext_started:
            self._ext_started = True
            self._ext_v = v_end
            if self.policy.on_late(self.alpha, self.t, st.transition_time_s):
                self.results[self.seg_expects].entered_region = True
        u = min(t_ext / st.transition_time_s, 1.0)
        v = float(retiming.velocity_profile(u, v_end, v2)) if 0.0 < u < 1.0 else (v_end if u <= 0.0 else v2)
        a = (v - self._ext_v) / self._dt
        self._ext_v = v
        self._ext_s += v * self._dt
        return timing.s_total + self._ext_s, v, a

    def _update_alpha_from_plan(self) -> None:
        """Start the ramps of the plan's windows when their time comes (only the framework has any)."""
        if self.seg_timing is None or self.seg_contact_t is not None:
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
        self.status = self._end_status()
        if self.status is not None:
            return False
        q, qd = self.sim.joint_state()
        bad, speed2 = kernels.joint_fault(q, qd, _MAX_SPEED2)  # here, not in a method: it runs every step
        if bad or self._saturated_steps * self._dt >= MAX_SATURATION_S:
            self.status = f"aborted: {self._fault(bad, speed2)}"
            return False
        if self._windows:  # (only then can a window start)
            self._update_alpha_from_plan()
        if self._press is not None and self.t >= self._press[2]:
            self._apply_press()
        p_ref, v_path, a_path = self._reference()
        c = self._contact_state()
        if (self.seg_contact_t is None and self._past_end_m() > 0.0
                and np.linalg.eigvalsh(self.dyn.update(q, qd).Lambda)[-1] > MAX_SEARCH_INERTIA_KG):
            self.status = self._missed(self._past_end_m(), ", where the arm's reach ends")
            return False
        f_meas = self.sim.measured_force()
        alpha = self.alpha.value(self.t)
        f_hat = self._control(q, qd, p_ref, v_path, a_path, c, f_meas, alpha)
        terms = self.law.terms  # this step's, computed by the law
        self._detect(terms, c, f_meas, f_hat, v_path, alpha)
        self._advance_segment()
        self._record(terms, p_ref, v_path, alpha, q)
        return True

    def _end_status(self) -> str | None:
        """Why the trial ends before this step (done, timed out, missed), or None."""
        st = self.settings
        if self.seg_index >= len(self.segments):
            return "ok"
        if self.t > st.timeout_s:
            missing = [n for n in self.order if not self.results[n].detected]
            return (f"timeout after {st.timeout_s:.1f} s: contact {missing[0]!r} never detected" if missing
                    else f"timeout after {st.timeout_s:.1f} s")
        if self._past_end_m() > st.late_limit_m:
            return self._missed(st.late_limit_m)
        return None

    def _past_end_m(self) -> float:
        """How far [m] the reference has gone on past the segment's end looking for its contact
        (the late-contact extension, or the touch reflex going on past it); <= 0 if not past."""
        if self._reflex_s is None:
            return self._ext_s
        return max(self._ext_s, self._reflex_s - self.seg_timing.s_total)

    def _missed(self, within_m: float, why: str = "") -> str:
        """The status of a trial whose pending contact was not found within_m [m] past its end."""
        return f"missed: contact {self.seg_expects!r} not found within {within_m:.2f} m past its segment's end{why}"

    def _control(self, q, qd, p_ref: np.ndarray, v_path: float, a_path: float, c: "_ContactState",
                 f_meas: np.ndarray, alpha: float) -> np.ndarray:
        """Compute and apply this step's torques (one simulator step); the force the forward
        model predicts for the existing contacts (f_hat)."""
        # Learn only while no contact change is expected (paper Sec. 5): in the transition phase the
        # tool may be pushing on the very surface it is looking for, and the model would absorb it.
        # The forward model is the framework's (Sec. 5): the baselines are plain impedance control.
        fm = learn = None
        if self._uses_fm:
            learn = self.seg_contact_t is None and alpha == 0.0
            fm = self.fm.begin_step(c.mode, learn)
        saturated = self.law.step(q, qd, p_ref, v_path, a_path, f_meas, alpha, self._dt, fm, learn, c.in_contact)
        self._saturated_steps = self._saturated_steps + 1 if saturated else 0
        self.sim.step(self.law.u)
        self.t += self._dt
        return self.law.f_hat

    def _detect(self, terms, c: "_ContactState", f_meas: np.ndarray, f_hat: np.ndarray, v_path: float,
                alpha: float) -> None:
        """Contact detection along the motion, with the force predicted for existing contacts
        removed. The impact is measured against the existing contacts' prediction as it was at
        first touch (``_f_before``): after it the tool slows, and a velocity-dependent friction
        prediction would skew it."""
        if self.detector is None:  # a segment expecting no contact (a detector's first step sets _f_before)
            return
        self._detected(self.detector.step(self.t, self._f_before, f_meas, f_hat, terms.xd, terms.p, v_path,
                                          c.in_contact, self.seg_contact_t is None), c, v_path, alpha)

    def _detected(self, contact: bool, c: "_ContactState", v_path: float, alpha: float) -> None:
        """After the detector's step: the contact it accepted, or a touch that starts the reflex."""
        if contact:
            self._on_contact()
        elif (self._reflex_s is None and alpha < 1.0 and self.policy.touch_reflex and self.detector.touched
              and self._fresh_touch(self.t)
              and (not c.in_contact or (self.detector.v_along < REFLEX_LAG * v_path
                                        and not self.detector.at_slide_start(c.in_contact)))):
            self._start_reflex()

    def _fresh_touch(self, t: float) -> bool:
        """Whether the segment's first touch is recent enough at time t [s] to start the reflex."""
        return t - self.results[self.seg_expects].touch_time_s <= REFLEX_FRESH_S

    def _start_reflex(self) -> None:
        """A touch before the path slowed for it: blend into the low gains at once and go on at the
        approach velocity (the region's windows no longer apply) until detection decides."""
        self._reflex_s = self._s
        self._reflex_touch_s = self.results[self.seg_expects].touch_time_s
        self._windows = []
        self.alpha.ramp(self.t, 1.0, REFLEX_S)

    def _record(self, terms, p_ref: np.ndarray, v_path: float, alpha: float, q: np.ndarray) -> None:
        """This step's row of the time series (and the time spent in transition); q: the joint angles."""
        phase = (CONTACT if self.seg_contact_t is not None else
                 TRANSITION if alpha >= 1.0 else BLENDING if alpha > 0.0 else DEFAULT)
        if alpha > 0.0:
            self._time_in_transition += self._dt
        self.rec.add(p_ref, terms.p, v_path, terms.xd, self.sim.true_force(), alpha, phase, q)

    def _contact_state(self) -> "_ContactState":
        """What changes only when a segment starts or a contact is made (both reset the cache); the
        law is given it (and the segment's orientation and direction) when it changes."""
        if self._cstate is None:
            wp = self.segments[self.seg_index].waypoint
            axes = wp.force_axes | self.contact_axes
            self._cstate = _ContactState(
                axes=axes,
                in_contact=bool(self.contact_axes.any()),
                force=np.where(wp.force_axes, wp.target_force_n, self.contact_force),
                mode="+".join(sorted(self._surfaces_in_contact())) or "free")
            self.law.set_target(self.seg_R, self.seg_dir, self._cstate.axes, self._cstate.force)
        return self._cstate

    def _fault(self, bad: int, speed2: float) -> str:
        """Why the simulation cannot go on, from the step's ``kernels.joint_fault`` (bad, |qd|^2)."""
        if bad == 1:  # a NaN or inf anywhere
            return "simulation diverged (non-finite joint state)"
        if bad == 2:
            return (f"simulation diverged (joint speed {math.sqrt(speed2):.1f} rad/s > "
                    f"{MAX_JOINT_SPEED_RADPS:g})")
        return f"torques saturated for {MAX_SATURATION_S * 1000:.0f} ms"

    def _surfaces_in_contact(self) -> list[str]:
        return [r.surface for r in self.results.values() if r.detected and r.surface]

    def _on_contact(self) -> None:
        """The detector accepted the expected contact: hold where the tool stopped (an early contact
        cuts the segment short) and, once the impact window has ended, press along the new normal."""
        self.detector.record_surface(set(self._surfaces_in_contact()))
        sim = self.sim
        res = self.results[self.seg_expects]
        res.reflex = self._reflex_s is not None and res.touch_time_s == self._reflex_touch_s
        self.seg_contact_t = self.t
        self._cstate = None  # a new surface and force axis
        self.p_target = sim.ee_position()
        ax = self.seg_plan.normal_axis
        self.contact_axes[ax] = True
        nxt = self.segments[self.seg_index + 1].waypoint if self.seg_index + 1 < len(self.segments) else None
        push = np.sign(self.seg_dir[ax]) * self.settings.hold_force_n
        # The press along the new normal starts when the impact window ends: pressed at once, its
        # rise would be measured as impact (a 5 N press lifted a 3 N impact at 0.03 m/s to 5.9 N:
        # no target under the press force could be learned).
        self.contact_force[ax] = 0.0
        self._press = (ax, float(nxt.target_force_n[ax] if nxt is not None and nxt.force_axes[ax] else push),
                       self.detector.impact_window_end)
        self.policy.on_contact(self.alpha, self.t)

    def _apply_press(self) -> None:
        ax, force, _ = self._press
        self.contact_force[ax] = force
        self._press, self._cstate = None, None  # the contact state caches the force

    def _advance_segment(self) -> None:
        st = self.settings
        tau = self.t - self.seg_start_t
        if self.seg_contact_t is not None:
            dt_c = self.t - self.seg_contact_t
            if dt_c >= st.stable_contact_s:
                self.policy.after_stable_contact(self.alpha, self.t, st.transition_time_s)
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
        while self.advance(1 << 30):
            pass
        return self.record()

    def advance(self, max_steps: int) -> int:
        """Up to max_steps control steps, as that many ``step`` calls would do them (the same record
        to the bit): the plain ones in compiled calls (``kernels.plain_steps``), the others by
        ``step``. Returns how many it did: fewer than max_steps only when the trial is over."""
        done = 0
        while done < max_steps:
            k = self._plain_steps(max_steps - done)
            if k == 0:
                if not self.step():
                    break
                k = 1
            done += k
        return done

    def _plain_steps(self, max_steps: int) -> int:
        """Steps in ``kernels.plain_steps`` from here (0 if this one is not plain): how many it
        did, a step it stopped in (PLAIN_MID) completed here as ``step`` would."""
        cs = self.sim.compiled() if self._plain() else None
        if cs is None:
            return 0
        tk, d, c = kernels, self.detector, self._cstate
        ints, fl, arrays, m = self._plain_inputs(max_steps, cs)
        q, qd, p_ref, f_meas = np.empty(7), np.empty(7), np.empty(3), np.empty(3)
        tk.plain_steps(cs.mj_step, cs.model, cs.data, cs.qpos, cs.qvel, cs.ctrl, cs.ft_R, cs.ft_f, cs.noise, ints, fl,
                       *arrays, q, qd, p_ref, f_meas)
        steps, mid = int(ints[tk.PI_STEPS]), ints[tk.PI_CODE] == tk.PLAIN_MID
        if steps == 0 and not mid:
            return 0
        # What the loop changed, back where Trial.step keeps it (the rest it changed in place).
        self.t, self._time_in_transition = float(fl[tk.PF_T]), float(fl[tk.PF_TRANSITION])
        if ints[tk.PI_PLANNED]:
            self._s = float(fl[tk.PF_S])
        self._saturated_steps, self.rec.k = int(ints[tk.PI_SAT_STEPS]), int(ints[tk.PI_REC_K])
        if m is not None:
            m.n_updates = int(ints[tk.PI_N_UPDATES])
        self.sim.after_compiled(int(ints[tk.PI_NOISE_I]))
        if ints[tk.PI_DEFERRED]:
            d.events(int(ints[tk.PI_DEFERRED]), self.t)
        if not mid:
            return steps
        # The step it stopped in, from the detector's events on (Trial.step's order).
        v_path, alpha = float(fl[tk.PF_V]), float(fl[tk.PF_ALPHA])
        if d is not None:
            ev = int(ints[tk.PI_EV])
            self._detected(d.events(ev, self.t) if ev else False, c, v_path, alpha)
        self._advance_segment()
        self._record(self.law.terms, p_ref, v_path, alpha, q)
        return steps + 1

    def _plain(self) -> bool:
        """Whether this step takes none of ``step``'s branches that ``kernels.plain_steps`` leaves
        to Python: the first of a segment (the law's target is set), the touch reflex (a fresh
        touch: later steps end later still, so a touch too old at this one's end stays so), the
        late-contact search and its ends."""
        if (not self.compiled_steps or self.status is not None or self._cstate is None or self._reflex_s is not None
                or self.seg_index >= len(self.segments)):
            return False
        hold = self._holding()
        past, d = self._past_end_m(), self.detector
        return not ((not hold and self._plan_p is None) or past > self.settings.late_limit_m
                    or (self.seg_contact_t is None and past > 0.0)
                    or (d is not None and self.policy.touch_reflex and d.touched and self._fresh_touch(self.t + self._dt)))

    def _plain_inputs(self, max_steps: int, cs) -> tuple:
        """``kernels.plain_steps``' ints, floats and arrays (after the simulator's) from this
        trial's state, and the forward model's mode model whose updates it counts (or None)."""
        tk, d, c, st, tm = kernels, self.detector, self._cstate, self.settings, self.seg_timing
        hold = self._holding()
        chain, min_eig, terms, buf, u, no_fm = self.law.buffers()
        if self._uses_fm:
            m = self.fm.model(c.mode)
            W, P, forgetting, adapt, n_updates = m.W, m.P, float(m.forgetting), self.fm.adapt, m.n_updates
        else:
            m, (W, P, forgetting, adapt, _), n_updates = None, no_fm, 0
        ints = np.zeros(tk.PI_LENGTH, dtype=np.int64)
        ints[tk.PI_MAX_STEPS], ints[tk.PI_SAT_STEPS], ints[tk.PI_NOISE_I] = max_steps, self._saturated_steps, cs.noise_i
        ints[tk.PI_REC_K], ints[tk.PI_N_UPDATES], ints[tk.PI_MIN_UPDATES] = self.rec.k, n_updates, self.fm.config.min_updates
        ints[tk.PI_USE_FM], ints[tk.PI_IN_CONTACT], ints[tk.PI_DETECTOR] = self._uses_fm, c.in_contact, d is not None
        ints[tk.PI_FREE], ints[tk.PI_HOLD], ints[tk.PI_USE_NOISE] = self.seg_contact_t is None, hold, cs.use_noise
        ints[tk.PI_LAST] = self._plan_sva[3] if self._plan_sva is not None else 0
        ints[tk.PI_ADVANCE] = (tk.ADVANCE_CONTACT if self.seg_contact_t is not None else tk.ADVANCE_DURATION
                               if self.seg_length <= 1e-9 else tk.ADVANCE_PLAN_END if self.seg_expects is None
                               else tk.ADVANCE_NONE)
        ints[tk.PI_QI], ints[tk.PI_VI] = cs.qi, cs.vi
        ints[tk.PI_PHASE_DEFAULT:tk.PI_PHASE_CONTACT + 1] = DEFAULT, BLENDING, TRANSITION, CONTACT
        ints[tk.PI_DEFERRABLE] = detection.Detector.deferrable()
        fl = np.zeros(tk.PF_LENGTH)
        windows = self._windows and tm is not None and self.seg_contact_t is None  # (_update_alpha_from_plan's)
        fl[tk.PF_T], fl[tk.PF_DT], fl[tk.PF_SEG_START], fl[tk.PF_TIMEOUT] = self.t, self._dt, self.seg_start_t, st.timeout_s
        fl[tk.PF_WINDOW] = self._windows[0].t_start if windows else math.inf
        fl[tk.PF_PRESS] = self._press[2] if self._press is not None else math.inf
        fl[tk.PF_T_END], fl[tk.PF_PLAN_DT] = (tm.t_end, tm.dt) if tm is not None else (math.inf, 1.0)
        a = self.alpha
        fl[tk.PF_A0], fl[tk.PF_A1], fl[tk.PF_T0], fl[tk.PF_RAMP] = a.a0, a.a1, a.t0, a.T
        fl[tk.PF_CONTACT_T] = self.seg_contact_t if self.seg_contact_t is not None else math.nan
        fl[tk.PF_STABLE], fl[tk.PF_TRANSITION], fl[tk.PF_S] = st.stable_contact_s, self._time_in_transition, self._s
        fl[tk.PF_DURATION] = self.segments[self.seg_index].waypoint.duration_s
        fl[tk.PF_MAX_SAT], fl[tk.PF_MAX_SPEED2], fl[tk.PF_MIN_EIG] = MAX_SATURATION_S, _MAX_SPEED2, min_eig
        fl[tk.PF_FORGETTING] = forgetting
        plan = ((_NO_PLAN_P, _NO_PLAN, _NO_PLAN, _NO_PLAN) if hold else
                (self._plan_p, _read_only(tm.s), _read_only(tm.v), _read_only(tm.a)))
        arrays = (chain, terms, buf, W, P, adapt, u, *plan, self.p_target, d.state if d is not None else _NO_DETECTOR,
                  self._f_before, *self.rec.buffers())
        return ints, fl, arrays, m

    def record(self) -> TrialRecord:
        s = self.rec.trimmed()
        steps = len(s["v"])
        peak_a, peak_j = motion_peaks(s, self.sim.dt)
        return TrialRecord(
            status=self.status or "running",
            controller=self.policy.name,
            completion_time_s=self.t,
            transition_time_s=self._time_in_transition,
            tracking_error_m=float(np.mean(np.linalg.norm(s["p_cmd"] - s["p"], axis=1))) if steps else 0.0,
            timeline_error_m=float(np.mean(np.linalg.norm(s["p_nominal"] - s["p"], axis=1))) if steps else 0.0,
            peak_acceleration_mps2=peak_a,
            peak_jerk_mps3=peak_j,
            peak_force_n=float(np.max(np.linalg.norm(s["force"], axis=1), initial=0.0)),
            contacts=[self.results[n] for n in self.order],
            series=s,
            region_entries=list(self.region_entries),
        )


_KNOWN: OrderedDict = OrderedDict()  # _known_columns' last few results
_KNOWN_KEPT = 4


def _known_columns(start_position, start_quat_wxyz, waypoints, dt: float, n: int) -> dict[str, np.ndarray]:
    """The record's columns known before a trial runs, for n steps: the clock (it only adds dt a
    step, the same additions as cumsum's, in order) and P's original timeline. The same for
    every trial of a task (P's start and waypoints), so the last few are kept (read-only; the
    recorder copies them): computing them took ~5 ms a trial, 0.6 us a step."""
    key = (np.asarray(start_position, float).tobytes(), np.asarray(start_quat_wxyz, float).tobytes(), dt, n,
           tuple((w.position.tobytes(), w.quat_wxyz.tobytes(), w.duration_s) for w in waypoints))
    known = _KNOWN.get(key)
    if known is None:
        t = np.cumsum(np.full(n, dt))
        p, v = _nominal_at(build_trajectory(start_position, start_quat_wxyz, waypoints, dt=dt), t)
        known = {"t": t, "p_nominal": p, "v_nominal": v}
        for a in known.values():
            a.flags.writeable = False
        _KNOWN[key] = known
        while len(_KNOWN) > _KNOWN_KEPT:
            _KNOWN.popitem(last=False)
    return known


def _nominal_at(nominal, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P's position (n, 3) [m] and speed (n,) [m/s] on its original timeline at the times t [s]:
    its own samples interpolated (its closed-form ``sample`` is slower). They are uniform only
    within a segment (step D_k / round(D_k / dt)), so each time's sample is searched for."""
    ts, speed, pos = nominal.t, nominal.speed, nominal.position
    i = np.searchsorted(ts, t, side="left")  # the first sample at or after t
    j = np.clip(i, 1, len(ts) - 1)
    with np.errstate(divide="ignore", invalid="ignore"):  # before the first / after the last: replaced
        w = (t - ts[j - 1]) / (ts[j] - ts[j - 1])
    u = 1 - w
    p = u[:, None] * pos[j - 1] + w[:, None] * pos[j]
    v = u * speed[j - 1] + w * speed[j]
    before, after = i <= 0, i >= len(ts)
    p[before], v[before] = pos[0], speed[0]
    p[after], v[after] = pos[-1], speed[-1]
    return p, v


def warm_up(sim: Simulator, dyn: ArmDynamics) -> None:
    """Load the compiled kernels one control step calls (the first time after an install or an
    edit of ``kernels``: compile them, ~30 s), with the argument types a trial passes, so that a
    trial does not stall at its first step. Touches no state a trial reads (no noise drawn, fresh
    controllers and forward model; the dynamics' terms are overwritten by every step)."""
    q, qd = sim.joint_state()
    kernels.joint_fault(q, qd, _MAX_SPEED2)
    terms = dyn.update(q, qd)  # the search past a segment's end checks the arm's inertia with it
    law = BlendedLaw(dyn, TaskSpaceController(posture=q), TaskSpaceController(posture=q), SATURATED)
    law.set_target(terms.R.copy(), np.array([1.0, 0.0, 0.0]), np.zeros(3, bool), np.zeros(3))
    for fm in (ForwardModel().begin_step("free", True), None):
        law.step(q, qd, terms.p.copy(), 0.0, 0.0, np.zeros(3), 0.5, sim.dt, fm, fm is not None, False)
    # Contact detection, on a throwaway state (the buffers a trial passes: the law's and the terms').
    kernels.detect_step(kernels.detect_state(detection.MEDIAN_N, detection.IMPACT_MEDIAN_N, detection.TOUCH_LOOKBACK),
                        np.zeros(3), np.zeros(3), law.f_hat, law.terms.xd,
                        law.terms.p, 0.0, 0.0, False, True)
    rec = Recorder(2, {k: np.zeros(2) for k in Recorder.KNOWN}, sim.dt)
    rec.add(terms.p.copy(), law.terms.p, 0.0, law.terms.xd, sim.true_force(), 0.0, DEFAULT, q)
    # The plain steps' loop, for no step (max_steps 0: it reads nothing and steps nothing).
    cs = sim.compiled()
    if cs is not None:
        chain, min_eig, terms_flat, buf, u, (W, P, _, adapt, _) = law.buffers()
        kernels.plain_steps(cs.mj_step, cs.model, cs.data, cs.qpos, cs.qvel, cs.ctrl, cs.ft_R, cs.ft_f, cs.noise,
                            np.zeros(kernels.PI_LENGTH, dtype=np.int64), np.zeros(kernels.PF_LENGTH), chain,
                            terms_flat, buf, W, P, adapt, u, _NO_PLAN_P, _NO_PLAN, _NO_PLAN, _NO_PLAN,
                            np.zeros(3), _NO_DETECTOR, np.zeros(3), *rec.buffers(), np.empty(7), np.empty(7),
                            np.empty(3), np.empty(3))
