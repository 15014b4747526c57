"""The compiled detection step (``step_calls.detect_step(D, s, T)`` on the detector's, the step's and
the terms' records, its events completed by ``detection.Detector.events``) against a Python
reference detector, kept here together with the trial's glue (the forces it passes, the touch
reflex's rule): bit for bit, step by step, on generated input sequences that pass through every
branch (first touch, a touch the tool moves on from, the impact window, debounced candidates the
gate accepts or refuses, refused ones logged, the slide start's longer confirmation, a force
that blocks the tool, the touch reflex). A test below checks that the sequences do reach every
branch; the closed-loop runs of the built-in tasks are compared in tests/sim."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import special

from cc_viz.control import detection
from cc_viz.control.fast import kernels
from cc_viz.trial.config import Settings
from cc_viz.trial.records import ContactResult
import step_calls

DT = 0.001


class FakeSim:
    """What a detector reads of the simulator: dt and noisy encoders (the tool's position in the
    first three, seeded)."""

    def __init__(self, seed):
        self.dt, self.rng, self.p = DT, np.random.default_rng(seed), np.zeros(3)

    def measured_joint_angles(self):
        return np.concatenate([self.p, np.zeros(4)]) + self.rng.normal(0.0, 0.002, 7)


class FakeDyn:
    def forward(self, q):
        return q[:3].copy(), None


def dot3(a, b) -> float:
    """a . b summed in index order (what the compiled step's loop computes; numpy's dot may
    round differently)."""
    s = 0.0
    for i in range(len(a)):
        s += float(a[i]) * float(b[i])
    return s


def reference_glue(det, f_before, t, f_meas, f_hat, xd, p, direction, v_path, in_contact, free, alpha, armed):
    """The trial's forces before the detector's step and the touch reflex's rule after it
    (returns (detected, reflex, f_before)).

    The reflex's rule is ``ReferenceDetector.reflex``."""
    f_corrected = f_meas - f_hat if in_contact else f_meas
    if free and not det.touched:
        f_before = f_corrected - f_meas
    v_along = dot3(xd[:3], direction)
    detected, reflex = det.step(t, dot3(p, direction), f_meas + f_before, f_corrected, v_along, v_path, in_contact,
                                alpha, armed, p_into=dot3(p, det.into))
    return detected, reflex, f_before


