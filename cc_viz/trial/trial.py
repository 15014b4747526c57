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

import numpy as np

from cc_viz.belief import region
from cc_viz.control import detection, policies
from cc_viz.control.controller import Activation, law_record
from cc_viz.control.fast import kernels
from cc_viz.control.forward_model import ForwardModel
from cc_viz.control.phases import BLENDING, CONTACT, DEFAULT, TRANSITION
from cc_viz.model import robot, rotations
from cc_viz.model.dynamics import ArmDynamics
from cc_viz.model.rotations import quat_to_matrix
from cc_viz.model.sim import Simulator
from cc_viz.model.truth import Truth
from cc_viz.planning import plan, retiming
from cc_viz.trial.compiled_step import NO_FM, NO_PLAN, NO_PLAN_P, NO_SEARCH
from cc_viz.trial.config import Settings, TrialSegment
from cc_viz.trial.contact_events import ContactEvents
from cc_viz.trial.nominal import known_columns
from cc_viz.trial.outcome import MAX_JOINT_SPEED_RADPS, MAX_SATURATION_S, Outcome
from cc_viz.trial.records import ContactResult, Recorder, TrialRecord, motion_peaks
from cc_viz.trial.windows import PlanWindows, read_only

# An unforeseen touch (before the plan's blend into the low gains is complete) is met faster than
# the approach velocity with stiff gains, which push on until detection confirms it (tens of ms):
# the collision reflex blends into the low gains in contact_events.REFLEX_S and goes on at the approach
# velocity instead. While sliding on earlier contacts friction can look like a touch, so there
# the tool must also lag the path (below REFLEX_LAG x its speed): an obstacle slows it at once.
# Only a fresh touch (at most REFLEX_FRESH_S old) starts it: a slow touch in the region that has
# not yet been detected when the plan blends back out is no unforeseen contact.
# Past its segment's end (the late-contact search, the reflex going on) the path is no part of
# P, which the task checks for reach: there the search stops where the arm's task-space inertia
# exceeds this [kg] (the arm stretched towards a singular pose: ~12 kg in the middle of the
# workspace; three_contacts' search past its obstacle diverged as it passed 1000). Anywhere else
# (a press on a contact that is not there pushing the tool away) the trial ends there, aborted.
MAX_SEARCH_INERTIA_KG = 100.0
REFLEX_LAG = 0.85
REFLEX_FRESH_S = 0.02
SATURATED = 0.999 * robot.TORQUE_LIMITS_NM
_MAX_SPEED2 = MAX_JOINT_SPEED_RADPS**2


