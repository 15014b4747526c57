"""What one contact learns from one trial: the belief update and the next approach velocity.

These are the framework's learning rules, written once (``Experiment.learn`` applies them after
every trial, and replays them when a guess is edited). Only what a real robot knows drives them:
the measured contact position (forward kinematics of noisy encoders), the wrist force, the measured
speed at first touch and the belief; never the simulator's ground truth.

Belief (paper Eq. 1, made safe):
  - The measurement noise R of a detected contact is the sum of four named, independent terms
    (:class:`MeasurementNoise`, each a std [m] per axis, R = sum of their variances x I): the
    tool's calibration and kinematic model (the task's ``measurement_std_m``), the encoder noise
    through the arm (``noise.encoder_rad`` x the lever arms), the travel during the detection
    delay at the touch speed, and the tip's deflection at the first-touch level
    (:func:`measurement_noise`).
  - A detection inside the region is fused as is. One far outside it (a surface that moved, a
    badly wrong guess) first widens the belief by the innovation's outer product, then is fused:
    the mean moves to it without the old, tight covariance pretending to know better.
  - A contact that was never found widens its belief (std doubled, at most ``MAX_STD_M``).
  - Between trials the process model applies: Sigma <- Sigma + Q.

Approach velocity (paper Eq. 4 and Table 1, made safe):
  - Each pair records the speed measured along the approach at first touch, not the command.
  - The force-velocity line is used only when trustworthy (:meth:`ImpactModel.trusted_fit`), else
    Eq. 4, and Eq. 4 only when the contact was met at the approach velocity. Its slope gives a
    Newton step from this trial's own (velocity, force) point, so a stale intercept (a surface
    that moved, a curved relation) cannot pull the velocity away from a force already on target.
    A step up beyond every velocity tried is damped (``EXTRAPOLATION_STEP``).
  - An impact above the contact's maximum lowers the velocity (also in a failed trial).
  - Each trial changes the velocity by at most ``MAX_STEP_RATIO`` of itself, and never to one
    whose predicted impact exceeds the maximum (:func:`safe_velocity`).

Pure numpy; no simulator imports.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from cc_viz.belief.prediction import ContactFilter
from cc_viz.learning.impact import ImpactModel

MAX_STEP_RATIO = 0.5
"""A trial changes an approach velocity by at most this fraction of it."""
SAFETY_FACTOR = 1.25
"""Without a trusted fit, impacts are predicted as this times the worst force per speed seen."""
MAX_STD_M = 0.2
"""A widened belief's std stays below this on every axis [m]."""
TOUCH_DELAY_S = 0.004
"""Travel during the touch filter's delay: speed x this [m] (the force filter's ~3 ms, and a step)."""
TOUCH_LEVEL_N = 1.0
"""The force rise that marks first touch [N], where the measured position is taken (``detection``)."""
TIP_STIFFNESS_N_PER_M = 2000.0
"""The contact's stiffness at first touch [N/m] (the tip's compliant contact, ~2 kN/m at 1 N)."""
DEFLECTION_M = TOUCH_LEVEL_N / TIP_STIFFNESS_N_PER_M
"""The tip's deflection at the touch level [m]: 1 N / 2 kN/m = 0.5 mm."""
JOINTS = 7
LEVER_M = 1.0
"""Each joint's distance to the tip is at most this [m] (the Panda reaches 0.855 m from joint 1's
axis, the tool adds its length): an encoder error of e rad moves the tip at most e x LEVER_M."""
MIN_IMPACT_SPEED_RATIO = 0.3
"""A touch slower than this fraction of the commanded approach velocity made no impact."""
SAME_SPEED_TOL = 0.35
"""Met at the approach velocity: measured touch speed within this fraction of the command."""
EXTRAPOLATION_STEP = 0.75
"""A fit's step up to a velocity above every one tried is taken at this fraction of it: there the
line is extrapolated, and where a low-speed force floor flattened it, impacts rise faster than it
says (seen on walls: 40 N/(m/s) at 0.05 m/s, 120 at 0.15). An impact over target is the costly side."""


class BeliefOutcome(NamedTuple):
    """What a trial did to one contact's belief. kind: "fused" | "widened" | "missed" | "none"."""

    kind: str
    measurement_std_m: float | None = None


class VelocityOutcome(NamedTuple):
    """The next approach velocity [m/s] and the rule that gave it (for the summary)."""

    velocity_mps: float
    rule: str


