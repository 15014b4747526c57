"""The online wrench model: learns a friction law, stiffens on surprise, relaxes after."""

import numpy as np
import pytest

from cc_viz.forward_model import AdaptationConfig, ForwardModel, WrenchModel, features


def test_rls_recovers_coulomb_plus_viscous_friction():
    rng = np.random.default_rng(0)
    mu, c = 0.3, 4.0
    m = WrenchModel(forgetting=1.0)
    for _ in range(2000):
        v = np.r_[rng.uniform(-0.2, 0.2, 2), 0.0]
        fn = rng.uniform(2, 12)
        speed = np.linalg.norm(v)
        f = -mu * fn * v / speed - c * v + np.r_[0, 0, fn] + rng.normal(0, 0.05, 3)
        m.update(features(v, fn), f)
    v, fn = np.array([0.1, -0.05, 0.0]), 8.0
    expected = -mu * fn * v / np.linalg.norm(v) - c * v + [0, 0, fn]
    # Tangential (friction) components are what h_ff uses; the normal one is force-controlled.
    np.testing.assert_allclose(m.predict(features(v, fn))[:2], expected[:2], atol=0.05)


def test_stiffness_rises_with_prediction_error_within_bounds_and_relaxes():
    cfg = AdaptationConfig(error_low_n=1.0, error_high_n=5.0, max_scale=2.0, time_constant_s=0.1)
    fm = ForwardModel(cfg)
    v = np.zeros(3)
    for _ in range(200):  # quiet: nominal stiffness
        fm.step("free", v, 0.0, np.zeros(3), 0.001, learn=False)
    assert fm.stiffness_scale == pytest.approx(1.0)
    scales = []
    for _ in range(2000):  # a large unexplained force: stiffen, never past the bound
        fm.step("free", v, 0.0, np.array([20.0, 0, 0]), 0.001, learn=False)
        scales.append(fm.stiffness_scale)
    assert np.all(np.diff(scales) >= -1e-12) and scales[-1] == pytest.approx(2.0, abs=1e-3)
    assert max(scales) <= 2.0
    relax = []
    for _ in range(3000):  # the surprise is gone: back to nominal, smoothly (small steps)
        fm.step("free", v, 0.0, np.zeros(3), 0.001, learn=False)
        relax.append(fm.stiffness_scale)
    assert relax[-1] == pytest.approx(1.0, abs=1e-3)
    assert np.max(np.abs(np.diff(relax))) < 0.02


def test_feed_forward_cancels_prediction_on_motion_axes_only():
    fm = ForwardModel()
    h = fm.feed_forward(np.array([1.0, -2.0, 10.0]), np.array([True, True, False]))
    np.testing.assert_array_equal(h, [-1.0, 2.0, 0.0, 0, 0, 0])


def test_predictions_are_withheld_until_the_mode_has_enough_data():
    fm = ForwardModel(AdaptationConfig(min_updates=50))
    f = np.array([0.0, -3.0, 10.0])
    out = [fm.step("table", np.array([0, 0.1, 0]), 10.0, f, 0.001) for _ in range(60)]
    assert np.all(out[10] == 0.0) and np.linalg.norm(out[-1] - f) < 0.5
