"""Closed-loop tests of the hybrid force-motion impedance controller on the MuJoCo Panda."""

import numpy as np
import pytest

from cc_viz import robot
from cc_viz.controller import (TRANSITION_IMPEDANCE, Impedance, Reference, TaskSpaceController, blend,
                               blend_alpha, clip_torque, pose_error)
from cc_viz.dynamics import ArmDynamics
from cc_viz.forward_model import ForwardModel
from cc_viz.sim import Simulator

R_DOWN = np.diag([1.0, -1.0, -1.0])  # tool pointing down
Z_FORCE = np.array([False, False, True])


@pytest.fixture(scope="module")
def dyn():
    return ArmDynamics()


def min_jerk(p0, p1, duration, t):
    """Position, velocity, acceleration of a rest-to-rest minimum-jerk segment at time t."""
    u = min(max(t / duration, 0.0), 1.0)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    sd = (30 * u**2 - 60 * u**3 + 30 * u**4) / duration
    sdd = (60 * u - 180 * u**2 + 120 * u**3) / duration**2
    d = p1 - p0
    return p0 + d * s, np.r_[d * sd, 0, 0, 0], np.r_[d * sdd, 0, 0, 0]


def start(scene, dyn, p, noise=0.0, seed=0):
    q0, err = dyn.solve_ik(np.asarray(p, float), R_DOWN)
    assert err < 1e-6
    return Simulator(scene, q0, ft_noise_n=noise, seed=seed), q0


def step(sim, dyn, ctl, ref, **kw):
    q, qd = sim.joint_state()
    terms = dyn.update(q, qd)
    u = ctl.compute(terms, q, qd, ref, sim.measured_force(), sim.dt, **kw)
    sim.step(u)
    return terms, u


def test_free_space_min_jerk_tracking(table_scene, dyn):
    sim, q0 = start(table_scene, dyn, [0.4, -0.15, 0.3])
    ctl = TaskSpaceController(posture=q0)
    p0 = sim.ee_position()
    p1 = p0 + np.array([0.1, 0.25, -0.12])  # 0.29 m
    pos_err, rot_err, saturated = [], [], 0
    for k in range(2300):
        p, v, a = min_jerk(p0, p1, 2.0, k * sim.dt)
        terms, u = step(sim, dyn, ctl, Reference(position=p, rotation=R_DOWN, velocity=v, acceleration=a))
        saturated += np.any(np.abs(u) >= robot.TORQUE_LIMITS_NM - 1e-9)
        pos_err.append(np.linalg.norm(p - sim.ee_position()))
        rot_err.append(np.linalg.norm(pose_error(p, R_DOWN, terms.p, terms.R)[3:]))
    rms_mm = 1e3 * np.sqrt(np.mean(np.square(pos_err)))
    print(f"free space: RMS {rms_mm:.3f} mm, max orientation error {np.degrees(max(rot_err)):.4f} deg")
    assert rms_mm < 2.0
    assert np.degrees(max(rot_err)) < 1.0
    assert saturated == 0
    assert np.linalg.norm(sim.ee_position() - p1) < 1e-3


def test_pressing_on_the_table_at_10_n(table_scene, dyn):
    sim, q0 = start(table_scene, dyn, [0.45, 0.0, robot.TIP_RADIUS_M + 0.003], noise=0.3, seed=1)
    ctl = TaskSpaceController(posture=q0)
    ref = Reference(position=sim.ee_position(), rotation=R_DOWN, force_axes=Z_FORCE, force_n=np.array([0, 0, -10.0]))
    fz = []
    for _ in range(3000):
        step(sim, dyn, ctl, ref)
        fz.append(table_scene.external_force_world(sim.data)[2])  # true force, not the noisy reading
    steady = np.array(fz[-1000:])
    print(f"pressing: steady-state force {steady.mean():.3f} N (std {steady.std():.3f})")
    assert abs(steady.mean() - 10.0) < 0.5
    assert np.abs(steady - 10.0).max() < 1.5