class MeasurementNoise(NamedTuple):
    """The measurement model of one detected contact position: its named error terms, each a
    standard deviation per axis [m], independent of each other. R = (sum of their squares) I.

    Attributes:
        calibration_m: the tool's calibration and the arm's kinematic model (where FK puts the tip
            centre vs where it is), the task's ``measurement_std_m``.
        encoder_m: the joint encoders' noise through the arm, ``encoder_rad x LEVER_M x sqrt(7)``
            (a bound: every joint's error moving the tip by its full lever arm, independently).
        delay_m: the travel between the surface's first push and the touch being marked: touch
            speed x ``TOUCH_DELAY_S``.
        deflection_m: the tip pressed in at the first-touch level, ``DEFLECTION_M``.
    """

    calibration_m: float
    encoder_m: float
    delay_m: float
    deflection_m: float

    @property
    def std_m(self) -> float:
        """sqrt of R's diagonal [m]: the terms in quadrature."""
        return math.sqrt(self.calibration_m**2 + self.delay_m**2 + self.deflection_m**2 + self.encoder_m**2)

    @property
    def cov_m2(self) -> np.ndarray:
        """R (3, 3) [m^2]."""
        return self.std_m**2 * np.eye(3)


def measurement_noise(calibration_m: float, touch_speed_mps: float, encoder_rad: float = 0.0) -> MeasurementNoise:
    """The terms of one detection's measurement noise (:class:`MeasurementNoise`): the task's
    calibration std [m], the touch speed [m/s] (nan: unknown, taken as 0) and the encoder noise
    std [rad]."""
    v = abs(touch_speed_mps) if math.isfinite(touch_speed_mps) else 0.0
    return MeasurementNoise(calibration_m=float(calibration_m), encoder_m=float(encoder_rad) * LEVER_M * math.sqrt(JOINTS),
                            delay_m=v * TOUCH_DELAY_S, deflection_m=DEFLECTION_M)


def measurement_std(calibration_m: float, touch_speed_mps: float, encoder_rad: float = 0.0) -> float:
    """The std of one detected contact position [m]: :func:`measurement_noise`'s terms in quadrature."""
    return measurement_noise(calibration_m, touch_speed_mps, encoder_rad).std_m


def update_belief(f: ContactFilter, y: np.ndarray | None, r_std_m: float | None, lam: float) -> BeliefOutcome:
    """Fuse a detected position y [m] with std r_std_m, or widen the belief if y is None (missed)."""
    b = f.belief
    if y is None:
        std = np.sqrt(np.diag(b.cov))
        factor = np.maximum(np.minimum(2.0, MAX_STD_M / std), 1.0)  # per axis, never shrinking
        f.scale(factor)
        return BeliefOutcome("missed")
    R = r_std_m**2 * np.eye(3)
    v = np.asarray(y, float) - b.mean
    kind = "fused"
    if float(v @ np.linalg.solve(b.cov + R, v)) > lam:  # far outside the region
        f.widen(np.outer(v, v))
        kind = "widened"
    f.update(y, R)
    return BeliefOutcome(kind, r_std_m)


def belief_step(f: ContactFilter, y: np.ndarray | None, r_std_m: float | None, missed: bool,
                lam: float) -> BeliefOutcome:
    """One trial's whole belief step for one contact: fuse a detection (y [m], std r_std_m), or
    widen a missed contact, or neither; then the process model (Sigma += Q) for the next trial."""
    if y is not None:
        out = update_belief(f, y, r_std_m, lam)
    elif missed:
        out = update_belief(f, None, None, lam)
    else:
        out = BeliefOutcome("none")
    f.predict()
    return out


def replay_belief(f: ContactFilter, measured_m, outcome, lam: float) -> BeliefOutcome:
    """:func:`belief_step` again from what a trial recorded for the contact: its measured position
    ``measured_m`` [m] and ``outcome`` (a ``history.ContactOutcome``: the belief update's kind and
    the measurement's std). E.g. after the initial guess was edited, the same measurements are
    replayed onto the new prior."""
    fused = outcome.belief_update in ("fused", "widened")
    y = np.asarray(measured_m, float) if fused else None
    return belief_step(f, y, outcome.measurement_std_m if fused else None, outcome.belief_update == "missed", lam)


def predicted_impact(model: ImpactModel, v: float) -> float | None:
    """Predicted impact force [N] at approach velocity v [m/s]: the trusted line, else a cautious
    proportional bound (the worst force per speed seen, times SAFETY_FACTOR); None without data."""
    fit = model.trusted_fit()
    if fit is not None:
        return fit.force_at(v)
    if not len(model):
        return None
    ratio = max(f / vi for vi, f in zip(model.velocities, model.forces))
    return SAFETY_FACTOR * max(ratio, 0.0) * v


