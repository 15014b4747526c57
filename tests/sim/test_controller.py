"""Closed-loop tests of the hybrid force-motion impedance controller on the MuJoCo Panda: the
compiled step (``kernels.run_steps``) driven with references step by step (tests/rig.py)."""

import numpy as np
import pytest

import pinocchio as pin

from cc_viz.control import kernels
from cc_viz.control.controller import TRANSITION_IMPEDANCE, Impedance, law_record
from cc_viz.control.forward_model import ForwardModel
from cc_viz.model import robot
from cc_viz.model.dynamics import ArmDynamics
from cc_viz.model.sim import Simulator
from cc_viz.model.truth import Truth
from rig import Rig, mujoco_terms, reference_law
import step_calls

R_DOWN = np.diag([1.0, -1.0, -1.0])  # tool pointing down
Z_FORCE = np.array([False, False, True])


@pytest.fixture(scope="module")
def dyn():
    return ArmDynamics()


def min_jerk(p0, p1, duration, t):
    """Position, unit direction, path speed and acceleration of a rest-to-rest minimum-jerk segment."""
    u = min(max(t / duration, 0.0), 1.0)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    sd = (30 * u**2 - 60 * u**3 + 30 * u**4) / duration
    sdd = (60 * u - 180 * u**2 + 120 * u**3) / duration**2
    d = p1 - p0
    L = np.linalg.norm(d)
    return p0 + d * s, d / L, L * sd, L * sdd


def start(scene, dyn, p, noise=0.0, seed=0, **kw):
    q0, err = dyn.solve_ik(np.asarray(p, float), R_DOWN)
    assert err < 1e-6
    sim = Simulator(scene, q0, ft_noise_n=noise, seed=seed)
    return sim, Rig(sim, q0, **kw)


def rot_err(R_d, R):
    return np.linalg.norm(pin.log3(R_d @ R.T))


def test_free_space_min_jerk_tracking(table_scene, dyn):
    sim, rig = start(table_scene, dyn, [0.4, -0.15, 0.3])
    p0 = Truth(sim).ee_position()
    p1 = p0 + np.array([0.1, 0.25, -0.12])  # 0.29 m
    pos_err, rot_errs, saturated = [], [], 0
    for k in range(2300):
        p, d, v, a = min_jerk(p0, p1, 2.0, k * sim.dt)
        terms, u = rig.step(p, R_DOWN, d, v, a)
        saturated += np.any(np.abs(u) >= robot.TORQUE_LIMITS_NM - 1e-9)
        pos_err.append(np.linalg.norm(p - Truth(sim).ee_position()))
        rot_errs.append(rot_err(R_DOWN, terms["R"]))
    rms_mm = 1e3 * np.sqrt(np.mean(np.square(pos_err)))
    print(f"free space: RMS {rms_mm:.3f} mm, max orientation error {np.degrees(max(rot_errs)):.4f} deg")
    assert rms_mm < 2.0
    assert np.degrees(max(rot_errs)) < 1.0
    assert saturated == 0
    assert np.linalg.norm(Truth(sim).ee_position() - p1) < 1e-3


def test_pressing_on_the_table_at_10_n(table_scene, dyn):
    sim, rig = start(table_scene, dyn, [0.45, 0.0, robot.TIP_RADIUS_M + 0.003], noise=0.3, seed=1)
    p = Truth(sim).ee_position()
    fz = []
    for _ in range(3000):
        rig.step(p, R_DOWN, force_axes=Z_FORCE, force_n=[0, 0, -10.0])
        fz.append(table_scene.external_force_world(sim.data)[2])  # true force, not the noisy reading
    steady = np.array(fz[-1000:])
    print(f"pressing: steady-state force {steady.mean():.3f} N (std {steady.std():.3f})")
    assert abs(steady.mean() - 10.0) < 0.5
    assert np.abs(steady - 10.0).max() < 1.5


