"""Contact detection and the impact-force measurement of one segment expecting a contact.

Only what a real robot knows drives them: the F/T force along the motion (the force predicted
for existing contacts removed), the measured speed and position along the segment (from the
controller's state) and the noisy encoders (the Kalman measurement). The simulator's ground
truth (true position, contact point, surface) is recorded for evaluation only.
"""

from __future__ import annotations

import numpy as np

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

    Args:
        sim: the simulator (dt, noisy encoders; ground truth for the record).
        dyn: the arm's dynamics (forward kinematics of the measured joint angles).
        settings: the trial's ``Settings``.
        result: the contact's ``ContactResult`` (updated in place).
        belief: the belief the trial planned with (the innovation gate).
        direction: (3,) unit direction of the segment.
    """

    def __init__(self, sim, dyn, settings, result, belief, direction: np.ndarray):
        self.sim, self.dyn, self.st, self.r, self.belief, self.dir = sim, dyn, settings, result, belief, direction
        self.contact_t: float | None = None    # when the contact was detected [s]
        self._f_filt = self._f_base = 0.0      # filtered force along the motion, its baseline [N]
        self._f_raw = [0.0] * IMPACT_MEDIAN_N  # the last raw samples along the motion [N]
        self._f_k = 0
        self._p0: float | None = None          # tool position along the segment at its start [m]
        self._p = self._touch_p = 0.0          # ... now and at first touch [m]
        self._v_recent = np.zeros(TOUCH_LOOKBACK)
        self._v_k = 0
        self._touch_q: np.ndarray | None = None  # measured joint angles at first touch [rad]
        self._above_since: float | None = None   # the force has been above the threshold since [s]
        self._candidate_rejected: str | None = None

    def _v_in(self) -> float:
        """The speed it comes in with [m/s]: the fastest of the last TOUCH_LOOKBACK steps (taken
        only when needed: a max over the ring every step would cost more than the rest)."""
        return float(self._v_recent.max())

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

    def at_slide_start(self, in_contact: bool) -> bool:
        """Whether the tool, held by earlier contacts, has not yet slid ``slide_start_m`` along the
        segment (breaking away from static friction jolts the force there)."""
        return in_contact and self._p0 is not None and self._p - self._p0 < self.st.slide_start_m

    def step(self, t: float, p_along: float, f_touch: np.ndarray, f_corrected: np.ndarray, v_along: float,
             v_path: float, in_contact: bool) -> bool:
        """One control step at time t [s]; True when the contact is detected in it.

        Args:
            p_along: tool position along the segment's direction [m].
            f_touch: force the impact is measured from (existing contacts' prediction before this
                contact removed) [N]. f_corrected: force detection tests (prediction removed) [N].
            v_along: measured speed along the direction [m/s]. v_path: the plan's path speed [m/s].
            in_contact: whether earlier contacts are held (their friction opposes the motion too).
        """
        self._p = p_along
        if self._p0 is None:
            self._p0 = p_along
        self._measure(t, f_touch, v_along, v_path, in_contact)
        return self.contact_t is None and self._detect(t, f_corrected, v_path, v_along, in_contact)

    def _measure(self, t: float, f: np.ndarray, v_along: float, v_path: float, in_contact: bool) -> None:
        """The one impact-force measurement. The force along the motion (existing contacts'
        prediction removed) is median (MEDIAN_N samples) and low-pass filtered; a slow baseline of it follows what sliding on the
        existing contacts leaves (friction the forward model has not learned yet) while the tool
        slides freely (in free space it is zero: the sensor is bias-corrected). First touch is
        where the filtered force first rises ``touch_level_n`` above the baseline; the impact force
        is the peak over ``impact_window_s`` from first touch of the rise of a longer running
        median (IMPACT_MEDIAN_N samples: no solver transient); the trial's press along the new
        contact waits for that window (``impact_window_end``), so it is no part of the impact. A
        touch after which the tool moves on by more than TOUCH_TRAVEL_M was not one (noise,
        friction)."""
        st, r, dt = self.st, self.r, self.sim.dt
        # Median of the last MEDIAN_N samples first: the contact solver's stick-slip jolts (one to
        # three steps of tens of N, seen when a sliding tool sticks) are no impact; then the low-pass.
        k = self._f_k % IMPACT_MEDIAN_N
        self._f_raw[k] = -float(f.dot(self.dir))
        self._f_k += 1
        last = self._f_raw[k - MEDIAN_N + 1:k + 1] if k >= MEDIAN_N - 1 else \
            self._f_raw[k - MEDIAN_N + 1:] + self._f_raw[:k + 1]
        along = sorted(last)[MEDIAN_N // 2]
        self._f_filt += (along - self._f_filt) * min(dt / st.force_filter_s, 1.0)
        rise = self._f_filt - self._f_base
        if self.contact_t is None:
            if self._touch_q is None:
                # The speed it comes in with: the fastest of the last TOUCH_LOOKBACK steps (a
                # slow touch may stop the tool before the force reaches the touch level).
                self._v_recent[self._v_k % TOUCH_LOOKBACK] = v_along
                self._v_k += 1
                if rise > st.touch_level_n:
                    r.touch_time_s, r.touch_velocity_mps, r.impact_force_n = t, self._v_in(), self._impact_rise()
                    self._touch_q = self.sim.measured_joint_angles()
                    self._touch_p = self._p
                elif in_contact and v_along >= 0.5 * v_path:
                    self._f_base += (self._f_filt - self._f_base) * min(dt / BASELINE_S, 1.0)
            elif self._above_since is None and self._p - self._touch_p > TOUCH_TRAVEL_M:
                self._touch_q = None
                self._f_base = min(self._f_filt, self._f_base + rise)
                r.touch_time_s = r.touch_velocity_mps = r.impact_force_n = float("nan")
        if rise > r.peak_force_n:
            r.peak_force_n = rise
        if self._touch_q is not None and t <= self.impact_window_end:
            r.impact_force_n = max(r.impact_force_n, self._impact_rise())

    def _impact_rise(self) -> float:
        """The rise above the baseline of the IMPACT_MEDIAN_N-sample running median [N]."""
        return sorted(self._f_raw)[IMPACT_MEDIAN_N // 2] - self._f_base

    def _detect(self, t: float, f: np.ndarray, v_path: float, v_along: float, in_contact: bool) -> bool:
        """Contact = a force along the motion above the threshold (debounced) that existing
        contacts do not explain, with the tool stopped by it, near where the belief expects it;
        one far from the belief must block the tool for ``confirm_s`` to count."""
        st = self.st
        # The environment's reaction opposes the motion. While already in contact friction does
        # too; an obstacle, unlike friction, stops the tool: it must lag the path speed by half.
        along = -float(f.dot(self.dir))
        stopped = not in_contact or (v_path > 1e-3 and v_along < 0.5 * v_path)
        # A force no friction makes: the tool is blocked, wherever the belief says (a slide's start
        # included, where a tool held by friction also looks stopped).
        blocked = along > HIGH_FORCE_FACTOR * st.contact_threshold_n
        at_start = self.at_slide_start(in_contact)
        if at_start and not blocked:
            self._above_since = None
            return False
        if along > st.contact_threshold_n and stopped:
            if self._above_since is None:
                self._above_since = t
            held = t - self._above_since
            if at_start:  # breaking away can jolt too: only a block that lasts is a contact here
                return held >= st.confirm_s and self._accept(t, held, blocked)
            return held >= st.debounce_s and self._accept(t, held, blocked)
        if self._above_since is not None and t - self._above_since >= st.debounce_s:
            self._reject(t, self._candidate_rejected or "force without the tool stopped")
        self._above_since = None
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
        """What the detection measured: first touch (its encoders: the Kalman measurement), and
        for evaluation the true position and the surface hit."""
        sim, r = self.sim, self.r
        r.detected, r.time_s = True, t
        if self._touch_q is None:  # the filtered force had not reached the touch level yet
            r.touch_time_s, r.impact_force_n = t, max(self._f_filt - self._f_base, 0.0)
            r.touch_velocity_mps = self._v_in()
            self._touch_q = sim.measured_joint_angles()  # the impact window runs from here
        r.measured_position_m = self.dyn.forward(self._touch_q)[0]  # where it first touched
        r.true_position_m = sim.ee_position()
        self.contact_t = t

    def record_surface(self, known: set[str]) -> None:
        """The surface just hit: the first tool contact with one not touched before (ground truth)."""
        for surface, point in self.sim.tool_contacts():
            if surface not in known:
                self.r.surface, self.r.contact_point_m = surface, point
                break
