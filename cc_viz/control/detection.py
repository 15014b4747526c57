"""Contact detection and the impact-force measurement of one segment expecting a contact.

Only what a real robot knows drives them: the F/T force along the motion (the force predicted
for existing contacts removed), the measured speed and position along the segment (from the
controller's state) and the noisy encoders (the Kalman measurement). The simulator's ground
truth (true position, contact point, surface) is recorded for evaluation only.
"""

from __future__ import annotations

import numpy as np

from cc_viz.control.fast import kernels

HIGH_FORCE_FACTOR = 3.0  # a force this many times the threshold blocks the tool: no gate asked
TOUCH_TRAVEL_M = 0.005  # a "touch" the tool moves on from by this much was none [m]
TOUCH_LOOKBACK = 150  # steps (ms) before first touch the touch speed is taken from (the settle time)
BASELINE_S = 0.1  # time constant of the force baseline that first touch is measured against [s]
MEDIAN_N = 7  # samples (ms) of the running median before the force filter: longer than a solver jolt
# Samples (ms) of the running median the impact peak is taken from: the contact solver's transient
# at first touch (2-10 ms, up to 2x the quasi-static peak, seen at random in repeated impacts at
# one speed) is no part of the force-velocity relation the learning needs; 21 ms removes it.
IMPACT_MEDIAN_N = 21
MAX_REJECTED = 20  # a bounded log of refused detections: sliding friction can make many