def _slide(scene, dyn, use_feed_forward, passes=3):
    sim, rig = start(scene, dyn, [0.45, -0.15, robot.TIP_RADIUS_M - 0.004], noise=0.3, seed=2,
                     fm=ForwardModel() if use_feed_forward else None)
    fd = np.array([0, 0, -10.0])
    p0 = Truth(sim).ee_position()
    for _ in range(500):  # settle into contact
        rig.step(p0, R_DOWN, force_axes=Z_FORCE, force_n=fd, in_contact=True)
    results = []
    for i in range(passes):  # back and forth along y; the model learns throughout
        a, b = (p0, p0 + [0, 0.3, 0]) if i % 2 == 0 else (p0 + [0, 0.3, 0], p0)
        along, force = [], []
        for k in range(2300):
            p, d, v, acc = min_jerk(a, b, 2.0, k * sim.dt)
            rig.step(p, R_DOWN, d, v, acc, force_axes=Z_FORCE, force_n=fd, in_contact=True)
            along.append(p[1] - Truth(sim).ee_position()[1])
            force.append(scene.external_force_world(sim.data)[2] - 10.0)
        results.append((np.sqrt(np.mean(np.square(along))), np.sqrt(np.mean(np.square(force)))))
    return results


def test_sliding_under_force_control_and_learned_feed_forward(table_scene, dyn):
    without = _slide(table_scene, dyn, use_feed_forward=False)
    with_ff = _slide(table_scene, dyn, use_feed_forward=True)
    print("sliding (along-track RMS m, force RMS N) without h_ff:", without, "with h_ff:", with_ff)
    for _, f_rms in without + with_ff:
        assert f_rms < 1.0
    # After the first pass the model has learned the friction: the last pass tracks better.
    assert with_ff[-1][0] < 0.6 * without[-1][0]


def test_blend_has_no_jump_at_start_or_end(table_scene, dyn):
    """Blending default -> transition -> default over T: every torque step is bounded by how much
    the two laws' own outputs change in one millisecond (each recomputed from the step's state by
    the reference law) plus the alpha increment times their difference."""
    sim, rig = start(table_scene, dyn, [0.4, -0.1, 0.3])
    p0 = Truth(sim).ee_position()
    p1 = p0 + np.array([0.05, 0.15, -0.1])
    T = 0.3
    u_prev = u1_prev = u2_prev = None
    worst_ratio = 0.0
    for k in range(1500):
        t = k * sim.dt
        alpha = (0.0 if t < 0.4 else (t - 0.4) / T if t < 0.4 + T else 1.0 if t < 0.9 else
                 max(1.0 - (t - 0.9) / T, 0.0))
        p, d, v, a = min_jerk(p0, p1, 1.5, t)
        _, u = rig.step(p, R_DOWN, d, v, a, alpha=alpha)
        terms = {k: rig.terms[0][k] for k in kernels.TERMS.names}
        u1 = reference_law(rig.law[0], rig.s, terms)[0]
        u2 = reference_law(rig.law[1], rig.s, terms)[0]
        np.testing.assert_allclose(u, (1 - alpha) * u1 + alpha * u2, atol=1e-8)  # Eq. 6
        if u_prev is not None:
            step_u = np.abs(u - u_prev).max()
            bound = max(np.abs(u1 - u1_prev).max(), np.abs(u2 - u2_prev).max()) + (sim.dt / T) * np.abs(u1 - u2).max()
            worst_ratio = max(worst_ratio, step_u / (bound + 1e-12))
        u_prev, u1_prev, u2_prev = u, u1, u2
    print(f"blend: worst torque step / bound = {worst_ratio:.3f}")
    assert worst_ratio <= 1.0 + 1e-6
    assert np.linalg.norm(Truth(sim).ee_position() - p1) < 5e-3