def safe_velocity(model: ImpactModel, v: float, limit_n: float, v_min: float) -> float:
    """v [m/s] lowered (bisection) until its predicted impact is at most limit_n [N]."""
    pred = predicted_impact(model, v)
    if pred is None or pred <= limit_n:
        return v
    lo, hi = v_min, v
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if predicted_impact(model, mid) <= limit_n:
            lo = mid
        else:
            hi = mid
    return lo


def next_velocity(model: ImpactModel, v_cmd: float, touch_speed: float, impact_n: float, target_n: float,
                  limit_n: float, beta: float, v_min: float, v_max: float, rule: str = "auto") -> VelocityOutcome:
    """The next trial's approach velocity after a contact measured impact_n [N].

    Args:
        model: the contact's (speed, force) pairs, this trial's already added.
        v_cmd: the approach velocity this trial commanded [m/s].
        touch_speed: speed measured along the approach at first touch [m/s] (nan if unknown).
        impact_n, target_n, limit_n: measured, desired and maximum impact force [N].
        beta: Eq. 4's learning rate [(m/s)/N].
        v_min, v_max: the safe range [m/s].
        rule: "auto" (trusted fit, else Eq. 4) or "eq4" (Eq. 4 only: H2's experiment, a task's
            ``controller.velocity_rule``; "update" is the same, its older name).

    The outcome's rule names what gave the velocity: "Eq. 4", "fit (slope)" (a Newton step on the
    line), "fit", "kept (...)", with ", damped ...", ", capped ..." or "lowered ..." when a bound
    changed it.
    """
    at_speed = math.isfinite(touch_speed) and abs(touch_speed - v_cmd) <= SAME_SPEED_TOL * v_cmd
    eq4_only = rule in ("eq4", "update")
    fit = None if eq4_only else model.trusted_fit()
    if fit is not None and at_speed:
        # Newton step with the fitted slope from this trial's own point: the line's intercept may
        # be stale (a moved surface, curvature away from the data), its slope is what is known.
        # The force this velocity gives: the measurement and the line's prediction averaged, so
        # one noisy impact moves the velocity half as far. The line is in touch speeds (the pairs'),
        # so it is read at this trial's touch speed: read at the command, a tip lagging it (here up
        # to 35 %) looked faster than it was and stepped the velocity down under the target.
        f_est = 0.5 * (impact_n + fit.force_at(touch_speed))
        v, how = v_cmd + (target_n - f_est) / fit.slope, "fit (slope)"
    elif fit is not None:  # met off the approach speed: only the line says what v_cmd gives
        v, how = (target_n - fit.intercept) / fit.slope, "fit"
    elif at_speed or eq4_only:
        v, how = v_cmd + beta * (target_n - impact_n), "Eq. 4"
    else:  # met early at another speed: the force says nothing about v_cmd (the pair feeds the fit)
        v, how = v_cmd, "kept (met off the approach speed)"
    if fit is not None and v > v_cmd and v > max(model.velocities):
        v, how = v_cmd + EXTRAPOLATION_STEP * (v - v_cmd), how + ", damped (beyond the velocities tried)"
    if impact_n > limit_n and at_speed:  # (met faster, off the approach speed, it says where, not how fast)
        v, how = min(v, v_cmd * max(target_n / impact_n, 1.0 - MAX_STEP_RATIO)), "lowered (impact over the limit)"
    v = min(max(v, v_cmd * (1.0 - MAX_STEP_RATIO)), v_cmd * (1.0 + MAX_STEP_RATIO))
    v = min(max(v, v_min), v_max)
    safe = safe_velocity(model, v, limit_n, v_min)
    if safe < v:
        v, how = safe, how + ", capped by the impact limit"
    return VelocityOutcome(float(v), how)


def after_failure(v_cmd: float, peak_n: float, target_n: float, limit_n: float, v_min: float) -> VelocityOutcome:
    """A contact a failed trial was approaching: lower its velocity (by the excess if its impact
    was over the limit, else by half), so the same failure cannot repeat unchanged."""
    factor = target_n / peak_n if peak_n > limit_n else 1.0 - MAX_STEP_RATIO
    return VelocityOutcome(float(max(v_cmd * max(factor, 1.0 - MAX_STEP_RATIO), v_min)), "lowered (trial failed)")
