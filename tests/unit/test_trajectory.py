"""Minimum-jerk target trajectory P."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cc_viz.model.rotations import slerp
from cc_viz.planning.retiming import Approach, Release, retime
from cc_viz.planning.trajectory import Waypoint, build_trajectory

DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # tool pointing down (180 deg about x), wxyz


def axis_angle_quat(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def qmul(a, b):
    wa, va, wb, vb = a[..., 0], a[..., 1:], b[..., 0], b[..., 1:]
    w = wa * wb - np.sum(va * vb, axis=-1)
    v = wa[..., None] * vb + wb[..., None] * va + np.cross(va, vb)
    return np.concatenate([w[..., None], v], axis=-1)


def conj(q):
    return q * np.array([1.0, -1, -1, -1])


def three_contacts():
    """Down onto the table, slide along y to a wall, slide along x to an obstacle (paper H3)."""
    start = np.array([0.45, 0.0, 0.40])
    turn = qmul(axis_angle_quat([0, 0, 1], np.pi / 3), DOWN)
    wps = [
        Waypoint([0.45, 0.0, 0.10], DOWN, 3.0),
        Waypoint([0.45, 0.25, 0.10], DOWN, 2.5, force_axes=(False, False, True), target_force_n=(0, 0, -5.0)),
        Waypoint([0.65, 0.25, 0.10], turn, 2.0, force_axes=(False, True, True), target_force_n=(0, 4.0, -5.0)),
    ]
    return start, wps, build_trajectory(start, DOWN, wps)


def test_endpoints_exact_and_at_rest():
    start, wps, tr = three_contacts()
    assert tr.n_segments == 3 and tr.duration == 7.5
    np.testing.assert_array_equal(tr.boundary_times, [0.0, 3.0, 5.5, 7.5])
    np.testing.assert_array_equal(tr.boundary_indices, [0, 3000, 5500, 7500])
    assert len(tr.t) == 7501
    np.testing.assert_allclose(np.diff(tr.t), 1e-3, atol=1e-12)
    knots = [start] + [w.position for w in wps]
    for i, p in zip(tr.boundary_indices, knots):
        np.testing.assert_array_equal(tr.position[i], p)
        np.testing.assert_array_equal(tr.velocity[i], 0.0)
        np.testing.assert_array_equal(tr.acceleration[i], 0.0)
        np.testing.assert_array_equal(tr.angular_velocity[i], 0.0)
        assert tr.speed[i] == 0.0
    for i, w in zip(tr.boundary_indices[1:], wps):
        assert abs(tr.quat_wxyz[i] @ w.quat_wxyz) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_array_equal(tr.quat_wxyz[tr.boundary_indices], tr.knot_quats_wxyz)
    np.testing.assert_array_equal(tr.quat_wxyz[0], DOWN)
    np.testing.assert_allclose(tr.boundary_s, [0.0, 0.3, 0.55, 0.75], atol=1e-15)
    assert tr.length == pytest.approx(0.75, abs=1e-15)


def test_velocity_and_acceleration_are_derivatives():
    _, _, tr = three_contacts()
    dt = 1e-3
    fd_v = (tr.position[2:] - tr.position[:-2]) / (2 * dt)
    fd_a = (tr.velocity[2:] - tr.velocity[:-2]) / (2 * dt)
    interior = np.ones(len(tr.t) - 2, bool)
    interior[tr.boundary_indices[1:-1] - 1] = False  # jerk jumps at boundaries
    # central-difference error <= dt^2/6 max|jerk| (jerk <= 60 L/D^3) and dt^2/6 max|snap| (<= 360 L/D^4)
    L, D = np.diff(tr.boundary_s), np.diff(tr.boundary_times)
    jerk, snap = (60 * L / D**3).max(), (360 * L / D**4).max()
    np.testing.assert_allclose(tr.velocity[1:-1][interior], fd_v[interior], rtol=0, atol=dt**2 / 6 * jerk * 1.01)
    np.testing.assert_allclose(tr.acceleration[1:-1][interior], fd_a[interior], rtol=0, atol=dt**2 / 6 * snap)
    assert np.abs(tr.velocity[1:-1][interior] - fd_v[interior]).max() > 0.5 * dt**2 / 6 * jerk  # bound is tight
    # arc length: ds/dt = speed = |velocity|, s = travelled distance
    np.testing.assert_allclose(tr.speed, np.linalg.norm(tr.velocity, axis=1), atol=1e-15)
    np.testing.assert_allclose(np.diff(tr.s), np.linalg.norm(np.diff(tr.position, axis=0), axis=1), atol=1e-15)


@settings(max_examples=30, deadline=None, database=None, derandomize=True)
@given(st.floats(0.01, 1.0), st.floats(0.2, 5.0), st.integers(0, 2**32 - 1))
def test_peak_speed_is_1_875_L_over_D(length, duration, seed):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    p0 = rng.uniform(-0.5, 0.5, 3)
    tr = build_trajectory(p0, DOWN, [Waypoint(p0 + length * d, DOWN, duration)], dt=1e-3)
    mid = len(tr.t) // 2 if len(tr.t) % 2 else None
    peak = 1.875 * length / duration
    assert tr.speed.max() <= peak * (1 + 1e-12)
    assert tr.sample(duration / 2).speed == pytest.approx(peak, rel=1e-12)
    if mid is not None:
        assert tr.speed[mid] == pytest.approx(peak, rel=1e-12)
    np.testing.assert_array_equal(tr.position[-1], p0 + length * d)
    # peak acceleration of a min-jerk segment: 10 / sqrt(3) L / D^2 at u = 1/2 -+ sqrt(3)/6
    amax = np.linalg.norm(tr.sample(duration * (0.5 - np.sqrt(3) / 6)).acceleration)
    assert amax == pytest.approx(10 / np.sqrt(3) * length / duration**2, rel=1e-12)


def test_orientation_continuity_and_angular_velocity():
    _, _, tr = three_contacts()
    q = tr.quat_wxyz
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-14)
    dots = np.sum(q[1:] * q[:-1], axis=1)
    assert dots.min() > np.cos(0.5 * 1e-3 * 2.0)  # < 2 rad/s, no sign flips
    # the last segment turns 60 deg about world z: peak rate 1.875 * (pi/3) / 2 s
    wz = tr.angular_velocity[tr.segment == 2]
    np.testing.assert_allclose(wz[:, :2], 0.0, atol=1e-14)
    assert np.abs(wz[:, 2]).max() == pytest.approx(1.875 * (np.pi / 3) / 2.0, rel=1e-6)
    # omega_world = 2 * vec(qdot * conj(q)) by central differences
    dt = 1e-3
    qdot = (q[2:] - q[:-2]) / (2 * dt)
    omega_fd = 2 * qmul(qdot, conj(q[1:-1]))[:, 1:]
    # central-difference error dt^2/6 * 60 theta / D^3 = 1.3e-6 rad/s
    np.testing.assert_allclose(tr.angular_velocity[1:-1], omega_fd, rtol=0, atol=1.5e-6)
    # orientation uses the same progress as position: halfway along the segment in s, halfway in angle
    k = np.argmin(np.abs(tr.s - 0.65))
    np.testing.assert_allclose(tr.quat_wxyz[k], slerp(DOWN, tr.knot_quats_wxyz[3], 0.5), atol=1e-12)


def test_hemisphere_alignment_of_knots():
    start = [0.0, 0.0, 0.5]
    q = axis_angle_quat([0, 0, 1], 0.2)
    tr = build_trajectory(start, [1, 0, 0, 0], [Waypoint([0, 0, 0.4], -q, 1.0)])  # -q: same rotation
    assert tr.knot_quats_wxyz[1] @ np.array([1, 0, 0, 0]) > 0
    assert np.abs(tr.angular_velocity[:, 2]).max() == pytest.approx(1.875 * 0.2, rel=1e-6)


def test_force_targets_per_segment():
    _, wps, tr = three_contacts()
    for k, w in enumerate(wps):
        m = tr.segment == k
        np.testing.assert_array_equal(tr.force_axes[m], np.broadcast_to(w.force_axes, (m.sum(), 3)))
        np.testing.assert_array_equal(tr.target_force_n[m], np.broadcast_to(w.target_force_n, (m.sum(), 3)))
    # a boundary sample belongs to the segment it starts; the final sample to the last segment
    assert list(tr.segment[tr.boundary_indices]) == [0, 1, 2, 2]
    assert tr.force_axes.dtype == bool and tr.force_axes[3000, 2] and not tr.force_axes[2999, 2]


def test_sample_matches_arrays_and_clamps():
    _, _, tr = three_contacts()
    idx = np.array([0, 17, 2999, 3000, 4321, 7500])
    smp = tr.sample(tr.t[idx])
    np.testing.assert_allclose(smp.position, tr.position[idx], atol=1e-15)
    np.testing.assert_allclose(smp.quat_wxyz, tr.quat_wxyz[idx], atol=1e-15)
    np.testing.assert_array_equal(smp.segment, tr.segment[idx])
    one = tr.sample(1.2345)
    assert one.position.shape == (3,) and one.quat_wxyz.shape == (4,) and one.segment.shape == ()
    before, after = tr.sample(-1.0), tr.sample(99.0)
    np.testing.assert_array_equal(before.position, tr.position[0])
    np.testing.assert_array_equal(after.position, tr.position[-1])
    assert np.all(before.velocity == 0.0) and np.all(after.velocity == 0.0)
    with pytest.raises(ValueError, match="t must be a finite"):
        tr.sample(np.nan)


def test_pose_at_s_matches_time_parametrisation():
    _, _, tr = three_contacts()
    idx = np.arange(0, len(tr.t), 37)
    pose = tr.pose_at_s(tr.s[idx])
    np.testing.assert_allclose(pose.position, tr.position[idx], atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(pose.quat_wxyz * tr.quat_wxyz[idx], axis=1)), 1.0, atol=1e-12)
    p = tr.pose_at_s(0.15)
    np.testing.assert_allclose(p.position, [0.45, 0.0, 0.25], atol=1e-15)
    np.testing.assert_allclose(tr.pose_at_s(10.0).position, tr.position[-1])


def test_retimed_pose_keeps_geometry():
    """Retiming changes only s(t): every retimed pose lies on the original path."""
    _, _, tr = three_contacts()
    timing = retime(tr.t, tr.s, [Approach(0.25, 0.02, 0.5), Release(0.3, 0.5)], v_nom=tr.speed)
    pose = tr.pose_at_s(timing.s)
    # each retimed point is on the straight segment of its arc length
    k = np.clip(np.searchsorted(tr.boundary_s, timing.s, side="left") - 1, 0, 2)
    a, b = tr.knot_positions[k], tr.knot_positions[k + 1]
    d = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    off = pose.position - a
    perp = off - np.sum(off * d, axis=1, keepdims=True) * d
    assert np.abs(perp).max() < 1e-12
    # and the approach speed holds in Cartesian space too
    i = int(np.searchsorted(timing.t, timing.windows[0].t_end)) + 5
    v_cart = (pose.position[i + 1] - pose.position[i - 1]) / (2 * timing.dt)
    assert np.linalg.norm(v_cart) == pytest.approx(0.02, rel=1e-9)


def test_pure_rotation_segment():
    q1 = axis_angle_quat([0, 0, 1], np.pi / 2)
    tr = build_trajectory([0, 0, 0.3], [1, 0, 0, 0], [Waypoint([0, 0, 0.3], q1, 1.0), Waypoint([0, 0, 0.2], q1, 1.0)])
    assert tr.boundary_s[1] == 0.0 and np.all(tr.s[tr.segment == 0] == 0.0)
    np.testing.assert_allclose(tr.quat_wxyz[500], axis_angle_quat([0, 0, 1], np.pi / 4), atol=1e-12)
    np.testing.assert_allclose(tr.pose_at_s(0.05).quat_wxyz, q1, atol=1e-12)


def test_non_multiple_durations_and_validation():
    tr = build_trajectory([0, 0, 0], DOWN, [Waypoint([0.1, 0, 0], DOWN, 0.0105)], dt=1e-3)
    assert len(tr.t) == 11  # round(10.5) = 10 equal steps of 1.05 ms
    assert tr.t[-1] == 0.0105
    np.testing.assert_array_equal(tr.position[-1], [0.1, 0, 0])
    with pytest.raises(ValueError, match="duration_s must be > 0"):
        Waypoint([0, 0, 0], DOWN, 0.0)
    with pytest.raises(ValueError, match="position must be 3 finite numbers"):
        Waypoint([0, 0], DOWN, 1.0)
    with pytest.raises(ValueError, match="quat_wxyz must be a non-zero quaternion"):
        Waypoint([0, 0, 0], [0, 0, 0, 0], 1.0)
    with pytest.raises(ValueError, match="force_axes must be 3 booleans"):
        Waypoint([0, 0, 0], DOWN, 1.0, force_axes=(1, 2, 0))
    with pytest.raises(ValueError, match="target_force_n must be 0 on axes not under force control"):
        Waypoint([0, 0, 0], DOWN, 1.0, force_axes=(False, False, True), target_force_n=(1.0, 0, -5))
    with pytest.raises(ValueError, match="waypoints must contain at least one"):
        build_trajectory([0, 0, 0], DOWN, [])
    with pytest.raises(ValueError, match="dt must be > 0"):
        build_trajectory([0, 0, 0], DOWN, [Waypoint([0, 0, 0.1], DOWN, 1.0)], dt=-1)
    w = Waypoint([0, 0, 0], [2.0, 0, 0, 0], 1.0)
    np.testing.assert_array_equal(w.quat_wxyz, [1.0, 0, 0, 0])
    with pytest.raises(ValueError):
        w.position[0] = 1.0  # read-only