class ReferenceDetector(detection.Detector):
    """The Python detector the compiled step replaced (its per-step methods and state, as they
    were); the gate, the logs and the surface it shares with ``detection.Detector``, which did
    not change."""

    def __init__(self, sim, dyn, settings, result, belief, direction: np.ndarray, into: np.ndarray):
        super().__init__(sim, dyn, settings, result, belief, direction, into)  # (its compiled state unused)
        self.into = into                       # into the expected surface: the touch's travel
        self._f_filt = self._f_base = 0.0      # filtered force along the motion, its baseline [N]
        self._f_raw = [0.0] * detection.IMPACT_MEDIAN_N  # the last raw samples along the motion [N]
        self._f_k = 0
        self._p0: float | None = None          # tool position along the segment at its start [m]
        self._p = 0.0                          # ... now [m]
        self._p_in = self._touch_p = 0.0       # tool position along ``into`` now and at first touch [m]
        self._v_recent = np.zeros(detection.TOUCH_LOOKBACK)
        self._v_k = 0
        self._touch_q: np.ndarray | None = None  # measured joint angles at first touch [rad]
        self._above_since: float | None = None   # the force has been above the threshold since [s]
        self._candidate_rejected: str | None = None

    def _v_in(self) -> float:
        """The speed it comes in with [m/s]: the fastest of the last detection.TOUCH_LOOKBACK steps (taken
        only when needed: a max over the ring every step would cost more than the rest)."""
        return float(self._v_recent.max())

    def at_slide_start(self, in_contact: bool) -> bool:
        """Whether the tool, held by earlier contacts, has not yet slid ``slide_start_m`` along the
        segment (breaking away from static friction jolts the force there)."""
        return in_contact and self._p0 is not None and self._p - self._p0 < self.st.slide_start_m

    def step(self, t: float, p_along: float, f_touch: np.ndarray, f_corrected: np.ndarray, v_along: float,
             v_path: float, in_contact: bool, alpha: float = 0.0, armed: bool = False,
             p_into: float = 0.0) -> tuple[bool, bool]:
        """One control step at time t [s]; (whether the contact is detected in it, whether the
        touch reflex starts).

        Args:
            p_along: tool position along the segment's direction [m].
            f_touch: force the impact is measured from (existing contacts' prediction before this
                contact removed) [N]. f_corrected: force detection tests (prediction removed) [N].
            v_along: measured speed along the direction [m/s]. v_path: the plan's path speed [m/s].
            in_contact: whether earlier contacts are held (their friction opposes the motion too).
            alpha: the controller activation of the step; armed: whether the reflex may start.
            p_into: tool position along ``into`` [m].
        """
        self._p, self._p_in = p_along, p_into
        if self._p0 is None:
            self._p0 = p_along
        self._measure(t, f_touch, v_along, v_path, in_contact)
        if self.contact_t is not None:
            return False, False
        reflex = self.reflex(t, v_along, v_path, in_contact, alpha, armed)  # before the gate decides
        return self._detect(t, f_corrected, v_path, v_along, in_contact), reflex

    def reflex(self, t, v_along, v_path, in_contact, alpha, armed) -> bool:
        """The touch reflex (``trial.Trial._start_reflex``): a fresh touch (at most REFLEX_FRESH_S
        old) before the blend into the low gains is complete (alpha < 1), while armed; while
        sliding on earlier contacts the tool must also lag the path (below REFLEX_LAG x its
        speed) and be past the slide's start."""
        from cc_viz.trial.trial import REFLEX_FRESH_S, REFLEX_LAG

        return (armed and alpha < 1.0 and self._touch_q is not None and t - self.r.touch_time_s <= REFLEX_FRESH_S
                and (not in_contact or (v_along < REFLEX_LAG * v_path and not self.at_slide_start(in_contact))))

    def _measure(self, t: float, f: np.ndarray, v_along: float, v_path: float, in_contact: bool) -> None:
        """The one impact-force measurement. The force along the motion (existing contacts'
        prediction removed) is median (detection.MEDIAN_N samples) and low-pass filtered; a slow baseline of it follows what sliding on the
        existing contacts leaves (friction the forward model has not learned yet) while the tool
        slides freely (in free space it is zero: the sensor is bias-corrected). First touch is
        where the filtered force first rises ``touch_level_n`` above the baseline; the impact force
        is the peak over ``impact_window_s`` from first touch of the rise of a longer running
        median (detection.IMPACT_MEDIAN_N samples: no solver transient); the trial's press along the new
        contact waits for that window (``impact_window_end``), so it is no part of the impact. A
        touch after which the tool moves on into the surface (along ``into``) by more than
        detection.TOUCH_TRAVEL_M was not one (noise, friction)."""
        st, r, dt = self.st, self.r, self.sim.dt
        # Median of the last detection.MEDIAN_N samples first: the contact solver's stick-slip jolts (one to
        # three steps of tens of N, seen when a sliding tool sticks) are no impact; then the low-pass.
        k = self._f_k % detection.IMPACT_MEDIAN_N
        self._f_raw[k] = -dot3(f, self.dir)
        self._f_k += 1
        last = self._f_raw[k - detection.MEDIAN_N + 1:k + 1] if k >= detection.MEDIAN_N - 1 else \
            self._f_raw[k - detection.MEDIAN_N + 1:] + self._f_raw[:k + 1]
        along = sorted(last)[detection.MEDIAN_N // 2]
        self._f_filt += (along - self._f_filt) * min(dt / st.force_filter_s, 1.0)
        rise = self._f_filt - self._f_base
        if self.contact_t is None:
            if self._touch_q is None:
                # The speed it comes in with: the fastest of the last detection.TOUCH_LOOKBACK steps (a
                # slow touch may stop the tool before the force reaches the touch level).
                self._v_recent[self._v_k % detection.TOUCH_LOOKBACK] = v_along
                self._v_k += 1
                if rise > st.touch_level_n:
                    r.touch_time_s, r.touch_velocity_mps, r.impact_force_n = t, self._v_in(), self._impact_rise()
                    self._touch_q = self.sim.measured_joint_angles()
                    self._touch_p = self._p_in
                elif in_contact and v_along >= 0.5 * v_path:
                    self._f_base += (self._f_filt - self._f_base) * min(dt / detection.BASELINE_S, 1.0)
            elif self._above_since is None and self._p_in - self._touch_p > detection.TOUCH_TRAVEL_M:
                self._touch_q = None
                self._f_base = min(self._f_filt, self._f_base + rise)
                r.touch_time_s = r.touch_velocity_mps = r.impact_force_n = float("nan")
        if rise > r.peak_force_n:
            r.peak_force_n = rise
        if self._touch_q is not None and t <= self.impact_window_end:
            r.impact_force_n = max(r.impact_force_n, self._impact_rise())

    def _impact_rise(self) -> float:
        """The rise above the baseline of the detection.IMPACT_MEDIAN_N-sample running median [N]."""
        return sorted(self._f_raw)[detection.IMPACT_MEDIAN_N // 2] - self._f_base

    def _detect(self, t: float, f: np.ndarray, v_path: float, v_along: float, in_contact: bool) -> bool:
        """Contact = a force along the motion above the threshold (debounced) that existing
        contacts do not explain, with the tool stopped by it, near where the belief expects it;
        one far from the belief must block the tool for ``confirm_s`` to count."""
        st = self.st
        # The environment's reaction opposes the motion. While already in contact friction does
        # too; an obstacle, unlike friction, stops the tool: it must lag the path speed by half.
        along = -dot3(f, self.dir)
        stopped = not in_contact or (v_path > 1e-3 and v_along < 0.5 * v_path)
        # A force no friction makes: the tool is blocked, wherever the belief says (a slide's start
        # included, where a tool held by friction also looks stopped).
        blocked = along > detection.HIGH_FORCE_FACTOR * st.contact_threshold_n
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

    def _record_contact(self, t: float) -> None:
        """What the detection measured: first touch (its encoders: the Kalman measurement)."""
        sim, r = self.sim, self.r
        r.detected, r.time_s = True, t
        if self._touch_q is None:  # the filtered force had not reached the touch level yet
            r.touch_time_s, r.impact_force_n = t, max(self._f_filt - self._f_base, 0.0)
            r.touch_velocity_mps = self._v_in()
            self._touch_q = sim.measured_joint_angles()  # the impact window runs from here
        r.measured_position_m = self.dyn.forward(self._touch_q)[0]  # where it first touched
        self.contact_t = t


def scenario(seed: int, steps: int = 700):
    """A detector's inputs for ``steps`` steps: phases of 5-150 ms, each with a force along the
    motion (none, about the touch level, above the threshold, blocking), a path speed the tool
    keeps or lags, earlier contacts held or not, a predicted force, alpha (before, in, after the
    blend) and whether the reflex is armed, and now and then a jump of the tool 6 mm on along the
    segment (a touch it moves on from)."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    into = d + (np.tan(np.radians(rng.uniform(0.0, 70.0))) * _unit_normal_to(d, rng) if rng.random() < 0.5 else 0.0)
    into /= np.linalg.norm(into)
    p = rng.uniform(-0.3, 0.3, 3)
    out, k = [], 0
    while k < steps:
        n = int(rng.integers(5, 40) if rng.random() < 0.5 else rng.integers(40, 150))
        level = rng.choice([0.0, rng.uniform(0.5, 2.5), rng.uniform(3.2, 8.0), rng.uniform(10.0, 25.0)])
        v_path = float(rng.choice([0.0, 0.0005, 0.02, 0.05]))
        lag = float(rng.choice([1.0, 0.8, 0.3, 0.0]))
        in_contact = bool(rng.random() < 0.4)
        free = bool(rng.random() < 0.85)
        f_hat = rng.normal(0.0, 1.0, 3) if rng.random() < 0.5 else np.zeros(3)
        jump = rng.random() < 0.2
        alpha = float(rng.choice([0.0, 0.0, 0.5, 1.0]))
        armed = bool(rng.random() < 0.7)
        for _ in range(n):
            xd = np.concatenate([v_path * lag * d + rng.normal(0.0, 0.002, 3), rng.normal(0.0, 0.1, 3)])
            p = p + xd[:3] * DT + (0.006 * d if jump and rng.random() < 0.05 else 0.0)
            f = -level * d + rng.normal(0.0, 0.3, 3) + (f_hat if in_contact else 0.0)
            out.append((f, f_hat.copy(), xd, p.copy(), v_path, in_contact, free, alpha, armed))
            k += 1
    return d, into, out[:steps]


def _unit_normal_to(d, rng):
    """A random unit vector normal to the unit vector d."""
    u = np.cross(d, rng.normal(size=3))
    return u / np.linalg.norm(u)


def _confidence(lam: float) -> float:
    """The confidence whose lambda (``Settings.lam``, chi-square 3 dof) is ``lam``."""
    return float(special.gammainc(1.5, lam / 2.0))


def _settings(rng):
    return Settings(transition_time_s=0.4, confidence=_confidence(float(rng.uniform(2.0, 12.0))),
                    contact_threshold_n=3.0, debounce_s=float(rng.choice([0.002, 0.004, 0.01])), stable_contact_s=0.15,
                    timeout_s=30.0, impact_window_s=float(rng.choice([0.02, 0.08])),
                    confirm_s=float(rng.choice([0.02, 0.1])), slide_start_m=float(rng.choice([0.002, 0.01])))


def _pair(seed):
    """A reference and a compiled detector on the same settings, belief and result, with
    separate simulators seeded alike."""
    rng = np.random.default_rng([seed, 1])
    st_ = _settings(rng)
    d, into, steps = scenario(seed)
    far = rng.choice([0.0, 0.05, 0.2])  # the tool's path near the belief, off it, far outside its gate
    belief = SimpleNamespace(mean=steps[0][3] + d * rng.uniform(0.0, 0.06) + rng.normal(0.0, 0.01 + far, 3),
                             cov=np.diag(rng.uniform(0.002, 0.03, 3) ** 2))
    made = []
    for cls in (ReferenceDetector, detection.Detector):
        sim = FakeSim(seed)
        made.append((cls(sim, FakeDyn(), st_, ContactResult(name="c"), belief, d, into), sim))
    return d, steps, made


def _same(a, b):
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return a is not None and b is not None and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def _compare(ref, new, k):
    D = new._s  # the compiled state's record
    none_nan = lambda x: float("nan") if x is None else x  # noqa: E731
    pairs = {"f_filt": (ref._f_filt, D["f_filt"]), "f_base": (ref._f_base, D["f_base"]),
             "p": (ref._p, D["p"]), "p_in": (ref._p_in, D["p_in"]), "p0": (ref._p0, D["p0"] if D["has_p0"] else None),
             "touch_p": (ref._touch_p, D["touch_p"]), "above": (none_nan(ref._above_since), D["above"]),
             "f_k": (ref._f_k, D["f_k"]), "v_k": (ref._v_k, D["v_k"]),
             "touched": (ref._touch_q is not None, D["touched"]), "contact": (ref.contact_t is not None, D["contact"]),
             "raw": (np.array(ref._f_raw), D["raw"]), "v_ring": (ref._v_recent, D["speeds"])}
    for name, (a, b) in pairs.items():
        ok = np.array_equal(np.asarray(a, float), np.asarray(b, float), equal_nan=True) if a is not None else b is None
        assert ok, f"step {k}: {name} {a!r} != {b!r}"
    assert (ref._touch_q is None) == (new._touch_q is None) and _same(ref._touch_q, new._touch_q) or \
        ref._touch_q is None and new._touch_q is None, f"step {k}: touch_q"
    assert ref._candidate_rejected == new._candidate_rejected, f"step {k}: candidate"
    assert ref.contact_t == new.contact_t, f"step {k}: contact_t"
    for f in dataclasses.fields(ContactResult):
        a, b = getattr(ref.r, f.name), getattr(new.r, f.name)
        assert _same(a, b), f"step {k}: result.{f.name} {a!r} != {b!r}"


def compiled_step(new, s, T, t, f, f_hat, xd, p, v_path, in_contact, free, alpha, armed):
    """One step of the compiled detector as ``kernels.run_steps`` does it: the step's record s and
    the terms' T filled (T.p, T.xd the tool's position and twist), ``detect_step`` on the records,
    what it found completed by the Detector (``Trial._detected``: all but the reflex's bit).
    Returns (detected, reflex, the event bits)."""
    from cc_viz.trial.trial import REFLEX_FRESH_S, REFLEX_LAG

    s["t"], s["dt"], s["f_meas"], s["f_hat"], s["v"] = t, DT, f, f_hat, v_path
    s["in_contact"], s["free"], s["alpha"], s["reflex_armed"] = in_contact, free, alpha, armed
    s["reflex_lag"], s["reflex_fresh"] = REFLEX_LAG, REFLEX_FRESH_S
    T["xd"], T["p"] = xd, p
    ev = int(step_calls.detect_step(new.state[0], s, T))
    rest = ev & ~kernels.EV_REFLEX
    return (new.events(rest, t) if rest else False), bool(ev & kernels.EV_REFLEX), ev


def run_pair(seed):
    """Both detectors through one scenario, compared after every step; the compiled one's event
    bits of every step and what the Detector made of them (for the coverage test)."""
    d, steps, ((ref, ref_sim), (new, new_sim)) = _pair(seed)
    fb_ref, events = np.zeros(3), []
    st_, terms = np.zeros(1, kernels.STEP), np.zeros(1, kernels.TERMS)  # the step's fields persist (f_before)
    s, T = st_[0], terms[0]
    t = 0.0
    for k, (f, f_hat, xd, p, v_path, in_contact, free, alpha, armed) in enumerate(steps):
        t += DT  # the trial's clock
        ref_sim.p = new_sim.p = p
        got_ref, reflex_ref, fb_ref = reference_glue(ref, fb_ref, t, f, f_hat, xd, p, d, v_path, in_contact, free,
                                                     alpha, armed)
        got_new, reflex_new, ev = compiled_step(new, s, T, t, f, f_hat, xd, p, v_path, in_contact, free, alpha, armed)
        events.append((ev, got_new))
        assert got_ref == got_new, f"step {k}: detected {got_ref} != {got_new}"
        assert reflex_ref == reflex_new, f"step {k}: reflex {reflex_ref} != {reflex_new}"
        assert np.array_equal(fb_ref, s["f_before"]), f"step {k}: f_before"
        assert new.v_along == dot3(xd[:3], d)
        _compare(ref, new, k)
        assert ref_sim.rng.bit_generator.state == new_sim.rng.bit_generator.state, f"step {k}: encoder draws differ"
    return events


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31))
def test_the_compiled_detector_equals_the_python_one_bit_for_bit(seed):
    run_pair(seed)


def test_the_sequences_reach_every_branch():
    seen = {name: 0 for name in ("EV_TOUCH", "EV_UNTOUCH", "EV_PEAK", "EV_IMPACT", "EV_REJECT", "EV_CLEAR",
                                 "EV_REFLEX")}
    accepted = refused = 0
    for seed in range(40):
        for ev, detected in run_pair(seed):
            for name in seen:
                seen[name] += bool(ev & getattr(kernels, name))
            if ev & kernels.EV_CANDIDATE:
                accepted += detected
                refused += not detected
    assert min(seen.values()) > 0 and accepted > 0 and refused > 0, (seen, accepted, refused)


@pytest.mark.parametrize("rate", [1.0, -1.0])
def test_the_baseline_follows_a_drifting_sensor_offset(rate):
    """Sliding on an earlier contact at the path speed, the force along the motion drifts at rate
    [N/s] for 2 s (a sensor offset, or friction the forward model has not learned), with the
    sensor's 0.3 N noise. The detector's baseline follows it: a ramp through the running median
    (MEDIAN_N // 2 steps late), the force filter and the baseline's first-order filter (gains k:
    (1 - k) / k steps late each), so from 0.5 s on it trails the offset by rate x that lag (0.1 N)
    on average within 0.02 N, at most 0.1 N off (the noise, filtered); the rise above it stays
    below the touch level (no touch). A baseline that stayed put would see the offset rise 1 N
    above it after 1 s: a touch."""
    st_ = Settings(transition_time_s=0.4, confidence=_confidence(7.8),
                   contact_threshold_n=3.0, debounce_s=0.004, stable_contact_s=0.15, timeout_s=30.0)
    d, v_path = np.array([1.0, 0.0, 0.0]), 0.05
    belief = SimpleNamespace(mean=np.zeros(3), cov=np.eye(3) * 1e-4)
    det = detection.Detector(FakeSim(0), FakeDyn(), st_, ContactResult(name="c"), belief, d)
    st_rec, terms = np.zeros(1, kernels.STEP), np.zeros(1, kernels.TERMS)
    rng, p, xd = np.random.default_rng(3), np.zeros(3), np.r_[v_path * d, np.zeros(3)]
    k_filt, k_base = min(DT / st_.force_filter_s, 1.0), min(DT / detection.BASELINE_S, 1.0)
    lag_s = (detection.MEDIAN_N // 2 + (1 - k_filt) / k_filt + (1 - k_base) / k_base) * DT
    events, behind = 0, []   # how far the baseline is from the offset lag_s ago [N], from 0.5 s on
    for i in range(1, 2001):
        t = i * DT
        p = p + xd[:3] * DT
        f = -rate * t * d + rng.normal(0.0, 0.3, 3)   # the sensor reads the tool pushed back by the offset
        _, _, ev = compiled_step(det, st_rec[0], terms[0], t, f, np.zeros(3), xd, p, v_path, True, True, 0.0, False)
        events |= ev
        if t >= 0.5:
            behind.append(det.state[0]["f_base"] - rate * (t - lag_s))
    print("baseline - lagged offset [N]: mean", np.mean(behind), "std", np.std(behind), "max", np.abs(behind).max())
    assert abs(np.mean(behind)) < 0.02 and np.abs(behind).max() < 0.1
    assert not events & (kernels.EV_TOUCH | kernels.EV_CANDIDATE), events
    assert np.isnan(det.r.touch_time_s) and not det.r.detected


def test_the_window_lengths_are_the_records_not_compiled_in():
    """numba's cache would keep a global's compile-time value: the lengths are the shapes of the
    detector record's arrays (``kernels.detect_dtype``), and each record type compiles its own."""
    for n_median, n_impact, n_lookback in ((9, 25, 200), (5, 21, 150)):
        D_arr = np.zeros(1, kernels.detect_dtype(n_median, n_impact, n_lookback))
        D = D_arr[0]
        D["n_median"], D["above"], D["k_filt"], D["dir"] = n_median, np.nan, 1.0, [1.0, 0.0, 0.0]
        D["touch_level"] = D["threshold"] = 1e9
        st_, terms = np.zeros(1, kernels.STEP), np.zeros(1, kernels.TERMS)
        s = st_[0]
        s["dt"], s["free"] = DT, True
        for i in range(30):  # raw force along the motion: 0, 1, ..., 29 N
            s["t"] += DT
            s["f_meas"] = [-float(i), 0.0, 0.0]
            step_calls.detect_step(D, s, terms[0])
        # the median of the last n_median (29 - n_median + 1 .. 29), unfiltered (gain 1)
        assert D["f_filt"] == 29 - n_median // 2
        assert D["raw"].shape == (n_impact,) and D["speeds"].shape == (n_lookback,) and D["last"].shape == (n_median,)
        assert D["f_k"] == 30 and D["v_k"] == 30
        ring = np.zeros(n_impact)
        for i in range(30):
            ring[i % n_impact] = i
        assert np.array_equal(D["raw"], ring)


_SAMPLES = st.lists(st.sampled_from([0.0, -0.0, 1.0, -1.0, 2.5, np.nan, np.inf, -np.inf]) | st.floats(-50, 50),
                    min_size=1, max_size=25)


@settings(deadline=None)  # the first example compiles the kernel for Python's call
@given(_SAMPLES)
def test_the_medians_insertion_sort_takes_the_element_np_sort_would(samples):
    """The detector's medians (kernels._median) sort in place by insertion: at every index the
    element numpy's sort puts there (NaN last, duplicates and signed zeros included)."""
    a = np.array(samples)
    expected = np.sort(a)
    got = a.copy()
    median = step_calls.median(got)
    np.testing.assert_array_equal(got, expected)
    assert np.array_equal([median], [expected[len(a) // 2]], equal_nan=True)