def _slide(scene, dyn, use_feed_forward, passes=3):
    sim, q0 = start(scene, dyn, [0.45, -0.15, robot.TIP_RADIUS_M - 0.004], noise=0.3, seed=2)
    ctl, fm = TaskSpaceController(posture=q0), ForwardModel()
    fd = np.array([0, 0, -10.0])
    p0 = sim.ee_position()
    for _ in range(500):  # settle into contact
        step(sim, dyn, ctl, Reference(position=p0, rotation=R_DOWN, force_axes=Z_FORCE, force_n=fd))
    results = []
    for i in range(passes):  # back and forth along y; the model learns throughout
        a, b = (p0, p0 + [0, 0.3, 0]) if i % 2 == 0 else (p0 + [0, 0.3, 0], p0)
        along, force = [], []
        for k in range(2300):
            p, v, acc = min_jerk(a, b, 2.0, k * sim.dt)
            q, qd = sim.joint_state()
            terms = dyn.update(q, qd)
            f = sim.measured_force()
            f_hat = fm.step("table", terms.xd[:3], abs(f[2]), f, sim.dt)
            h_ff = fm.feed_forward(f_hat, ~Z_FORCE) if use_feed_forward else None
            ref = Reference(position=p, rotation=R_DOWN, velocity=v, acceleration=acc, force_axes=Z_FORCE, force_n=fd)
            sim.step(ctl.compute(terms, q, qd, ref, f, sim.dt, h_ff=h_ff))
            along.append(p[1] - sim.ee_position()[1])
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
    the two controllers' outputs themselves change in one millisecond."""
    sim, q0 = start(table_scene, dyn, [0.4, -0.1, 0.3])
    c1 = TaskSpaceController(posture=q0)
    c2 = TaskSpaceController(impedance=TRANSITION_IMPEDANCE, posture=q0)
    p0 = sim.ee_position()
    p1 = p0 + np.array([0.05, 0.15, -0.1])
    T = 0.3
    u_prev = u1_prev = u2_prev = None
    worst_ratio = 0.0
    for k in range(1500):
        t = k * sim.dt
        p, v, a = min_jerk(p0, p1, 1.5, t)
        ref = Reference(position=p, rotation=R_DOWN, velocity=v, acceleration=a)
        q, qd = sim.joint_state()
        terms = dyn.update(q, qd)
        f = sim.measured_force()
        u1 = c1.compute(terms, q, qd, ref, f, sim.dt)
        u2 = c2.compute(terms, q, qd, ref, f, sim.dt)
        if t < 0.4:
            alpha = 0.0
        elif t < 0.4 + T:
            alpha = blend_alpha(t - 0.4, T, towards_transition=True)
        elif t < 0.9:
            alpha = 1.0
        else:
            alpha = blend_alpha(t - 0.9, T, towards_transition=False)
        u = blend(u1, u2, alpha)
        if u_prev is not None:
            step_u = np.abs(u - u_prev).max()
            # bound: change of each output plus the alpha increment times their difference
            bound = max(np.abs(u1 - u1_prev).max(), np.abs(u2 - u2_prev).max()) + (sim.dt / T) * np.abs(u1 - u2).max()
            worst_ratio = max(worst_ratio, step_u / (bound + 1e-12))
        u_prev, u1_prev, u2_prev = u, u1, u2
        sim.step(u)
    print(f"blend: worst torque step / bound = {worst_ratio:.3f}")
    assert worst_ratio <= 1.0 + 1e-9
    assert np.linalg.norm(sim.ee_position() - p1) < 5e-3


def test_blend_endpoints():
    u1, u2 = np.arange(7.0), -np.arange(7.0)
    np.testing.assert_array_equal(blend(u1, u2, 0.0), u1)
    np.testing.assert_array_equal(blend(u1, u2, 1.0), u2)
    np.testing.assert_allclose(blend(u1, u2, 0.25), 0.75 * u1 + 0.25 * u2)
    assert blend_alpha(0.0, 0.5, True) == 0.0 and blend_alpha(0.5, 0.5, True) == 1.0
    assert blend_alpha(0.0, 0.5, False) == 1.0 and blend_alpha(0.5, 0.5, False) == 0.0


def impact_force(scene, dyn, v, detect_n=2.0, window_s=0.1):
    """Approach the table at v [m/s] with the transition controller; on detection hold position.

    Returns the peak force along the motion direction within window_s of the detection [N]."""
    height = 0.02 + 0.6 * v  # ramp 0.2 s + cruise ~0.6 s before contact
    sim, q0 = start(scene, dyn, [0.45, 0.0, robot.TIP_RADIUS_M + height])
    ctl = TaskSpaceController(impedance=TRANSITION_IMPEDANCE, posture=q0)
    pos = sim.ee_position()
    detected_at, peak = None, 0.0
    for k in range(3000):
        t = k * sim.dt
        f = sim.measured_force()
        if detected_at is None and f[2] > detect_n:
            detected_at, hold = t, sim.ee_position()
        if detected_at is None:
            speed = v * min(t / 0.2, 1.0)
            pos = pos + np.array([0, 0, -speed * sim.dt])
            ref = Reference(position=pos.copy(), rotation=R_DOWN, velocity=np.r_[0, 0, -speed, 0, 0, 0])
        else:
            ref = Reference(position=hold, rotation=R_DOWN)
            peak = max(peak, f[2])
            if t - detected_at > window_s:
                break
        step(sim, dyn, ctl, ref)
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
    ctl = TaskSpaceController()
    rng = np.random.default_rng(3)
    for _ in range(50):
        qi = q + rng.normal(0, 1e-4, 7)
        qd = rng.normal(0, 0.5, 7)
        terms = dyn.update(qi, qd)
        assert np.all(np.isfinite(terms.Lambda)) and np.abs(terms.Lambda).max() <= 1.0 / dyn.min_eig + 1e-9
        ref = Reference(position=terms.p + [0.1, 0.1, -0.2], rotation=R_DOWN, velocity=np.r_[0.2, 0, 0, 0, 0, 0])
        u = ctl.compute(terms, qi, qd, ref, np.zeros(3), 0.001)
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= robot.TORQUE_LIMITS_NM)


