"""Independent oracles for closed-loop tests: what a run's summary.json must say, rebuilt from its
own per-trial data by formulas written here, not by calling the code under test.

* :func:`expected_beliefs`: every trial's planning belief per contact as the closed-form Gaussian
  posterior (information form: Sigma^-1 = Sigma0^-1 + sum R_i^-1) of the task's prior and the
  measurements fused before that trial. The filter under test uses the gain form
  (K = P H^T S^-1); the two agree only if the filter is right.
* :func:`expected_velocities`: every trial's approach velocity per contact from the (v, F) pairs
  of the trials before it, by :func:`velocity_rule`.

When the learning rule changes (issue 14), change only the helpers marked ``RULE``: the tests
that use them keep their meaning.
"""

from __future__ import annotations

import numpy as np

# ---------------------------------------------------------------------------- what a summary says


def learns_from(trial: dict) -> bool:
    """A trial whose measurements are learned from (errored trials teach nothing; aborted and
    timed-out ones teach what they can, issue 14)."""
    return not trial["status"].startswith("error")


def fused(trial: dict, c: dict) -> bool:
    """RULE: whether contact entry ``c`` of ``trial`` was fused into its belief: detected (the
    detection passed the gate; rejected ones are listed apart) in a trial learned from."""
    if not (learns_from(trial) and c["detected"]):
        return False
    return c.get("belief_update", "fused") in ("fused", "widened")


TOUCH_DELAY_S, DEFLECTION_M, MAX_STD_M = 0.004, 0.0005, 0.2  # RULE: cc_viz.learning.learning's documented constants
ENCODER_LEVER_M = 7 ** 0.5 * 1.0  # RULE: 7 joints, each moving the tip by at most 1 m per rad


def measurement_std(config_contact: dict, c: dict, encoder_rad: float = 0.0) -> float:
    """RULE: the std [m] of contact entry ``c``'s measurement, rebuilt from its touch speed: the
    task's calibration term, the travel during the touch delay, the tip's deflection and the
    encoder noise through the arm, in quadrature."""
    floor = float(config_contact.get("measurement_std_m", 0.002))
    v = c.get("touch_velocity_mps")
    v = abs(v) if v is not None and np.isfinite(v) else 0.0
    return float(np.sqrt(floor**2 + (v * TOUCH_DELAY_S) ** 2 + DEFLECTION_M**2 + (encoder_rad * ENCODER_LEVER_M) ** 2))


def measurement_cov(config_contact: dict, c: dict) -> np.ndarray:
    """RULE: R [m^2] (3, 3) of contact entry ``c``: the summary's own record of the std used
    (``measurement_std_m``) when present, else the task's fixed ``measurement_std_m``."""
    std = c.get("measurement_std_m")
    if std is None:
        std = config_contact.get("measurement_std_m", 0.002)
    return np.eye(3) * float(std) ** 2


def process_cov(config_contact: dict) -> np.ndarray:
    """Q [m^2] (3, 3) of the task's process noise (applied between trials)."""
    return np.eye(3) * float(config_contact.get("process_std_m", 0.0)) ** 2


def prior(config_contact: dict) -> tuple[np.ndarray, np.ndarray]:
    """The task's initial guess: mean (3,) [m] and covariance (3, 3) [m^2]."""
    mean = np.array(config_contact["guess_m"], dtype=float)
    if config_contact.get("cov_m2") is not None:
        return mean, np.array(config_contact["cov_m2"], dtype=float)
    return mean, np.diag(np.array(config_contact["std_m"], dtype=float) ** 2)


def velocity_of_pair(c: dict) -> float:
    """RULE: the velocity of contact entry ``c``'s (v, F) pair: the speed measured along the
    approach at first touch (the command only when no touch speed was measured)."""
    v = c.get("touch_velocity_mps")
    if v is not None and np.isfinite(v) and v > 1e-4:
        return float(v)
    return float(c["approach_velocity_mps"])


