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
    """A trial whose measurements are learned from (aborted / errored trials teach nothing)."""
    return not trial["status"].startswith(("aborted", "error"))


def fused(trial: dict, c: dict) -> bool:
    """RULE: whether contact entry ``c`` of ``trial`` was fused into its belief.

    Today every detected contact of a learned-from trial is. If the summary records a rejected
    detection (an innovation gate: ``fused: false`` or a ``rejected`` reason), it is not.
    """
    if not (learns_from(trial) and c["detected"]):
        return False
    if c.get("fused") is False or c.get("rejected"):
        return False
    return True


def measurement_cov(config_contact: dict, c: dict) -> np.ndarray:
    """RULE: R [m^2] (3, 3) used for the measurement of contact entry ``c``.

    The summary's own record of R wins when present (``measurement_cov_m2`` or
    ``measurement_std_m``, per measurement); else the task's fixed ``measurement_std_m``.
    """
    if c.get("measurement_cov_m2") is not None:
        return np.array(c["measurement_cov_m2"], dtype=float)
    std = c.get("measurement_std_m", config_contact.get("measurement_std_m", 0.002))
    std = np.broadcast_to(np.asarray(std, dtype=float), (3,))
    return np.diag(std**2)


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
    """RULE: the velocity of contact entry ``c``'s (v, F) pair. Today the commanded approach
    velocity; the measured velocity at first touch once the summary records it."""
    for key in ("touch_velocity_mps", "measured_velocity_mps", "impact_velocity_mps"):
        if c.get(key) is not None:
            return float(c[key])
    return float(c["approach_velocity_mps"])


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
    more at the end: the belief after the last trial."""
    contacts = {c["name"]: c for c in summary["config"]["contact"]}
    state = {name: prior(c) for name, c in contacts.items()}
    out = [dict(state)]
    for trial in summary["trials"]:
        for c in trial["contacts"]:
            mean, cov = state[c["name"]]
            if fused(trial, c):
                mean, cov = gaussian_posterior(mean, cov, [c["measured_position_m"]],
                                               [measurement_cov(contacts[c["name"]], c)])
            state[c["name"]] = (mean, cov + process_cov(contacts[c["name"]]))
        out.append(dict(state))
    return out


def velocity_rule(vs, fs, v_current: float, f_target: float, beta: float, v_min: float, v_max: float) -> float:
    """RULE: the next approach velocity [m/s] from the (v, F) pairs so far (the paper's Eq. 4 and
    Table 1), written independently of cc_viz.impact.

    The line F = a v + b (least squares) once the tried velocities span >= 1 cm/s and a > 0: its
    inverse at the target; else Eq. 4 from the current velocity with the last force.
    """
    vs, fs = np.asarray(vs, dtype=float), np.asarray(fs, dtype=float)
    if len(vs) >= 2 and vs.max() - vs.min() >= 0.01:
        a, b = np.polyfit(vs, fs, 1)
        if a > 0:
            return float(np.clip((f_target - b) / a, v_min, v_max))
    if len(fs):
        return float(np.clip(v_current + beta * (f_target - fs[-1]), v_min, v_max))
    return float(np.clip(v_current, v_min, v_max))


def expected_velocities(summary: dict, update_rule_only: bool = False) -> list[dict[str, float]]:
    """Per trial after the first (0-based index i >= 1), contact -> the approach velocity it must
    have used, from the pairs of trials < i (``update_rule_only``: Eq. 4 only, never the fit)."""
    ctrl = summary["config"]["controller"]
    lo, hi = ctrl.get("v_min_mps", 0.005), ctrl.get("v_max_mps", 0.25)
    contacts = {c["name"]: c for c in summary["config"]["contact"]}
    pairs = {name: ([], []) for name in contacts}
    v = {name: float(c["approach_velocity_mps"]) for name, c in contacts.items()}
    out = [dict(v)]
    for trial in summary["trials"]:
        for c in trial["contacts"]:
            name = c["name"]
            if not (learns_from(trial) and c["detected"]):
                continue
            cfg = contacts[name]
            vs, fs = pairs[name]
            vs.append(velocity_of_pair(c))
            fs.append(float(c["impact_force_n"]))
            if update_rule_only:
                v[name] = float(np.clip(c["approach_velocity_mps"] + cfg["beta"] * (cfg["target_force_n"] - fs[-1]),
                                        lo, hi))
            else:
                v[name] = velocity_rule(vs, fs, c["approach_velocity_mps"], cfg["target_force_n"], cfg["beta"], lo, hi)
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
    final = beliefs[-1]
    for name, f in summary["learned"]["filters"].items():
        np.testing.assert_allclose(f["mean"], final[name][0], rtol=0, atol=1e-9, err_msg=f"final {name} mean")
        np.testing.assert_allclose(f["cov"], final[name][1], rtol=1e-7, atol=1e-15, err_msg=f"final {name} cov")
    if velocities:
        for name, model in summary["learned"]["impact"].items():
            pairs = [(velocity_of_pair(c), c["impact_force_n"]) for t in summary["trials"] for c in t["contacts"]
                     if c["name"] == name and learns_from(t) and c["detected"]]
            assert list(zip(model["velocities"], model["forces"])) == pairs, f"{name}: (v, F) pairs"
        for name, v in summary["learned"]["approach_velocity_mps"].items():
            np.testing.assert_allclose(v, vel[-1][name], rtol=1e-7, atol=1e-12, err_msg=f"final {name} velocity")