def _matrix_form_law(ctl, integral, terms, q, qd, ref, f_ext, dt, imp, h_ff):
    """The law of Eqs. 2-3 written with the full 6x6 projection, as the module docstring states it."""
    k = np.asarray(imp.stiffness)
    kd = 2.0 * imp.damping_ratio * np.sqrt(k * np.clip(np.diag(terms.Lambda), 1e-6, None))
    S = ref.frame @ np.diag(ref.force_axes.astype(float)) @ ref.frame.T
    P = np.eye(6)
    P[:3, :3] -= S
    dx = pose_error(ref.position, ref.rotation, terms.p, terms.R)
    h = terms.Lambda @ (P @ ref.acceleration) + terms.Gamma @ (P @ ref.velocity) + terms.eta
    h += P @ (k * dx + kd * (ref.velocity - terms.xd))
    if ref.force_axes.any():
        g = ctl.force_gains
        err = S @ (ref.force_n + f_ext)
        integral = S @ np.clip(integral + g.ki * err * dt, -g.integral_limit_n, g.integral_limit_n)
        h[:3] += S @ ref.force_n + g.kp * err + integral - g.damping_ns_per_m * (S @ terms.xd[:3])
    else:
        integral = np.zeros(3)
    if h_ff is not None:
        h += P @ h_ff
    tau0 = ctl.posture_stiffness * (ctl.posture - q) - ctl.posture_damping * qd
    u = terms.J.T @ h + tau0 - terms.J.T @ (terms.Jbar.T @ tau0)
    return np.clip(u, -robot.TORQUE_LIMITS_NM, robot.TORQUE_LIMITS_NM), integral


def test_compute_equals_the_matrix_form_of_the_law(dyn):
    """Random states, references, force axes in world and rotated frames, feed-forward, gains."""
    rng = np.random.default_rng(7)
    lo, hi = dyn.model.lowerPositionLimit, dyn.model.upperPositionLimit
    ctl = TaskSpaceController(posture=robot.Q_READY)
    integral = np.zeros(3)
    for i in range(300):
        q, qd = rng.uniform(lo, hi), rng.normal(0, 0.3, 7)
        terms = dyn.update(q, qd)
        frame = np.linalg.qr(rng.normal(size=(3, 3)))[0] if i % 3 == 2 else None
        axes = rng.random(3) < 0.4 if i % 5 else np.zeros(3, dtype=bool)
        kw = {} if frame is None else {"frame": frame}
        ref = Reference(position=terms.p + rng.normal(0, 0.01, 3), rotation=R_DOWN, velocity=rng.normal(0, 0.1, 6),
                        acceleration=rng.normal(0, 0.5, 6), force_axes=axes, force_n=rng.normal(0, 10, 3), **kw)
        imp = Impedance().scaled(rng.uniform(1, 2)) if i % 2 else TRANSITION_IMPEDANCE
        h_ff = rng.normal(0, 2, 6) if i % 4 == 1 else None
        f_ext = rng.normal(0, 10, 3)
        u_ref, integral = _matrix_form_law(ctl, integral, terms, q, qd, ref, f_ext, 0.001, imp, h_ff)
        u = ctl.compute(terms, q, qd, ref, f_ext, 0.001, impedance=imp, h_ff=h_ff)
        np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-9 * max(1.0, np.abs(u_ref).max()))
        np.testing.assert_allclose(ctl.force_integral, integral, rtol=0, atol=1e-12)


def test_clip_torque_bounds_and_zeroes_non_finite():
    u = np.array([100.0, -100.0, np.nan, np.inf, -np.inf, 5.0, -13.0])
    np.testing.assert_array_equal(clip_torque(u), [87.0, -87.0, 0.0, 0.0, 0.0, 5.0, -12.0])
    np.testing.assert_array_equal(clip_torque(np.full(7, 1e200)), robot.TORQUE_LIMITS_NM)
