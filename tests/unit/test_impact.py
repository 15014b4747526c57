"""Impact-force learning: update rule (Eq. 4) and the force-velocity regression."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cc_viz.learning.impact import ImpactFit, ImpactModel, update_velocity

SLOPE, INTERCEPT = 127.0, 4.0  # synthetic plant F = 127 v + 4 [N], v in m/s


def plant(v, rng=None, noise=0.0):
    f = SLOPE * v + INTERCEPT
    return f + (rng.normal(scale=noise) if rng is not None else 0.0)


def test_update_rule_numbers_and_clipping():
    assert update_velocity(0.1, 10.0, 18.5, 0.003, 0.01, 0.2) == pytest.approx(0.1 - 0.003 * 8.5, abs=1e-15)
    assert update_velocity(0.1, 10.0, 2.0, 0.003, 0.01, 0.2) == pytest.approx(0.124, abs=1e-15)
    assert update_velocity(0.1, 10.0, 100.0, 0.003, 0.01, 0.2) == 0.01
    assert update_velocity(0.1, 100.0, 0.0, 0.003, 0.01, 0.2) == 0.2
    assert update_velocity(0.1, 10.0, 10.0, 0.003, 0.01, 0.2) == 0.1
    for kwargs, match in [
        (dict(beta=-1.0), "beta must be >= 0"),
        (dict(v_min=0.3), "v_min must be <= v_max"),
        (dict(v_min=-0.1), "v_min must be >= 0"),
        (dict(f_measured=np.nan), "f_measured must be a finite number"),
    ]:
        args = dict(v=0.1, f_target=10.0, f_measured=12.0, beta=0.003, v_min=0.01, v_max=0.2) | kwargs
        with pytest.raises(ValueError, match=match):
            update_velocity(**args)


def test_fit_recovers_line_from_noisy_sweep():
    """The paper's sweep: 0.02..0.16 m/s in steps of 0.02, four repeats each, noisy F/T sensor."""
    rng = np.random.default_rng(42)
    model = ImpactModel()
    for v in np.arange(0.02, 0.161, 0.02):
        for _ in range(4):
            model.add(v, plant(v, rng, noise=1.5))
    fit = model.fit()
    assert isinstance(fit, ImpactFit) and fit.n == 32
    assert fit.slope == pytest.approx(SLOPE, rel=0.05)
    assert fit.intercept == pytest.approx(INTERCEPT, abs=1.0)
    assert 0.95 < fit.r2 <= 1.0
    # closed-form least squares agrees
    v, f = model.velocities, model.forces
    slope = np.sum((v - v.mean()) * (f - f.mean())) / np.sum((v - v.mean()) ** 2)
    assert fit.slope == pytest.approx(slope, rel=1e-12)
    assert fit.intercept == pytest.approx(f.mean() - slope * v.mean(), rel=1e-10)
    # Table 1: velocity for 10..20 N by inverting the fit
    for target in (10.0, 12.0, 15.0, 18.0):
        v_req = model.velocity_for(target, current_v=0.1, beta=0.003, v_min=0.005, v_max=0.3)
        assert v_req == pytest.approx((target - fit.intercept) / fit.slope, rel=1e-12)
        assert plant(v_req) == pytest.approx(target, abs=1.5)


def test_fit_exact_on_noiseless_data():
    model = ImpactModel()
    model.add(0.05, plant(0.05))
    model.add(0.10, plant(0.10))
    fit = model.fit()
    assert fit.slope == pytest.approx(SLOPE, rel=1e-12) and fit.intercept == pytest.approx(INTERCEPT, abs=1e-12)
    assert fit.r2 == pytest.approx(1.0, abs=1e-12) and fit.n == 2
    assert fit.force_at(0.2) == pytest.approx(plant(0.2), rel=1e-12)


def simulate(beta, n=40, v0=0.1, f_target=10.0):
    v, history = v0, []
    for _ in range(n):
        v = update_velocity(v, f_target, plant(v), beta, 0.0, 10.0)
        history.append(v)
    return np.array(history)