class Trial(PlanWindows, ContactEvents, Outcome):
    """Runs one trial on a simulator. Construct, then ``run()`` (or ``advance(n)``, ``step()``).

    The steps run compiled (``kernels.run_steps``, state in the named fields of ``self.st``);
    this class does what happens between them: planning a segment, the plan's windows, the press
    on a new contact, the late-contact search and the touch reflex starting, the detector's
    events, the segment's end, the trial's end. Its parts are base classes: the plan's windows
    (``windows.PlanWindows``), a contact's events (``contact_events.ContactEvents``) and an early
    end in words (``outcome.Outcome``).

    Args:
        sim: the simulator, reset to the start configuration by the caller.
        dyn: the arm's Pinocchio model (forward kinematics of the encoders).
        segments: the target trajectory P as segments.
        start_position, start_quat_wxyz: the pose P starts from.
        beliefs: contact name -> Belief the trial plans with.
        approach_velocity: contact name -> approach velocity [m/s] for this trial.
        settings: trial parameters.
        controller: "framework" | "reactive" | "cautious".
        posture: null-space posture [rad] (the start configuration).
        forward_model: carried across trials (it is learned online, per contact mode).
        truth: the simulator's ground truth, read only into the record for judging (the true
            position at a detection, the surface hit); None: judged fields stay None and the
            trial runs the same.
    """

    def __init__(self, sim: Simulator, dyn: ArmDynamics, segments: list[TrialSegment], start_position, start_quat_wxyz,
                 beliefs: dict[str, region.Belief], approach_velocity: dict[str, float],
                 settings: Settings, controller: str = "framework", posture=None,
                 forward_model: ForwardModel | None = None, truth: Truth | None = None):
        self.policy = policies.policy(controller)
        self.sim, self.dyn, self.segments, self.settings, self.truth = sim, dyn, segments, settings, truth
        self.beliefs, self.v_approach = beliefs, approach_velocity
        posture = sim.measured_joint_angles() if posture is None else posture
        self.fm = forward_model if forward_model is not None else ForwardModel()
        self._uses_fm = self.policy.uses_forward_model
        self.order = [s.contact for s in segments if s.contact]
        self.results = {name: ContactResult(name=name, approach_velocity_mps=approach_velocity[name],
                                            belief_mean_m=beliefs[name].mean.copy(), belief_std_m=beliefs[name].std.copy())
                        for name in self.order}
        n = int(settings.timeout_s / sim.dt) + 2
        self.rec = Recorder(n, known_columns(start_position, start_quat_wxyz, [s.waypoint for s in segments],
                                              sim.dt, n), sim.dt)
        self.law = np.zeros(2, kernels.LAW)  # the default and the transition law
        self.law[0] = law_record(settings.impedance, posture)
        self.law[1] = law_record(settings.transition_impedance, posture)
        self.terms = np.zeros(1, kernels.TERMS)  # the arm's terms at the last step's state
        self.st = np.zeros(1, kernels.STEP)
        s = self.s = self.st[0]
        s["dt"], s["timeout"], s["max_sat"], s["max_speed2"] = sim.dt, settings.timeout_s, MAX_SATURATION_S, _MAX_SPEED2
        s["min_eig"], s["max_inertia"], s["late_limit"] = dyn.min_eig, MAX_SEARCH_INERTIA_KG, settings.late_limit_m
        s["reflex_armed"], s["reflex_lag"], s["reflex_fresh"] = self.policy.touch_reflex, REFLEX_LAG, REFLEX_FRESH_S
        s["ph_default"], s["ph_blending"], s["ph_transition"], s["ph_contact"] = DEFAULT, BLENDING, TRANSITION, CONTACT
        s["saturated_at"], s["deferrable"], s["frame"] = SATURATED, detection.Detector.deferrable(), np.eye(3)
        s["press_t"], s["fade_T"] = math.inf, settings.transition_time_s  # (a release fades over T)
        s["use_fm"], s["use_noise"], s["f_true"] = self._uses_fm, sim.noisy, sim.true_force()
        self.fm.config.write(s)
        self.alpha = Activation(s)
        self.alpha.set(self.policy.initial_alpha)
        # The active contacts (made, not released), in the order made: name -> (unit normal, from
        # the surface towards the tool; the force pressed along it [N]).
        self.active: dict[str, tuple[np.ndarray, float]] = {}
        # Contacts released whose force law still fades out (``Policy.fades_release``): as active,
        # and when the release began [s] (each fades over T from its own start).
        self.releasing: dict[str, tuple[np.ndarray, float, float]] = {}
        # A new contact's press (name, force [N], from [s]): it waits for the impact window to end.
        self._press: tuple[str, float, float] | None = None
        self.region_entries: list[tuple[str, float]] = []
        self.status: str | None = None
        self.seg_index = -1
        self.p_target = np.asarray(start_position, float).copy()
        self._reflex_touch_s = float("nan")   # the first touch that started the reflex [s]
        self._search_v = NO_SEARCH
        self._mode: str | None = None         # the forward model's mode the step runs in
        self._no_detector = np.zeros(1, kernels.detect_dtype(detection.MEDIAN_N, detection.IMPACT_MEDIAN_N,
                                                             detection.TOUCH_LOOKBACK))
        s["R_d"] = quat_to_matrix(np.asarray(start_quat_wxyz, float))  # the orientation P starts from
        self._start_segment(0)

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return float(self.s["t"])

    @property
    def p_target(self) -> np.ndarray:
        """Where the reference holds (the last contact, or the last segment's end) [m] (a view)."""
        return self.s["p_hold"]

    @p_target.setter
    def p_target(self, p) -> None:
        self.s["p_hold"] = p

    # ------------------------------------------------------------------ planning
    def _pending(self) -> str | None:
        for name in self.order:
            if not self.results[name].detected:
                return name
        return None

    def _start_segment(self, i: int) -> None:
        self.seg_index = i
        self._cstate_key = None
        if i >= len(self.segments):
            return
        seg, s = self.segments[i], self.s
        for name in seg.release:  # contacts this segment breaks: from here their press fades (or ends)
            if (was := self.active.pop(name, None)) is not None:
                self.results[name].released_s = self.t
                if self.policy.fades_release:
                    self.releasing[name] = (*was, self.t)
            if self._press is not None and self._press[0] == name:
                self._press, s["press_t"] = None, math.inf
        self.seg_start_t = self.t
        self.seg_expects = seg.contact if (seg.contact and not self.results[seg.contact].detected) else None
        self.seg_contact_t: float | None = None
        self.seg_plan = p = plan.plan_segment(self.p_target.copy(), seg.waypoint, quat_to_matrix(seg.waypoint.quat_wxyz),
                                              self.seg_expects, self._events, self.settings.transition_time_s,
                                              self.sim.dt)
        self.seg_start_p, self.seg_R, self.seg_dir, self.seg_length = p.start_m, p.rotation, p.direction, p.length_m
        tm = self.seg_timing = p.timing
        self._windows = list(p.windows)
        # The target positions of the whole segment at once (the reference reads one a step).
        self._plan_p = self.seg_start_p + self.seg_dir * tm.s[:, None] if tm is not None and len(tm.s) else None
        hold = self.seg_length <= 1e-9 or self._plan_p is None
        s["seg_start"], s["ref"], s["free"], s["contact_t"] = self.t, kernels.REF_HOLD if hold else kernels.REF_PLAN, \
            True, math.nan
        s["ext_s"] = s["ext_v"] = s["reflex_s"] = 0.0
        s["reflex_armed"] = self.policy.touch_reflex
        s["t_end"], s["plan_dt"], s["plan_last"], s["s_total"] = ((tm.t_end, tm.dt, len(tm.t) - 1, tm.s_total)
                                                                  if tm is not None else (math.inf, 1.0, 0, 0.0))
        s["duration"] = seg.waypoint.duration_s
        self._turn(tm)
        s["advance"] = (kernels.ADVANCE_DURATION if self.seg_length <= 1e-9 else kernels.ADVANCE_PLAN_END
                        if self.seg_expects is None else kernels.ADVANCE_NONE)
        s["stable"] = self.settings.stable_contact_s
        self._next_window()
        e = self.seg_expects
        self.detector = None if e is None else detection.Detector(self.sim, self.dyn, self.settings, self.results[e],
                                                                   self.beliefs[e], p.direction,
                                                                   -plan.contact_normal(seg.normal, p.direction))
        s["detector"] = e is not None

    def _turn(self, timing) -> None:
        """The tool's turn along the segment: from the orientation last commanded (where an early
        contact left it, too) to the waypoint's, by SLERP with the path position (a hold keeps it)."""
        s = self.s
        R0 = s["R_d"].copy()
        rel = R0.T @ self.seg_R
        angle, axis = rotations.angle_axis(rel)
        moves = timing is not None and self.seg_length > 1e-9 and angle > 1e-12
        s["R0"], s["rot_axis"], s["omega_dir"] = R0, axis, R0 @ axis
        s["rot_rate"] = angle / timing.s_total if moves else 0.0

    def _events(self, one) -> tuple[list, list, bool]:
        """The controller's retiming events and region intervals for the pending contact."""
        pending = self._pending()
        if pending is None:
            return [], [], True
        st = self.settings
        axes = plan.force_frame(self.segments[self.seg_index].waypoint, list(self.active.values())).projector
        turn = plan.pending_turn(self.segments, self.seg_index, self.p_target, self.s["R_d"], pending,
                                 self.beliefs[pending])
        events, intervals, follow = self.policy.events_and_intervals(
            one, self.beliefs[pending], self.v_approach[pending], st.lam, axes, st.transition_time_s, st.settle_s,
            st.cap_at_path_speed, turn, pending == self.seg_expects)
        capped = [ev.v2 for ev in events if isinstance(ev, retiming.Approach) and ev.v2 < self.v_approach[pending]]
        if capped:  # the approach runs at P's speed where the region starts (learning takes it as commanded)
            r = self.results[pending]
            r.approach_cap_mps = min(min(capped), r.approach_cap_mps) if math.isfinite(r.approach_cap_mps) \
                else min(capped)
        # The contact this segment ends in is believed past P's end: arrive there at the approach
        # velocity (the late-contact search goes on at it) instead of stopping and starting again.
        ends_inside = bool(intervals) and intervals[-1][1] is None
        if self.policy.approaches_past_end and pending == self.seg_expects and not ends_inside:
            if plan.region_beyond_end(one, self.beliefs[pending], self.v_approach[pending], st.lam, axes,
                                      st.late_limit_m, st.settle_s):
                events = [*events, retiming.Approach(s_c=float(one.s[-1]), v2=self.v_approach[pending],
                                                     T=st.transition_time_s)]
        return events, intervals, follow

    # ------------------------------------------------------------------ stepping
    def run(self) -> TrialRecord:
        while self.advance(1 << 30):
            pass
        return self.record()

    def step(self) -> bool:
        """One 1 ms control step; returns False when the trial is over."""
        return self.advance(1) == 1

    def advance(self, max_steps: int) -> int:
        """Up to max_steps control steps; returns how many were done (fewer only when the trial
        is over). The compiled step runs them; between its calls, what it stopped for."""
        done = 0
        while done < max_steps and self.status is None:
            if self.seg_index >= len(self.segments):
                short = self._hold()
                self.status = "ok" if short is None else f"ok, {short}"
                break
            s = self.s
            s["max_steps"] = max_steps - done
            self._run_compiled()
            done += int(s["steps"])
            self._handle(int(s["reason"]))
        return done

    def _run_compiled(self) -> None:
        """One call of ``kernels.run_steps`` with this trial's state."""
        s, sim, d, tm = self.s, self.sim, self.detector, self.seg_timing
        self._contact_state()
        noise, s["noise_i"] = sim.noise_block()
        if self._uses_fm:
            m, adapt = self.fm.model(self._mode), self.fm.adapt
            s["n_updates"], s["forgetting"], s["err_f"], s["scale"] = m.n_updates, m.forgetting, adapt[0], adapt[1]
            fm = (m.W, m.P)
        else:
            fm = NO_FM
        hold = s["ref"] == kernels.REF_HOLD or tm is None
        plan_ = ((NO_PLAN_P, NO_PLAN, NO_PLAN, NO_PLAN) if hold else
                 (self._plan_p, read_only(tm.s), read_only(tm.v), read_only(tm.a)))
        rows, prev_v = self.rec.buffers()
        s["rec_k"] = self.rec.k
        kernels.run_steps(sim.compiled(), self.st, self.law, self.terms, d.state if d is not None else self._no_detector,
                          fm, (*plan_, self._search_v), (rows, prev_v, noise))
        self.rec.k = int(s["rec_k"])
        sim.after_compiled(int(s["noise_i"]))
        if self._uses_fm:
            m.n_updates = int(s["n_updates"])
            adapt[0], adapt[1] = s["err_f"], s["scale"]
        if s["deferred"]:
            d.events(int(s["deferred"]), self.t)

    def _handle(self, reason: int) -> None:
        """What the compiled step stopped for (``kernels.R_*``)."""
        k, s = kernels, self.s
        if reason == k.R_EVENTS:
            self._detected(int(s["events"]))
        elif reason == k.R_SEGMENT_END:
            self._advance_segment()
        elif reason == k.R_ROWS:
            self.rec.grow()
        elif reason == k.R_TIMEOUT:
            missing = [n for n in self.order if not self.results[n].detected]
            self.status = (f"timeout after {self.settings.timeout_s:.1f} s: contact {missing[0]!r} never detected"
                           if missing else f"timeout after {self.settings.timeout_s:.1f} s") + self._arm_blocked()
        elif reason == k.R_LATE:
            self.status = self._missed(self.settings.late_limit_m)
        elif reason == k.R_REACH:
            past = float(self.s["past"])  # (kernels._past, at the step it stopped in)
            if self.seg_contact_t is None and past > 0.0:
                self.status = self._missed(past, ", where the arm's reach ends")
            else:  # (in the final hold: a press on a contact that is not there pushed the tool away)
                short = self._hold()
                self.status = (f"aborted: the arm reached the edge of its workspace (task-space inertia above "
                               f"{MAX_SEARCH_INERTIA_KG:g} kg)" + ("" if short is None else f", {short}"))
        elif reason in (k.R_FAULT, k.R_SATURATED):
            self.status = (f"aborted: {self._fault(int(s['fault']) if reason == k.R_FAULT else 0, float(s['speed2']))}"
                           + self._arm_blocked())
        elif reason == k.R_WINDOW:
            self._update_alpha_from_plan()
        elif reason == k.R_PRESS:
            self._apply_press()
        elif reason == k.R_PLAN_END:
            self._plan_ended()
        # R_NOISE: the next call takes a new block; R_MAX_STEPS: done

    # ------------------------------------------------------------------ between steps
    def _advance_segment(self) -> None:
        """The step ended its segment (``kernels``' ADVANCE_ rule): start the next one."""
        if self.seg_contact_t is not None:
            self.policy.after_stable_contact(self.alpha, self.t, self.settings.transition_time_s)
        elif self.seg_length > 1e-9:  # the plan's end of a segment expecting nothing
            self.p_target = self.segments[self.seg_index].waypoint.position.copy()
        self._start_segment(self.seg_index + 1)

    def _contact_state(self) -> None:
        """The law's force axes and forces, the contact mode (the forward model's) and the segment's
        target, written into the step's state when they change (a segment starts, a contact is
        made, its press starts)."""
        if self._cstate_key is not None:
            return
        wp, s = self.segments[self.seg_index].waypoint, self.s
        self.releasing = {name: (n, press, t0) for name, (n, press, t0) in self.releasing.items()
                          if self.t < t0 + s["fade_T"]}  # faded out: gone
        ff = plan.force_frame(wp, list(self.active.values()), list(self.releasing.values()))
        # (the fading columns' weights: the step's, from their ramps)
        s["frame"], s["force_axes"], s["force_n"], s["fade"] = ff.frame, ff.axes, ff.force_n, ff.fading
        s["fade_t0"] = ff.fade_t0
        s["in_contact"] = bool(self.active)
        s["seg_dir"], s["seg_p0"] = self.seg_dir, self.seg_start_p
        self._mode = "+".join(sorted(self._surfaces_in_contact())) or "free"
        self._cstate_key = True

    def record(self) -> TrialRecord:
        s = self.rec.trimmed()
        steps = len(s["v"])
        peak_a, peak_j = motion_peaks(s, self.sim.dt)
        return TrialRecord(
            status=self.status or "running",
            controller=self.policy.name,
            completion_time_s=self.t,
            transition_time_s=float(self.s["in_transition"]),
            tracking_error_m=float(np.mean(np.linalg.norm(s["p_cmd"] - s["p"], axis=1))) if steps else 0.0,
            timeline_error_m=float(np.mean(np.linalg.norm(s["p_nominal"] - s["p"], axis=1))) if steps else 0.0,
            peak_acceleration_mps2=peak_a,
            peak_jerk_mps3=peak_j,
            peak_force_n=float(np.max(np.linalg.norm(s["force"], axis=1), initial=0.0)),
            contacts=[self.results[n] for n in self.order],
            series=s,
            region_entries=list(self.region_entries),
        )