def gives_pair(c: dict) -> bool:
    """RULE: whether detected contact entry ``c`` adds a (v, F) pair: not if the tool was (nearly)
    at rest when it touched (no impact), nor if the touch reflex met it (met before slowing: no
    approach's impact)."""
    return velocity_of_pair(c) >= MIN_IMPACT_SPEED_RATIO * c["approach_velocity_mps"] and not c["reflex"]


# ---------------------------------------------------------------------------- the oracles


def gaussian_posterior(mean0, cov0, ys, Rs) -> tuple[np.ndarray, np.ndarray]:
    """Product of the prior N(mean0, cov0) and the likelihoods N(y_i, R_i), closed form."""
    info = np.linalg.inv(cov0)
    vec = info @ mean0
    for y, R in zip(ys, Rs):
        Ri = np.linalg.inv(R)
        info = info + Ri
        vec = vec + Ri @ np.asarray(y, dtype=float)
    cov = np.linalg.inv(info)
    return cov @ vec, cov


def expected_beliefs(summary: dict) -> list[dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Per trial (0-based), contact name -> (mean, cov) it must have planned with; plus one entry
    more at the end: the belief after the last trial.

    RULE (issue 14): a detection farther than lambda from the belief (in S = Sigma + R) first
    widens it by the innovation's outer product, then is fused; a contact a failed trial missed
    widens its std (x2, at most MAX_STD_M); Q is added between trials.
    """
    contacts = {c["name"]: c for c in summary["config"]["contact"]}
    lam = _lambda(summary["config"]["controller"].get("confidence", 0.95))
    state = {name: prior(c) for name, c in contacts.items()}
    out = [dict(state)]
    learning = summary.get("controller", "framework") == "framework"
    for trial in summary["trials"]:
        for c in trial["contacts"]:
            mean, cov = state[c["name"]]
            if not (learning and learns_from(trial)):
                continue
            if fused(trial, c):
                y = np.asarray(c["measured_position_m"], dtype=float)
                R = measurement_cov(contacts[c["name"]], c)
                v = y - mean
                widen = float(v @ np.linalg.solve(cov + R, v)) > lam
                if c.get("belief_update") is not None:
                    assert c["belief_update"] == ("widened" if widen else "fused"), (trial["index"], c["name"])
                if widen:
                    cov = cov + np.outer(v, v)
                mean, cov = gaussian_posterior(mean, cov, [y], [R])
            elif c.get("belief_update") == "missed":
                factor = np.minimum(2.0, MAX_STD_M / np.sqrt(np.diag(cov)))
                cov = cov * np.outer(factor, factor)
            state[c["name"]] = (mean, cov + process_cov(contacts[c["name"]]))
        out.append(dict(state))
    return out


def _lambda(confidence: float) -> float:
    from scipy import stats
    return float(stats.chi2.ppf(confidence, 3))


# RULE: cc_viz.learning.learning / cc_viz.learning.impact's documented constants (issue 14's safe learning).
MAX_STEP_RATIO, SAME_SPEED_TOL, SAFETY_FACTOR = 0.5, 0.35, 1.25
TRUST_MIN_POINTS, TRUST_SPAN_MPS, TRUST_SLOPE, TRUST_RMS_N = 3, 0.01, (20.0, 2000.0), 1.0
TRUST_SLOPE_SE, TRUST_NOISE_N, TRUST_WINDOW, MIN_IMPACT_SPEED_RATIO = 0.25, 0.3, 8, 0.3


def impact_limit(cfg: dict) -> float:
    """A contact's maximum impact force [N]: the task's, else twice the target (>= target + 5 N, <= 50 N)."""
    if cfg.get("max_impact_force_n") is not None:
        return float(cfg["max_impact_force_n"])
    f = float(cfg["target_force_n"])
    return min(50.0, max(2.0 * f, f + 5.0))


def trusted_line(vs, fs):
    """(slope, intercept) of the least-squares line through the most recent pairs (the longest run
    of them, TRUST_WINDOW down to TRUST_MIN_POINTS) whose line can be trusted, else None."""
    vs, fs = np.asarray(vs, float)[-TRUST_WINDOW:], np.asarray(fs, float)[-TRUST_WINDOW:]
    for k in range(len(vs), TRUST_MIN_POINTS - 1, -1):
        line = _trusted_line_of(vs[-k:], fs[-k:])
        if line is not None:
            return line
    return None


def _trusted_line_of(vs, fs):
    """(slope, intercept) of the least-squares line through all these pairs when it can be trusted."""
    if len(vs) < TRUST_MIN_POINTS or vs.max() - vs.min() < TRUST_SPAN_MPS:
        return None
    a, b = np.polyfit(vs, fs, 1)
    resid = fs - (a * vs + b)
    rms = float(np.sqrt(np.mean(resid**2)))
    if not TRUST_SLOPE[0] <= a <= TRUST_SLOPE[1] or rms > max(TRUST_RMS_N, 0.15 * float(np.mean(np.abs(fs)))):
        return None
    # the slope's standard error (residual variance at least the noise floor's) within 25 % of it
    s2 = max(float(resid @ resid) / max(len(vs) - 2, 1), TRUST_NOISE_N**2)
    if np.sqrt(s2 / float(np.sum((vs - vs.mean()) ** 2))) > TRUST_SLOPE_SE * a:
        return None
    return a, b


def impact_cap(vs, fs, limit: float, v_min: float) -> float:
    """The highest velocity [m/s] whose predicted impact is within the limit (closed form)."""
    line = trusted_line(vs, fs)
    if line is not None:
        a, b = line
        return max((limit - b) / a, v_min)
    ratio = max(max(f / v for v, f in zip(vs, fs)), 0.0)
    return max(limit / (SAFETY_FACTOR * ratio), v_min) if ratio > 0 else np.inf


def velocity_rule(vs, fs, v_cmd: float, touch: float | None, impact: float, target: float, limit: float, beta: float,
                  v_min: float, v_max: float, update_only: bool = False) -> float:
    """RULE: the next approach velocity [m/s] after a detected contact, from the (v, F) pairs so far
    (this trial's included), written independently of cc_viz.learning.learning: with a trusted line, a
    Newton step with its slope (met at the approach speed) or its inverse (met off it); else Eq. 4 if the contact was met at the approach velocity, else unchanged; lowered if the
    impact, met at the approach speed, was over the limit; a line's step up beyond every velocity tried
    taken at 3/4; a step of at most 50 %; the safe range; capped where the predicted
    impact would exceed the limit."""
    at_speed = touch is not None and np.isfinite(touch) and abs(touch - v_cmd) <= SAME_SPEED_TOL * v_cmd
    line = None if update_only else trusted_line(vs, fs)
    if line is not None and at_speed:   # a Newton step with the fitted slope from this trial's point,
        f_est = 0.5 * (impact + line[0] * touch + line[1])   # its force averaged with the line's (at the touch speed)
        v = v_cmd + (target - f_est) / line[0]
    elif line is not None:
        v = (target - line[1]) / line[0]
    elif at_speed or update_only:
        v = v_cmd + beta * (target - impact)
    else:
        v = v_cmd
    if line is not None and v > v_cmd and v > max(vs):  # a step up beyond every velocity tried: 3/4 of it
        v = v_cmd + 0.75 * (v - v_cmd)
    if impact > limit and at_speed:  # an impact met faster, off the approach speed, says where, not how fast
        v = min(v, v_cmd * max(target / impact, 1.0 - MAX_STEP_RATIO))
    v = float(np.clip(v, v_cmd * (1.0 - MAX_STEP_RATIO), v_cmd * (1.0 + MAX_STEP_RATIO)))
    v = float(np.clip(v, v_min, v_max))
    return min(v, impact_cap(vs, fs, limit, v_min))


def expected_velocities(summary: dict, update_rule_only: bool = False) -> list[dict[str, float]]:
    """Per trial (0-based index i), contact -> the approach velocity it must have used, from the
    pairs of trials < i; one entry more at the end (the next trial's)."""
    ctrl = summary["config"]["controller"]
    lo, hi = ctrl.get("v_min_mps", 0.005), ctrl.get("v_max_mps", 0.25)
    contacts = {c["name"]: c for c in summary["config"]["contact"]}
    pairs = {name: ([], []) for name in contacts}
    v = {name: float(c["approach_velocity_mps"]) for name, c in contacts.items()}
    out = [dict(v)]
    learning = summary.get("controller", "framework") == "framework"
    for trial in summary["trials"]:
        failed, reached = trial["status"] != "ok", True
        for c in trial["contacts"]:
            name, cfg = c["name"], contacts[c["name"]]
            if not (learning and learns_from(trial)):
                continue
            if c["detected"]:
                vs, fs = pairs[name]
                if not gives_pair(c):
                    continue   # no pair, v kept
                vs.append(velocity_of_pair(c))
                fs.append(float(c["impact_force_n"]))
                v[name] = velocity_rule(vs, fs, c["approach_velocity_mps"], c.get("touch_velocity_mps"),
                                        fs[-1], cfg["target_force_n"], impact_limit(cfg), cfg["beta"], lo, hi,
                                        update_rule_only)
            elif failed and reached:
                reached = False
                peak = c.get("peak_force_n") or 0.0
                limit = impact_limit(cfg)
                factor = cfg["target_force_n"] / peak if peak > limit else 1.0 - MAX_STEP_RATIO
                v[name] = max(c["approach_velocity_mps"] * max(factor, 1.0 - MAX_STEP_RATIO), lo)
        out.append(dict(v))
    return out


def assert_learning_matches_oracles(summary: dict, rtol: float = 1e-9, velocities: bool = True,
                                    update_rule_only: bool = False) -> None:
    """Every trial's planning belief (mean, std) and approach velocity equal the oracles'."""
    beliefs = expected_beliefs(summary)
    vel = expected_velocities(summary, update_rule_only)
    for i, trial in enumerate(summary["trials"]):
        for c in trial["contacts"]:
            mean, cov = beliefs[i][c["name"]]
            where = f"trial {trial['index']} contact {c['name']}"
            np.testing.assert_allclose(c["belief_mean_m"], mean, rtol=0, atol=1e-9, err_msg=where + " mean")
            np.testing.assert_allclose(c["belief_std_m"], np.sqrt(np.diag(cov)), rtol=rtol, atol=1e-12,
                                       err_msg=where + " std")
            if velocities:
                np.testing.assert_allclose(c["approach_velocity_mps"], vel[i][c["name"]], rtol=1e-7, atol=1e-12,
                                           err_msg=where + " approach velocity")
            if c.get("measurement_std_m") is not None:   # the R it used, rebuilt from its touch speed
                cfg = next(x for x in summary["config"]["contact"] if x["name"] == c["name"])
                enc = float(summary["config"].get("noise", {}).get("encoder_rad", 2e-5))
                assert c["measurement_std_m"] == __import__('pytest').approx(measurement_std(cfg, c, enc), rel=1e-12), where
    final = beliefs[-1]
    for name, f in summary["learned"]["filters"].items():
        np.testing.assert_allclose(f["mean"], final[name][0], rtol=0, atol=1e-9, err_msg=f"final {name} mean")
        np.testing.assert_allclose(f["cov"], final[name][1], rtol=1e-7, atol=1e-15, err_msg=f"final {name} cov")
    if velocities:
        for name, model in summary["learned"]["impact"].items():
            pairs = [(velocity_of_pair(c), c["impact_force_n"]) for t in summary["trials"] for c in t["contacts"]
                     if c["name"] == name and learns_from(t) and c["detected"] and gives_pair(c)]
            pairs = [(float(a), float(b)) for a, b in pairs]
            assert list(zip(model["velocities"], model["forces"])) == pairs, f"{name}: (v, F) pairs"
        for name, v in summary["learned"]["approach_velocity_mps"].items():
            np.testing.assert_allclose(v, vel[-1][name], rtol=1e-7, atol=1e-12, err_msg=f"final {name} velocity")