def test_update_rule_convergence_regimes():
    v_star = (10.0 - INTERCEPT) / SLOPE  # 0.0472 m/s, the paper's ~0.045
    # paper's beta = 0.003 (< 1/127): monotone convergence, error factor (1 - 0.381) per trial
    h = simulate(0.003, n=10)
    err = np.abs(h - v_star)
    assert np.all(np.diff(h) < 0) and np.all(h > v_star)
    np.testing.assert_allclose(err[1:] / err[:-1], 1 - 0.003 * SLOPE, rtol=1e-8)
    assert err[-1] < 0.002
    # beta = 1/slope: one-step (deadbeat) convergence
    assert simulate(1 / SLOPE, n=1)[0] == pytest.approx(v_star, abs=1e-15)
    # 1/slope < beta < 2/slope: oscillating but converging
    h = simulate(1.5 / SLOPE)
    assert np.all(np.sign(h[:-1] - v_star) != np.sign(h[1:] - v_star))
    assert abs(h[-1] - v_star) < 1e-6
    # beta > 2/slope: diverging oscillation
    h = simulate(2.5 / SLOPE, n=8, v0=v_star + 1e-3)
    err = np.abs(h - v_star)
    np.testing.assert_allclose(err[1:] / err[:-1], 1.5, rtol=1e-6)  # |1 - 2.5| per trial
    assert np.all(np.sign(h[:-1] - v_star) != np.sign(h[1:] - v_star))


@settings(max_examples=50, deadline=None, database=None, derandomize=True)
@given(st.floats(1e-4, 1.0), st.floats(0.0, 0.3), st.floats(-5.0, 40.0))
def test_converges_for_any_beta_up_to_inverse_slope(frac, v0, f_target):
    beta = frac / SLOPE
    v_lo, v_hi = 0.005, 0.3
    v_star = np.clip((f_target - INTERCEPT) / SLOPE, v_lo, v_hi)
    v, prev = v0, abs(v0 - v_star)
    for _ in range(30):
        v = update_velocity(v, f_target, plant(v), beta, v_lo, v_hi)
        assert abs(v - v_star) <= prev + 1e-15  # never moves away
        prev = abs(v - v_star)


def test_inverse_clipped_to_range():
    model = ImpactModel()
    for v in (0.02, 0.05, 0.08):
        model.add(v, plant(v))
    assert model.velocity_for(100.0, 0.05, 0.003, 0.01, 0.12) == 0.12
    assert model.velocity_for(0.0, 0.05, 0.003, 0.01, 0.12) == 0.01


def test_fallback_to_update_rule():
    model = ImpactModel()
    # no measurement: current velocity (clipped)
    assert model.fit() is None
    assert model.velocity_for(10.0, 0.1, 0.003, 0.01, 0.2) == 0.1
    assert model.velocity_for(10.0, 0.5, 0.003, 0.01, 0.2) == 0.2
    # one velocity (repeated): no fit, the update rule from the last measurement
    model.add(0.1, 18.5)
    model.add(0.1 + 1e-9, 17.0)
    assert model.n_distinct() == 1 and model.fit() is None
    assert model.velocity_for(10.0, 0.1, 0.003, 0.01, 0.2) == pytest.approx(0.1 - 0.003 * 7.0, abs=1e-15)
    # two velocities but a non-positive slope (sensor noise): still the update rule
    model.add(0.12, 12.0)
    fit = model.fit()
    assert fit is not None and fit.slope < 0
    assert model.velocity_for(10.0, 0.12, 0.003, 0.01, 0.2) == pytest.approx(0.12 - 0.003 * 2.0, abs=1e-15)


def test_serialisation_and_validation():
    model = ImpactModel()
    for v, f in [(0.02, 6.1), (0.04, 9.3), (0.06, 11.8)]:
        model.add(v, f)
    restored = ImpactModel.from_dict(json.loads(json.dumps(model.to_dict())))
    assert restored.to_dict() == model.to_dict()
    assert restored.fit() == model.fit()
    assert len(restored) == 3
    with pytest.raises(ValueError, match="v must be > 0"):
        model.add(0.0, 5.0)
    with pytest.raises(ValueError, match="f must be a finite number"):
        model.add(0.1, np.inf)
    with pytest.raises(ValueError, match="equal length"):
        ImpactModel.from_dict({"velocities": [0.1], "forces": []})
    with pytest.raises(ValueError, match="'velocities' and 'forces'"):
        ImpactModel.from_dict({"v": []})
    assert len(model) == 3  # rejected adds changed nothing


def test_velocities_a_hair_apart_do_not_steer_by_the_fit():
    # Two noisy impacts at 0.050 and 0.049 m/s: the line through them is noise, so the update
    # rule decides (from the last measurement), not the fit's extrapolation.
    model = ImpactModel()
    model.add(0.050, 8.3)
    model.add(0.049, 4.7)
    assert model.fit() is not None  # the fit exists (reported) ...
    v = model.velocity_for(8.0, 0.049, 0.003, 0.005, 0.25)
    assert v == pytest.approx(0.049 + 0.003 * (8.0 - 4.7))  # ... but Eq. 4 sets the velocity
