"""What a turn of the tool adds to a contact's region (belief.tool_turn, plan.Turn): the tool
point's calibration error seen at another orientation than the belief's, as a covariance."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cc_viz.belief import region, tool_turn
from cc_viz.model import rotations
from cc_viz.planning import plan
from cc_viz.task.load import load_task
from cc_viz.trial.config import trial_segments

DOWN = np.diag([1.0, -1.0, -1.0])  # the tool pointing straight down (quaternion [0, 1, 0, 0])
finite = st.floats(-1.0, 1.0, allow_nan=False)
quats = st.tuples(finite, finite, finite, finite).filter(lambda q: np.linalg.norm(q) > 0.1)
mats = st.tuples(*[finite] * 9).map(lambda a: np.reshape(a, (3, 3)))


def rot(axis, deg):
    """Rotation matrix about a world axis by deg [degrees]."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return rotations.turn_along(np.eye(3), rotations.quat_to_matrix(np.r_[np.cos(np.radians(deg) / 2),
                                                                         np.sin(np.radians(deg) / 2) * a]), [1.0])[0]


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def exp_so3(w):
    """(N, 3, 3) rotations of rotation vectors w (N, 3) [rad] (Rodrigues)."""
    th = np.linalg.norm(w, axis=1)[:, None, None]
    K = np.stack([skew(v) for v in w]) / np.where(th > 0, th, 1.0)
    return np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * K @ K


@settings(max_examples=60, deadline=None)
@given(quats, quats, mats)
def test_the_covariance_is_symmetric_positive_semidefinite(q, q_ref, A):
    S = A @ A.T
    out = tool_turn.turn_covariance(rotations.quat_to_matrix(q), rotations.quat_to_matrix(q_ref), S)[0]
    np.testing.assert_array_equal(out, out.T)
    assert np.linalg.eigvalsh(out).min() >= -1e-12 * max(1.0, np.trace(S))


@settings(max_examples=40, deadline=None)
@given(quats, mats)
def test_no_turn_or_no_calibration_error_adds_nothing(q, A):
    R = rotations.quat_to_matrix(q)
    assert not tool_turn.turn_covariance(R, R, A @ A.T).any()
    assert not tool_turn.turn_covariance(R, DOWN, np.zeros((3, 3))).any()


@settings(max_examples=40, deadline=None)
@given(quats, st.floats(0.0, 180.0), st.tuples(finite, finite, finite).filter(lambda a: np.linalg.norm(a) > 0.1))
def test_an_isotropic_error_turned_by_theta_spreads_across_the_axis(q_ref, deg, axis):
    """D D^T = 2 (1 - cos theta) (I - a a^T) for a turn by theta about the world axis a."""
    R_ref = rotations.quat_to_matrix(q_ref)
    a = np.asarray(axis) / np.linalg.norm(axis)
    sigma = 0.003
    out = tool_turn.turn_covariance(rot(a, deg) @ R_ref, R_ref, tool_turn.tool_cov(sigma))[0]
    expect = 2.0 * (1.0 - np.cos(np.radians(deg))) * sigma**2 * (np.eye(3) - np.outer(a, a))
    np.testing.assert_allclose(out, expect, atol=1e-14)


def test_a_90_degree_turn_moves_a_tool_length_error_onto_the_expected_axes():
    """A tool-length error (along the tool's own z, world -z when pointing down) of std 2 mm:
    the tool turned 90 degrees about world x points along +y, so the tip's displacement is
    (R - R_ref) e_z = (0, 1, 1) per metre of error: variance 2 x 4e-6 along (0, 1, 1)/sqrt 2,
    none along x; an isotropic 2 mm error: 8e-6 on y and z, none on x."""
    S_len = np.diag([0.0, 0.0, 0.002**2])
    out = tool_turn.turn_covariance(rot([1, 0, 0], 90) @ DOWN, DOWN, S_len)[0]
    np.testing.assert_allclose(out, 4e-6 * np.array([[0, 0, 0], [0, 1, 1], [0, 1, 1]]), atol=1e-18)
    iso = tool_turn.turn_covariance(rot([1, 0, 0], 90) @ DOWN, DOWN, tool_turn.tool_cov(0.002))[0]
    np.testing.assert_allclose(iso, np.diag([0.0, 8e-6, 8e-6]), atol=1e-18)


def test_monte_carlo_of_calibration_and_tracking_errors_matches_the_first_order_covariance():
    """Sampled: a tool point offset delta ~ N(0, S_r) (tool frame), learned at R_ref, met at R with
    an orientation tracking error dtheta ~ N(0, (0.01 rad)^2 I): the displacement exp(dtheta) R delta
    - R_ref delta has the covariance D S_r D^T within sampling error (the tracking term is second
    order: the sphere's centre is the controlled point)."""
    rng = np.random.default_rng(0)
    R_ref, R = DOWN, rot([1.0, 0.5, 0.0], 35) @ DOWN
    L = np.array([[0.002, 0.0, 0.0], [0.0005, 0.001, 0.0], [0.0, 0.0007, 0.003]])
    S_r = L @ L.T
    n = 100_000
    delta = rng.standard_normal((n, 3)) @ L.T
    d = np.einsum("nij,nj->ni", exp_so3(0.01 * rng.standard_normal((n, 3))) @ R, delta) - delta @ R_ref.T
    want = tool_turn.turn_covariance(R, R_ref, S_r)[0]
    np.testing.assert_allclose(np.cov(d.T), want, atol=0.03 * np.abs(want).max())