class Detector:
    """Watches one segment for its expected contact; writes what it measures into ``result``.

    The per-step rules run in the compiled step (``kernels.detect_step``, its state ``state``, a
    record of named fields); this class completes what a step found (first touch and its
    encoders, the gate, the logs).

    The measurement: the force along the motion is median (MEDIAN_N samples) and low-pass
    filtered; a slow baseline of it follows what sliding on the existing contacts leaves
    (friction the forward model has not learned yet) while the tool slides freely (in free
    space it is zero: the sensor is bias-corrected). First touch is where the filtered force
    first rises ``touch_level_n`` above the baseline; the impact force is the peak over
    ``impact_window_s`` from first touch of the rise of a longer running median
    (IMPACT_MEDIAN_N samples: no solver transient); the trial's press along the new contact
    waits for that window (``impact_window_end``), so it is no part of the impact. A touch
    after which the tool moves on into the surface (along ``into``) by more than TOUCH_TRAVEL_M
    was not one (noise, friction); sliding along it after a glancing touch is no moving on (a
    35 deg ramp met 64 deg off its normal: the tool slid on 6 mm at 3 N, the touch was dropped,
    the baseline took its force and the impact read 0.2-1.2 N at any speed).

    Detection: a force along the motion above the threshold (debounced) that existing
    contacts do not explain, with the tool stopped by it (while in contact friction opposes
    the motion too: an obstacle, unlike friction, makes the tool lag the path speed by half),
    near where the belief expects it; one far from the belief must block the tool for
    ``confirm_s`` to count. A force HIGH_FORCE_FACTOR times the threshold blocks the tool
    wherever the belief says; at a slide's start only a block lasting ``confirm_s`` counts.

    Args:
        sim: the simulator (dt, noisy encoders).
        dyn: the arm's dynamics (forward kinematics of the measured joint angles).
        settings: the trial's ``Settings``.
        result: the contact's ``ContactResult`` (updated in place).
        belief: the belief the trial planned with (the innovation gate).
        direction: (3,) unit direction of the segment.
        into: (3,) unit vector into the expected contact's surface (minus its normal); None:
            ``direction``.
    """

    def __init__(self, sim, dyn, settings, result, belief, direction: np.ndarray, into: np.ndarray | None = None):
        self.sim, self.dyn, self.st, self.r, self.belief, self.dir = sim, dyn, settings, result, belief, direction
        self.contact_t: float | None = None    # when the contact was detected [s]
        self._touch_q: np.ndarray | None = None  # measured joint angles at first touch [rad]
        self._candidate_rejected: str | None = None
        self.state = np.zeros(1, kernels.detect_dtype(MEDIAN_N, IMPACT_MEDIAN_N, TOUCH_LOOKBACK))
        s = self._s = self.state[0]  # named fields, a view of the one record the compiled step writes
        s["above"] = np.nan            # the force has been above the threshold since [s]
        s["peak"], s["impact"], s["touch_t"], s["touch_v"] = (
            result.peak_force_n, result.impact_force_n, result.touch_time_s, result.touch_velocity_mps)
        st, dt = settings, sim.dt
        s["k_filt"], s["k_base"] = min(dt / st.force_filter_s, 1.0), min(dt / BASELINE_S, 1.0)
        s["touch_level"], s["threshold"], s["high"] = st.touch_level_n, st.contact_threshold_n, HIGH_FORCE_FACTOR
        s["slide"], s["confirm"], s["debounce"] = st.slide_start_m, st.confirm_s, st.debounce_s
        s["window"], s["travel"], s["n_median"], s["dir"] = st.impact_window_s, TOUCH_TRAVEL_M, MEDIAN_N, direction
        s["into"] = direction if into is None else into

    def _v_in(self) -> float:
        """The speed it comes in with [m/s]: the fastest of the last TOUCH_LOOKBACK steps."""
        return float(self._s["speeds"].max())

    @property
    def v_along(self) -> float:
        """The measured speed along the segment's direction in the last step [m/s]."""
        return float(self._s["v_along"])

    @property
    def contact_force_n(self) -> float:
        """The force along the motion the contact carries now [N], >= 0: the filtered force's
        rise above its baseline (existing contacts' prediction removed)."""
        return max(float(self._s["f_filt"] - self._s["f_base"]), 0.0)

    @property
    def impact_window_end(self) -> float:
        """When the impact force's window after first touch ends [s]: the long median lags by
        half its length, so the window is extended by that much (-inf before a first touch)."""
        r, st = self.r, self.st
        if self._touch_q is None:
            return -np.inf
        return r.touch_time_s + st.impact_window_s + IMPACT_MEDIAN_N // 2 * self.sim.dt

    @property
    def touched(self) -> bool:
        """Whether a first touch is being measured (its impact window may be running)."""
        return self._touch_q is not None

    @staticmethod
    def deferrable() -> int:
        """The events whose completion (``events``) copies numbers of the state into the result
        and nothing else: a compiled loop may go on through them and complete them at once after."""
        return kernels.EV_PEAK | kernels.EV_IMPACT

    def events(self, ev: int, t: float) -> bool:
        """Complete what the compiled step at time t [s] found (its EV_ bits ev, not 0), in the
        order it found it; True when the contact is detected."""
        s, r = self._s, self.r
        if ev & kernels.EV_TOUCH:
            r.touch_time_s, r.touch_velocity_mps = float(s["touch_t"]), float(s["touch_v"])
            self._touch_q = self.sim.measured_joint_angles()
        if ev & kernels.EV_UNTOUCH:
            self._touch_q = None
            r.touch_time_s = r.touch_velocity_mps = r.impact_force_n = float("nan")
        if ev & kernels.EV_PEAK:
            r.peak_force_n = float(s["peak"])
        if ev & (kernels.EV_TOUCH | kernels.EV_IMPACT):
            r.impact_force_n = float(s["impact"])
        if ev & kernels.EV_CANDIDATE:
            return self._accept(t, float(s["held"]), bool(s["blocked"]))
        if ev & kernels.EV_REJECT:
            self._reject(t, self._candidate_rejected or "force without the tool stopped")
        if ev & kernels.EV_CLEAR:
            self._candidate_rejected = None
        return False

    def _accept(self, t: float, held: float, blocked: bool) -> bool:
        """Whether a debounced detection held ``held`` [s] is the expected contact."""
        st, r = self.st, self.r
        d2 = self._innovation()
        if blocked and d2 > st.gate_chi2:
            r.outside_gate = True
        elif d2 <= st.lam or blocked:  # where the belief expects it
            pass
        elif d2 <= st.gate_chi2 and held >= 0.5 * st.confirm_s:  # away from it: held longer
            pass
        elif held >= st.confirm_s:  # far outside the gate: only a tool blocked this long
            r.outside_gate = True
        else:
            self._candidate_rejected = ("outside the belief's gate, and the tool moved on" if d2 > st.gate_chi2
                                        else "outside the region, and the tool moved on")
            self._s["cand"] = True
            return False
        self._record_contact(t)
        return True

    def _reject(self, t: float, reason: str) -> None:
        if len(self.r.rejected) < MAX_REJECTED:
            self.r.rejected.append((round(t, 4), reason))

    def _innovation(self) -> float:
        """Squared Mahalanobis distance of the measured tool position from the belief the trial
        planned with, its covariance widened by the gate's slack."""
        b = self.belief
        y = self.dyn.forward(self.sim.measured_joint_angles())[0]
        v = y - b.mean
        S = b.cov + self.st.gate_slack_m**2 * np.eye(3)
        return float(v @ np.linalg.solve(S, v))

    def _record_contact(self, t: float) -> None:
        """What the detection measured: first touch (its encoders: the Kalman measurement)."""
        sim, r = self.sim, self.r
        r.detected, r.time_s = True, t
        s = self._s
        if self._touch_q is None:  # the filtered force had not reached the touch level yet
            r.touch_time_s, r.impact_force_n = t, max(float(s["f_filt"] - s["f_base"]), 0.0)
            r.touch_velocity_mps = self._v_in()
            self._touch_q = sim.measured_joint_angles()  # the impact window runs from here
            s["touched"], s["touch_t"], s["impact"] = True, t, r.impact_force_n
        r.measured_position_m = self.dyn.forward(self._touch_q)[0]  # where it first touched
        self.contact_t = t
        s["contact"] = True

    def record_surface(self, truth, known: set[str]) -> None:
        """For judging, from the ground truth (``Truth``): the surface just hit (the first tool
        contact with one not touched before) and where the tool touched it: the tool's true
        position at the detection, moved along the face's normal onto the geometric touch plane
        (``Truth.on_touch_plane``: the detection comes 30-45 ms after first touch, the tip pressed
        in by then)."""
        p = truth.ee_position()
        for surface, point in truth.tool_contacts():
            if surface not in known:
                self.r.surface, self.r.contact_point_m = surface, point
                p = truth.on_touch_plane(surface, point, p)
                break
        self.r.true_position_m = p
