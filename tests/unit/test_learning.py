"""The learning rules (cc_viz/learning/learning.py) against closed forms and their safety properties."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cc_viz.belief.prediction import ContactFilter
from cc_viz.learning import learning
from cc_viz.learning.impact import ImpactModel

LAM = 7.81


def line_model(pairs):
    m = ImpactModel()
    for v, f in pairs:
        m.add(v, f)
    return m


def test_measurement_std_adds_the_detection_terms_in_quadrature():
    s = learning.measurement_std(0.001, 0.05)
    assert s == pytest.approx(math.sqrt(0.001**2 + (0.05 * learning.TOUCH_DELAY_S) ** 2 + learning.DEFLECTION_M**2))
    assert learning.measurement_std(0.001, 0.2) > learning.measurement_std(0.001, 0.05) > learning.measurement_std(0.001, 0.0)
    assert learning.measurement_std(0.001, float("nan")) == learning.measurement_std(0.001, 0.0)


def test_the_measurement_noise_is_the_sum_of_its_named_terms():
    # R = (calibration^2 + (v x delay)^2 + deflection^2 + (encoder x lever x sqrt 7)^2) I, each
    # term stated: 1 mm calibration, 0.05 m/s x 4 ms = 0.2 mm, 1 N / 2 kN/m = 0.5 mm, 2e-5 rad.
    n = learning.measurement_noise(0.001, 0.05, 2e-5)
    assert (n.calibration_m, n.delay_m, n.deflection_m) == (0.001, pytest.approx(0.0002), 0.0005)
    assert n.encoder_m == pytest.approx(2e-5 * math.sqrt(7))
    np.testing.assert_allclose(n.cov_m2, (0.001**2 + 0.0002**2 + 0.0005**2 + 7 * 4e-10) * np.eye(3), rtol=1e-12)
    assert learning.measurement_std(0.001, 0.05, 2e-5) == n.std_m
    # each term has its effect: more encoder noise, a faster touch, a worse calibration
    assert learning.measurement_std(0.001, 0.05, 1e-3) > n.std_m
    assert learning.measurement_std(0.002, 0.05, 2e-5) > n.std_m > learning.measurement_std(0.001, 0.0, 2e-5)


def test_a_detection_inside_the_region_is_the_plain_kalman_update():
    f = ContactFilter([0.0, 0.0, 0.1], std=[0.05] * 3)
    y, r = np.array([0.01, -0.02, 0.13]), 0.002
    out = learning.update_belief(f, y, r, LAM)
    P, R = 0.05**2, r**2
    assert out.kind == "fused" and out.measurement_std_m == r
    np.testing.assert_allclose(f.belief.mean, [0, 0, 0.1] + P / (P + R) * (y - [0, 0, 0.1]), atol=1e-12)
    np.testing.assert_allclose(np.diag(f.belief.cov), P * R / (P + R), rtol=1e-9)


def test_a_detection_far_outside_widens_then_follows_the_measurement():
    f = ContactFilter([0.0, 0.0, 0.1], std=[0.002] * 3)  # tight, and the surface moved 4 cm
    y = np.array([0.0, 0.0, 0.14])
    plain = ContactFilter([0.0, 0.0, 0.1], std=[0.002] * 3)
    plain.update(y, 0.002**2 * np.eye(3))
    out = learning.update_belief(f, y, 0.002, LAM)
    assert out.kind == "widened"
    assert abs(f.belief.mean[2] - 0.14) < 0.002          # follows the new surface
    assert abs(plain.belief.mean[2] - 0.14) > 0.015      # a plain update would stay half-way
    assert f.belief.std[2] < 0.003                        # and is sure of it again


def test_a_missed_contact_doubles_the_std_up_to_the_cap():
    f = ContactFilter([0.4, 0.0, 0.1], std=[0.01, 0.15, 0.05])
    assert learning.update_belief(f, None, None, LAM).kind == "missed"
    np.testing.assert_allclose(f.belief.std, [0.02, learning.MAX_STD_M, 0.1], rtol=1e-12)
    np.testing.assert_allclose(f.belief.mean, [0.4, 0.0, 0.1])


def test_a_fit_is_trusted_only_when_its_slope_is_known():
    hair = line_model([(0.050, 6.0), (0.0505, 9.0), (0.051, 7.0)])         # span 1 mm/s
    narrow = line_model([(0.059, 8.5), (0.055, 8.1), (0.052, 7.9), (0.050, 9.3), (0.043, 7.7)])
    good = line_model([(0.03, 3.1), (0.05, 6.0), (0.07, 9.0), (0.10, 13.5)])
    negative = line_model([(0.03, 9.0), (0.05, 6.0), (0.08, 2.0)])
    assert hair.trusted_fit() is None and hair.fit() is not None
    assert narrow.trusted_fit() is None            # slope 29 +- 45 N/(m/s): not known
    assert negative.trusted_fit() is None          # implausible sign
    fit = good.trusted_fit()
    assert fit is not None and fit.slope == pytest.approx(148.8, abs=0.1)


def test_an_old_pair_off_the_line_does_not_keep_a_good_recent_line_untrusted():
    """changing seed 42's first contact: trial 1's touch (0.032 m/s) built its force slowly past the
    threshold, off the line trials 2-5 follow; the line of the recent pairs alone is trusted."""
    pairs = [(0.0320, 2.88), (0.0417, 2.36), (0.0529, 3.17), (0.0618, 3.64), (0.0691, 4.29)]
    m = line_model(pairs)
    assert line_model(pairs).fit().r2 < 0.9  # all five: a poor line
    fit = m.trusted_fit()
    assert fit is not None and fit.n == 4 and fit.slope == pytest.approx(68.5, abs=0.5)
    assert line_model(pairs[:4]).trusted_fit() is None  # three good pairs: the slope not yet known
    out = learning.next_velocity(m, 0.0691, 0.0691, 4.29, 6.1, 12.2, 0.003, 0.005, 0.25)
    assert out.rule.startswith("fit (slope)") and out.velocity_mps > 0.085  # Eq. 4 would give 0.0745


def test_the_update_rule_is_eq4_when_met_at_the_approach_speed():
    m = line_model([(0.05, 6.0)])
    out = learning.next_velocity(m, 0.05, 0.049, 6.0, 8.0, 16.0, 0.003, 0.005, 0.25)
    assert out.rule == "Eq. 4" and out.velocity_mps == pytest.approx(0.05 + 0.003 * 2.0)


def test_a_force_met_off_the_approach_speed_leaves_the_velocity():
    m = line_model([(0.12, 15.0)])
    out = learning.next_velocity(m, 0.05, 0.12, 15.0, 8.0, 40.0, 0.003, 0.005, 0.25)
    assert out.velocity_mps == pytest.approx(0.05) and out.rule.startswith("kept")


def test_an_impact_over_the_limit_lowers_the_velocity_by_the_excess():
    m = line_model([(0.1, 40.0)])
    out = learning.next_velocity(m, 0.1, 0.1, 40.0, 10.0, 20.0, 0.003, 0.005, 0.25)
    assert out.velocity_mps <= 0.1 * max(10.0 / 40.0, 0.5) + 1e-12
    assert learning.predicted_impact(m, out.velocity_mps) <= 20.0 + 1e-9
    # The same force met at 0.15 m/s (early, outside the region): it says where, not how fast.
    early = learning.next_velocity(line_model([(0.15, 40.0)]), 0.05, 0.15, 40.0, 10.0, 20.0, 0.003, 0.005, 0.25)
    assert early.rule.startswith("kept") and early.velocity_mps == pytest.approx(0.05)


def test_a_trusted_fit_takes_a_newton_step_from_the_trials_own_point():
    m = line_model([(0.03, 3.1), (0.05, 6.0), (0.07, 9.0), (0.10, 13.5)])
    fit = m.trusted_fit()
    out = learning.next_velocity(m, 0.07, 0.07, 9.0, 12.0, 30.0, 0.003, 0.005, 0.25)
    f_est = 0.5 * (9.0 + fit.force_at(0.07))
    assert out.rule == "fit (slope)" and out.velocity_mps == pytest.approx(0.07 + (12.0 - f_est) / fit.slope)


def test_a_newton_step_reads_the_line_at_the_touch_speed_not_the_command():
    """changing seed 173's first contact: the tip touched at 69 % of the commanded 0.078 m/s; the
    line (in touch speeds) read at the command said 16 N for a target of 14 N and stepped down."""
    m = line_model([(0.0369, 6.42), (0.0422, 8.56), (0.0487, 9.53), (0.0539, 11.76)])
    fit = m.trusted_fit()
    out = learning.next_velocity(m, 0.0782, 0.0539, 11.76, 14.0, 28.0, 0.0015, 0.005, 0.25)
    f_est = 0.5 * (11.76 + fit.force_at(0.0539))
    assert fit.force_at(0.0782) > 14.0 > f_est
    assert out.rule.startswith("fit (slope)") and out.velocity_mps > 0.0782
    assert out.velocity_mps == pytest.approx(0.0782 + 0.75 * (14.0 - f_est) / fit.slope)  # (damped: beyond)


def test_a_fits_step_beyond_the_velocities_tried_is_damped():
    """Up past every velocity tried the line is extrapolated: 3/4 of the Newton step. Down, or up
    within the tried range, the full step."""
    m = line_model([(0.03, 3.1), (0.05, 6.0), (0.07, 9.0), (0.10, 13.5)])
    fit = m.trusted_fit()

    def newton(v, f, target):
        return v + (target - 0.5 * (f + fit.force_at(v))) / fit.slope

    up = learning.next_velocity(m, 0.10, 0.10, 13.5, 16.0, 30.0, 0.003, 0.005, 0.25)
    assert newton(0.10, 13.5, 16.0) > 0.10
    assert up.velocity_mps == pytest.approx(0.10 + 0.75 * (newton(0.10, 13.5, 16.0) - 0.10))
    assert up.rule == "fit (slope), damped (beyond the velocities tried)"
    inside = learning.next_velocity(m, 0.05, 0.05, 6.0, 8.0, 30.0, 0.003, 0.005, 0.25)
    assert inside.rule == "fit (slope)" and inside.velocity_mps == pytest.approx(newton(0.05, 6.0, 8.0))
    down = learning.next_velocity(m, 0.10, 0.10, 13.5, 11.0, 30.0, 0.003, 0.005, 0.25)
    assert down.rule == "fit (slope)" and down.velocity_mps == pytest.approx(newton(0.10, 13.5, 11.0))


def test_failure_lowers_the_velocity():
    assert learning.after_failure(0.1, 120.0, 8.0, 16.0, 0.005).velocity_mps == pytest.approx(0.05)
    assert learning.after_failure(0.1, 5.0, 8.0, 16.0, 0.005).velocity_mps == pytest.approx(0.05)
    assert learning.after_failure(0.006, 5.0, 8.0, 16.0, 0.005).velocity_mps == pytest.approx(0.005)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(pairs=st.lists(st.tuples(st.floats(0.01, 0.2), st.floats(0.5, 60.0)), min_size=1, max_size=10),
       v_cmd=st.floats(0.01, 0.2), f=st.floats(0.5, 60.0), target=st.floats(4.0, 15.0),
       touch_ratio=st.floats(0.5, 1.5))
def test_every_velocity_step_is_bounded_and_safe(pairs, v_cmd, f, target, touch_ratio):
    m = line_model(pairs + [(v_cmd * touch_ratio, f)])
    limit = min(50.0, max(2 * target, target + 5))
    out = learning.next_velocity(m, v_cmd, v_cmd * touch_ratio, f, target, limit, 0.003, 0.005, 0.25)
    v = out.velocity_mps
    assert 0.005 <= v <= 0.25
    lo, hi = v_cmd * (1 - learning.MAX_STEP_RATIO), v_cmd * (1 + learning.MAX_STEP_RATIO)
    assert v <= max(hi, 0.005) + 1e-12
    assert v >= min(lo, learning.safe_velocity(m, lo, limit, 0.005)) - 1e-12 or v == 0.005
    if v > 0.005 + 1e-9:
        assert learning.predicted_impact(m, v) <= limit + 1e-6


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-0.2, 0.2), min_size=9, max_size=9), st.floats(1e-6, 1e-2),
       st.lists(st.floats(1e-4, 0.5), min_size=3, max_size=3))
def test_a_missed_contact_widens_any_correlated_belief_keeping_it_positive_definite(L, eps, scale):
    """Widening a missed contact must never raise (it used to add cov * outer(f, f) - cov, which is
    indefinite once the per-axis factors differ and the covariance has correlations): the result is
    D Sigma D, each axis' std doubled (at most MAX_STD_M, never shrunk), the correlations kept."""
    A = np.array(L).reshape(3, 3) * np.array(scale)[:, None]
    cov = A @ A.T + eps**2 * np.eye(3)
    f = ContactFilter(np.zeros(3), cov=cov)
    std0 = np.sqrt(np.diag(f.belief.cov))
    corr0 = f.belief.cov / np.outer(std0, std0)
    out = learning.update_belief(f, None, None, lam=7.8)
    assert out.kind == "missed"
    cov1 = f.belief.cov
    assert np.all(np.linalg.eigvalsh(cov1) > 0)
    std1 = np.sqrt(np.diag(cov1))
    expected = std0 * np.maximum(np.minimum(2.0, learning.MAX_STD_M / std0), 1.0)
    np.testing.assert_allclose(std1, expected, rtol=1e-9)
    np.testing.assert_allclose(cov1 / np.outer(std1, std1), corr0, atol=1e-9)