def test_monte_carlo_of_the_first_order_tip_formula_with_an_offset():
    """The docstring's first-order formula for a tool point at r = r0 + delta: Cov(tip - p) =
    R S_r R^T + [R r0]x S_theta [R r0]x^T (here with a 10 cm offset, where the tracking term
    dominates: 1 mm across the offset for 0.01 rad)."""
    rng = np.random.default_rng(1)
    R, r0, n = rot([0.0, 1.0, 0.0], 20) @ DOWN, np.array([0.0, 0.0, 0.1]), 100_000
    S_r, S_th = np.diag([1e-6, 1e-6, 4e-6]), np.diag([1e-4, 2e-4, 0.5e-4])
    r = r0 + rng.standard_normal((n, 3)) * np.sqrt(np.diag(S_r))
    tip = np.einsum("nij,nj->ni", exp_so3(rng.standard_normal((n, 3)) * np.sqrt(np.diag(S_th))) @ R, r)
    Rr = skew(R @ r0)
    want = R @ S_r @ R.T + Rr @ S_th @ Rr.T
    np.testing.assert_allclose(np.cov(tip.T), want, atol=0.03 * np.abs(want).max())


def test_turn_along_is_slerp():
    q0, q1 = np.array([0.0, 1.0, 0.0, 0.0]), np.array([-0.300706, 0.953717, 0.0, 0.0])
    u = np.linspace(0.0, 1.0, 11)
    got = rotations.turn_along(rotations.quat_to_matrix(q0), rotations.quat_to_matrix(q1), u)
    want = np.stack([rotations.quat_to_matrix(q) for q in rotations.slerp(q0, q1, u)])
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_mahalanobis_with_extra_covariance():
    b = region.Belief([0.0, 0.0, 0.0], np.diag([1e-4, 4e-4, 9e-4]))
    p = np.array([[0.01, 0.0, 0.0], [0.0, 0.0, 0.03], [0.01, 0.02, 0.03]])
    np.testing.assert_allclose(region.mahalanobis_sq(p, b, np.zeros((3, 3, 3))), region.mahalanobis_sq(p, b))
    extra = np.stack([np.diag([1e-4, 0.0, 0.0]), np.diag([0.0, 0.0, 9e-4]), np.zeros((3, 3))])
    np.testing.assert_allclose(region.mahalanobis_sq(p, b, extra), [0.5, 0.5, 3.0])
    assert region.region_crossing(p, b, 0.75, extra_cov=extra) == region.Crossing(0, 2)


def test_tasks_without_turns_have_no_turn():
    task = load_task("three_contacts")
    segs = trial_segments(task)
    R = rotations.quat_to_matrix(task.orientation_wxyz)
    for i, seg in enumerate(segs):
        for name in task.contact_names:
            assert plan.pending_turn(segs, i, seg.waypoint.position, R, name, task.contacts[0].belief()) is None


def test_the_region_grows_where_the_tool_turns():
    """tilt's first segment (down 22.5 cm onto the table turning 35 degrees about x) planned for a
    belief 1 cm above the table (z std 2 mm): the path enters the region where its distance r above
    the mean solves r^2 = lam (max(4e-6, 25e-6 / lam) + 2 (1 - cos theta(r)) sigma^2) (the belief
    is at least the 5 mm settle distance wide, plan.planning_belief), theta(r) = 35 deg x r / 0.225 m
    (SLERP linear in the path: how far the tool is from the reference)."""
    task = load_task("tilt")
    segs, lam = trial_segments(task), region.confidence_to_lambda(0.95)
    nominal = plan.nominal_segments(segs, task.start_position_m, 0.001, task.orientation_wxyz)[0]
    b = region.Belief([0.45, -0.05, 0.025], np.diag([1e-4, 1e-4, 4e-6]))
    turn = plan.pending_turn(segs, 0, nominal.path.position[0], nominal.start_rotation, "table", b)
    # The belief's mean is 86.7 % down the path: its reference is as far through the turn.
    np.testing.assert_allclose(turn.reference, rotations.turn_along(DOWN, turn.end, [0.195 / 0.225])[0], atol=1e-12)
    z = nominal.path.position[:, 2]
    entries = {}
    for sigma in (0.0, 0.001, 0.05):  # no term; the task's 1 mm; a tool known to 5 cm only
        r = 0.0
        for _ in range(50):  # the fixed point
            theta = np.radians(35.0) * r / 0.225
            r = np.sqrt(lam * (max(4e-6, 25e-6 / lam) + 2.0 * (1.0 - np.cos(theta)) * sigma**2))
        [(enter, _)] = plan.pending_intervals(nominal.path, b, 0.05, lam, nominal.axes,
                                              turn=turn._replace(tool_cov=tool_turn.tool_cov(sigma)))
        spacing = z[enter - 1] - z[enter]
        assert 0.0 <= z[enter - 1] - 0.025 - r <= spacing + 1e-9   # the first sample inside
        entries[sigma] = enter
    [(plain, _)] = plan.pending_intervals(nominal.path, b, 0.05, lam, nominal.axes)
    assert plain == entries[0.0] and 0 <= plain - entries[0.001] <= 1  # 1 mm: not a sample earlier
    assert plain - entries[0.05] >= 4                                  # 5 cm: 0.47 mm earlier