def impact_force(scene, dyn, v, detect_n=2.0, window_s=0.1):
    """Approach the table at v [m/s] with the transition controller; on detection hold position.

    Returns the peak force along the motion direction within window_s of the detection [N]."""
    height = 0.02 + 0.6 * v  # ramp 0.2 s + cruise ~0.6 s before contact
    sim, rig = start(scene, dyn, [0.45, 0.0, robot.TIP_RADIUS_M + height])
    pos = Truth(sim).ee_position()
    detected_at, peak = None, 0.0
    for k in range(3000):
        t = k * sim.dt
        f = sim.true_force()
        if detected_at is None and f[2] > detect_n:
            detected_at, hold = t, Truth(sim).ee_position()
        if detected_at is None:
            speed = v * min(t / 0.2, 1.0)
            pos = pos + np.array([0, 0, -speed * sim.dt])
            rig.step(pos.copy(), R_DOWN, (0.0, 0.0, -1.0), speed, alpha=1.0)
        else:
            peak = max(peak, f[2])
            if t - detected_at > window_s:
                break
            rig.step(hold, R_DOWN, alpha=1.0)
    assert detected_at is not None, f"no contact at {v} m/s"
    return peak


def test_impact_force_grows_linearly_with_approach_speed(table_scene, dyn):
    speeds = np.arange(0.02, 0.161, 0.02)
    forces = np.array([impact_force(table_scene, dyn, v) for v in speeds])
    slope, intercept = np.polyfit(speeds, forces, 1)
    r2 = 1 - np.sum((forces - (slope * speeds + intercept)) ** 2) / np.sum((forces - forces.mean()) ** 2)
    print("impact force [N] at", speeds.round(2), ":", forces.round(2))
    print(f"fit F = {slope:.1f} v + {intercept:.2f}, R^2 = {r2:.4f}")
    assert np.all(np.diff(forces) > 0)
    assert r2 > 0.9
    # The real Panda's line (paper Fig. 5 / Table 1: ~10 N at 0.047 m/s, ~18 N at 0.11 m/s) has a
    # slope of ~127 N per m/s; ours matches the slope, its offset is ~5 N lower (see robot.py).
    assert 0.7 * 127 < slope < 1.3 * 127
    assert abs((slope * 0.11 + intercept) - 18.0) < 0.35 * 18.0


def test_near_singular_pose_gives_finite_torques(table_scene, dyn):
    q = np.array([0.0, 0.0, 0.0, -0.0698, 0.0, 0.0, 0.0])  # arm stretched straight up: singular
    sim = Simulator(table_scene, q)
    rng = np.random.default_rng(3)
    s = np.zeros(1, kernels.STEP)[0]
    L = law_record(Impedance(), robot.Q_READY)
    for _ in range(50):
        qi, qd = q + rng.normal(0, 1e-4, 7), rng.normal(0, 0.5, 7)
        T = mujoco_terms(sim, qi, qd)
        assert T["ok"] and np.all(np.isfinite(T["Lambda"])) and np.abs(T["Lambda"]).max() <= 1.0 / dyn.min_eig + 1e-9
        s["p_ref"], s["R_d"], s["v_d"], s["q"], s["qd"], s["dt"] = T["p"] + [0.1, 0.1, -0.2], R_DOWN, \
            [0.2, 0, 0, 0, 0, 0], qi, qd, 0.001
        u = np.empty(7)
        T_rec = np.zeros(1, kernels.TERMS)[0]
        for k in kernels.TERMS.names:
            T_rec[k] = T[k]
        step_calls.law_torque(s, T_rec, L, 1.0, u, np.empty(6))
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= robot.TORQUE_LIMITS_NM)


def test_the_compiled_law_equals_the_matrix_form_of_the_law(table_scene, dyn):
    """Random states (terms from MuJoCo), references, force axes in world and rotated frames,
    feed-forward, scaled gains: ``kernels.law_torque`` against tests/rig.py's reference_law."""
    rng = np.random.default_rng(7)
    lo, hi = dyn.model.lowerPositionLimit, dyn.model.upperPositionLimit
    sim = Simulator(table_scene, robot.Q_READY)
    s = np.zeros(1, kernels.STEP)[0]
    T_rec = np.zeros(1, kernels.TERMS)[0]
    for i in range(300):
        q, qd = rng.uniform(lo, hi), rng.normal(0, 0.3, 7)
        T = mujoco_terms(sim, q, qd)
        for k in kernels.TERMS.names:
            T_rec[k] = T[k]
        L = law_record(Impedance() if i % 2 else TRANSITION_IMPEDANCE, robot.Q_READY)
        L["integral"] = rng.normal(0, 3, 3)
        s["frame"] = np.linalg.qr(rng.normal(size=(3, 3)))[0] if i % 3 == 2 else np.eye(3)
        s["force_axes"] = (rng.random(3) < 0.4) if i % 5 else np.zeros(3)
        s["p_ref"], s["R_d"] = T["p"] + rng.normal(0, 0.01, 3), R_DOWN
        s["v_d"], s["a_d"], s["force_n"] = rng.normal(0, 0.1, 6), rng.normal(0, 0.5, 6), rng.normal(0, 10, 3)
        s["h_ff"] = rng.normal(0, 2, 6) if i % 4 == 1 else np.zeros(6)
        s["f_meas"], s["q"], s["qd"], s["dt"] = rng.normal(0, 10, 3), q, qd, 0.001
        scale = rng.uniform(1, 2)
        u_ref, integral = reference_law(L, s, T, scale)
        u = np.empty(7)
        k = np.empty(6)
        step_calls.law_torque(s, T_rec, L, scale, u, k)
        np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-9 * max(1.0, np.abs(u_ref).max()))
        assert np.array_equal(k, L["stiffness"] * np.r_[[scale] * 3, [1.0] * 3])   # the stiffness it reports
        np.testing.assert_allclose(L["integral"], integral, rtol=0, atol=1e-12)


def test_clip_bounds_and_zeroes_non_finite():
    u = np.array([100.0, -100.0, np.nan, np.inf, -np.inf, 5.0, -13.0])
    out = np.empty(7)
    step_calls.clip(u, -robot.TORQUE_LIMITS_NM, robot.TORQUE_LIMITS_NM, out)
    np.testing.assert_array_equal(out, [87.0, -87.0, 0.0, 0.0, 0.0, 5.0, -12.0])


def test_a_tilted_tool_far_from_the_ready_pose_tracks_free_space_without_drifting_to_a_joint_limit():
    """The bias forces' null-space part is compensated (u's bias is all of h): changing_42's first
    segment (tool tilted 14 deg, the arm far from the ready pose) is tracked to 0.01 mm. Without
    it the elbow drifted 0.35 rad through the null space onto joint 2's limit (-1.763 rad) within
    0.5 s and the tool lagged 2.3 mm and 13 mrad behind its reference (reactive and framework)."""
    from cc_viz.learning.experiment import Experiment
    from cc_viz.task import changing
    ex = Experiment(changing.generate(42).task, controller="reactive")
    trial = ex.new_trial()
    q2_low = ArmDynamics().model.lowerPositionLimit[1]
    worst_p = worst_r = 0.0
    rv = np.empty(3)
    for _ in range(1250):  # free space: the first contact is met at ~1.45 s
        trial.step()
        s, T = trial.s[0] if trial.s.ndim else trial.s, trial.terms[0]
        step_calls.log3((s["R_d"] @ T["R"].T).copy(), rv)
        worst_p = max(worst_p, float(np.linalg.norm(s["p_ref"] - T["p"])))
        worst_r = max(worst_r, float(np.linalg.norm(rv)))
        assert s["q"][1] > q2_low + 0.05, (float(s["t"]), s["q"][1])
    assert worst_p < 2e-4 and worst_r < 1e-3, (worst_p, worst_r)
