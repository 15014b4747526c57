"""The online wrench model: the compiled RLS step (``kernels.rls_step``) against a numpy reference,
a friction law it learns; through the step's control (``kernels.control``): stiffening on surprise
and relaxing after, predictions withheld until the mode has data, the feed-forward that cancels
them on the motion axes only while in contact."""

import math

import numpy as np
import pytest

from cc_viz.control.controller import Impedance, TRANSITION_IMPEDANCE, law_record
from cc_viz.control.fast import kernels
from cc_viz.control.forward_model import AdaptationConfig, N_FEATURES, WrenchModel
from cc_viz.model import robot
import step_calls


# ---------------------------------------------------------------------- the reference
def reference_features(velocity: np.ndarray, normal_force_n: float) -> np.ndarray:
    """phi (7,): |f_n| times the unit velocity (Coulomb friction), the velocity (viscous), 1."""
    speed = math.sqrt(velocity.dot(velocity))
    phi = np.empty(N_FEATURES)
    phi[:3] = abs(normal_force_n) * (velocity / max(speed, 1e-3))  # smooth through zero speed
    phi[3:6] = velocity
    phi[6] = 1.0
    return phi


class ReferenceRLS:
    """Recursive least squares with forgetting from phi to the force (3,) (the model's old numpy
    code): predict W phi; update W += err gain, P = (P - gain Pphi^T) / forgetting, symmetrised."""

    def __init__(self, forgetting: float, prior_variance: float = 10.0):
        self.forgetting = forgetting
        self.W = np.zeros((3, N_FEATURES))
        self.P = np.eye(N_FEATURES) * prior_variance

    def predict(self, phi):
        return self.W @ phi

    def update(self, phi, f_measured):
        err = f_measured - self.W @ phi
        Pphi = self.P @ phi
        gain = Pphi / (self.forgetting + phi @ Pphi)
        self.W = self.W + np.outer(err, gain)
        P = (self.P - np.outer(gain, Pphi)) / self.forgetting
        self.P = 0.5 * (P + P.T)
        return err


def _friction(rng, mu=0.3, c=4.0):
    """A sliding sample: velocity in the table's plane, normal force, the force measured."""
    v = np.r_[rng.uniform(-0.2, 0.2, 2), 0.0]
    fn = rng.uniform(2, 12)
    f = -mu * fn * v / np.linalg.norm(v) - c * v + np.r_[0, 0, fn] + rng.normal(0, 0.05, 3)
    return v, fn, f


@pytest.mark.parametrize("forgetting", [1.0, 0.999, 0.98])
def test_the_compiled_rls_step_is_the_reference(forgetting):
    rng = np.random.default_rng(1)
    ref = ReferenceRLS(forgetting)
    m = WrenchModel(forgetting=forgetting)  # its W, P: the arrays the compiled step updates in place
    f_hat = np.empty(3)
    for k in range(500):
        v, fn, f = _friction(rng)
        if k % 50 == 0:
            v = v * 1e-4  # below the 1 mm/s floor of the unit velocity
        learn = k % 7 != 3  # now and then a prediction without an update
        phi = reference_features(v, fn)
        expected = ref.predict(phi)
        expected_err = f - expected
        if learn:
            ref.update(phi, f)
        err = step_calls.rls_step(m.W, m.P, forgetting, v, fn, f, learn, f_hat)
        np.testing.assert_allclose(f_hat, expected, rtol=0, atol=1e-12 * max(1.0, np.abs(expected).max()))
        assert err == pytest.approx(np.linalg.norm(expected_err), abs=1e-12 * max(1.0, np.abs(f).max()))
        np.testing.assert_allclose(m.W, ref.W, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(m.P, ref.P, rtol=1e-12, atol=1e-12 * np.abs(ref.P).max())
        assert np.array_equal(m.P, m.P.T)  # kept exactly symmetric


def test_rls_recovers_coulomb_plus_viscous_friction():
    rng = np.random.default_rng(0)
    mu, c = 0.3, 4.0
    m = WrenchModel(forgetting=1.0)
    f_hat = np.empty(3)
    for _ in range(2000):
        v, fn, f = _friction(rng, mu, c)
        step_calls.rls_step(m.W, m.P, 1.0, v, fn, f, True, f_hat)
    v, fn = np.array([0.1, -0.05, 0.0]), 8.0
    expected = -mu * fn * v / np.linalg.norm(v) - c * v + [0, 0, fn]
    step_calls.rls_step(m.W, m.P, 1.0, v, fn, expected, False, f_hat)  # a prediction only
    # Tangential (friction) components are what h_ff uses; the normal one is force-controlled.
    np.testing.assert_allclose(f_hat[:2], expected[:2], atol=0.05)
    np.testing.assert_allclose(m.W[:2, :3], mu * np.array([[-1, 0, 0], [0, -1, 0]]), atol=0.01)  # -mu v_hat
    np.testing.assert_allclose(m.W[:2, 3:6], -c * np.array([[1, 0, 0], [0, 1, 0]]), atol=0.1)  # -c v


# ---------------------------------------------------------------------- through the step's control
def _control_records(cfg: AdaptationConfig, *, free=True, alpha=0.0, in_contact=False, force_axes=(0.0, 0.0, 0.0)):
    """The step's, the laws' and the terms' records as ``Trial`` fills them (the forward model's
    constants from cfg), the arm at a regular pose with identity terms: the law's numbers do not
    matter here, only what the forward model writes."""
    st, law, terms = np.zeros(1, kernels.STEP), np.zeros(2, kernels.LAW), np.zeros(1, kernels.TERMS)
    s, T = st[0], terms[0]
    q = robot.Q_READY.copy()
    law[0], law[1] = law_record(Impedance(), q), law_record(TRANSITION_IMPEDANCE, q)
    s["dt"], s["use_fm"], s["free"], s["alpha"], s["in_contact"] = 0.001, True, free, alpha, in_contact
    cfg.write(s)
    s["forgetting"], s["scale"], s["err_f"] = 0.999, 1.0, 0.0
    s["force_axes"], s["frame"], s["R_d"], s["q"] = force_axes, np.eye(3), np.eye(3), q
    s["saturated_at"] = 0.999 * robot.TORQUE_LIMITS_NM
    T["R"], T["Lambda"], T["J"][:, :6], T["Jbar"][:6, :] = np.eye(3), np.eye(6), np.eye(6), np.eye(6)
    m = WrenchModel(forgetting=0.999)
    return s, law, T, m


def reference_scale(errors, cfg: AdaptationConfig, dt: float) -> list[float]:
    """The stiffness scale after each step: the error and the scale first-order filtered (time
    constant cfg.time_constant_s), the scale's target 1 + (max - 1) ramp(err_f) between the
    error bounds."""
    a = min(dt / cfg.time_constant_s, 1.0)
    err_f, scale, out = 0.0, 1.0, []
    for e in errors:
        err_f += a * (e - err_f)
        ramp = min(max((err_f - cfg.error_low_n) / (cfg.error_high_n - cfg.error_low_n), 0.0), 1.0)
        scale += a * (1.0 + (cfg.max_scale - 1.0) * ramp - scale)
        out.append(scale)
    return out


def test_stiffness_rises_with_prediction_error_within_bounds_and_relaxes():
    cfg = AdaptationConfig(error_low_n=1.0, error_high_n=5.0, max_scale=2.0, time_constant_s=0.1)
    s, law, T, m = _control_records(cfg, alpha=0.5)  # blending: no learning, the model stays at zero
    forces = [np.zeros(3)] * 200 + [np.array([20.0, 0, 0])] * 2000 + [np.zeros(3)] * 3000
    scales = []
    for f in forces:
        s["f_meas"] = f
        step_calls.control(s, law, T, m.W, m.P)
        scales.append(float(s["scale"]))
    assert s["n_updates"] == 0 and not m.W.any()
    np.testing.assert_allclose(scales, reference_scale([np.linalg.norm(f) for f in forces], cfg, 0.001),
                               rtol=1e-12)
    quiet, surprise, relax = scales[:200], scales[200:2200], scales[2200:]
    assert quiet[-1] == pytest.approx(1.0)  # quiet: nominal stiffness
    assert np.all(np.diff(surprise) >= -1e-12) and surprise[-1] == pytest.approx(2.0, abs=1e-3)
    assert max(scales) <= 2.0  # never past the bound
    assert relax[-1] == pytest.approx(1.0, abs=1e-3)  # the surprise gone: back to nominal, smoothly
    assert np.max(np.abs(np.diff(relax))) < 0.02


def test_the_scale_stiffens_the_default_law_only():
    # The torques of a step at scale 2 are the default law's with its translational stiffness
    # doubled (law_torque at scale 2 = at scale 1 with the stiffness doubled); the transition
    # law's gains are fixed (alpha = 1: the scale changes nothing).
    cfg = AdaptationConfig()
    for alpha, changes in ((0.0, True), (1.0, False)):
        s, law, T, m = _control_records(cfg, alpha=alpha)
        s["p_ref"] = [0.01, -0.02, 0.005]  # off the target: the stiffness acts
        out = []
        for scale in (1.0, 2.0):
            s["scale"], s["max_scale"], s["err_low"], s["err_high"] = scale, scale, -2.0, -1.0  # held at scale
            step_calls.control(s, law.copy(), T, m.W.copy(), m.P.copy())
            out.append(s["u"].copy())
        assert (not np.array_equal(out[0], out[1])) == changes
        if changes:
            doubled = law.copy()
            doubled[0]["stiffness"][:3] *= 2.0
            u = np.empty(7)
            step_calls.law_torque(s, T, doubled[0], 1.0, u, np.empty(6))
            np.testing.assert_allclose(out[1], u, rtol=1e-12, atol=1e-12)


def test_predictions_are_withheld_until_the_mode_has_enough_data():
    cfg = AdaptationConfig(min_updates=50)
    s, law, T, m = _control_records(cfg, force_axes=(0.0, 0.0, 1.0))  # free sliding, alpha 0: it learns every step
    f = np.array([0.0, -3.0, 10.0])
    s["f_meas"], T["xd"][:3] = f, [0.0, 0.1, 0.0]
    out = []
    for _ in range(60):
        step_calls.control(s, law, T, m.W, m.P)
        out.append(s["f_hat"].copy())
    assert s["n_updates"] == 60
    assert all(np.all(o == 0.0) for o in out[:49]) and np.any(out[49] != 0.0)  # trusted from the 50th update
    assert np.linalg.norm(out[-1] - f) < 0.5
    # A step that may not learn (a contact change expected: alpha > 0) counts no update.
    s["alpha"] = 0.5
    step_calls.control(s, law, T, m.W, m.P)
    assert s["n_updates"] == 60


def test_feed_forward_cancels_only_the_predicted_resistance_to_the_reference_motion():
    cfg = AdaptationConfig(min_updates=0, ff_speed_mps=0.01)
    v_hat = np.array([-0.6, 0.8, 0.0])
    cases = [  # (in contact, reference velocity, expected h_ff)
        (True, 0.05 * v_hat, 2.2 * v_hat),        # -f_hat . v_hat = 0.6 + 1.6 = 2.2 N resists: cancelled
        (True, 0.005 * v_hat, 1.1 * v_hat),       # half the fade-in speed: half of it
        (True, np.zeros(3), np.zeros(3)),         # a hold: nothing pushes the tool
        (True, -0.05 * v_hat, np.zeros(3)),       # the prediction helps that motion: nothing
        (True, [0.0, 0.0, 0.05], np.zeros(3)),    # along the force-controlled z only: nothing
        (False, 0.05 * v_hat, np.zeros(3)),       # no contact: no friction
    ]
    for in_contact, v_d, expected in cases:
        s, law, T, m = _control_records(cfg, alpha=0.5, in_contact=in_contact, force_axes=(0.0, 0.0, 1.0))
        s["f_meas"], s["v_d"][:3] = [0.0, 0.0, 10.0], v_d
        m.W[:, 6] = [1.0, -2.0, 10.0]  # predicts these forces whatever the motion
        step_calls.control(s, law, T, m.W, m.P)
        np.testing.assert_array_equal(s["f_hat"], [1.0, -2.0, 10.0])
        np.testing.assert_allclose(s["h_ff"], [*expected, 0, 0, 0], atol=1e-12)


def test_prediction_off_the_force_directions_is_at_most_mu_max_times_their_force():
    """Coulomb: a 30 N friction prediction under a 10 N normal force is 12 N at mu_max 1.2, the
    normal part untouched, the direction kept; with no force-controlled direction, nothing."""
    cfg = AdaptationConfig(min_updates=0, friction_max=1.2)
    for axes, f_meas, expected in [((0.0, 0.0, 1.0), [0.0, 0.0, 10.0], [7.2, -9.6, 10.0]),
                                   ((0.0, 0.0, 0.0), [0.0, 0.0, 10.0], [0.0, 0.0, 0.0])]:
        s, law, T, m = _control_records(cfg, in_contact=True, force_axes=axes)
        s["f_meas"] = f_meas
        m.W[:, 6] = [18.0, -24.0, 10.0]
        step_calls.control(s, law, T, m.W, m.P)
        np.testing.assert_allclose(s["f_hat"], expected, atol=1e-12)
    # Within the cone nothing changes: 3 N under 10 N.
    s, law, T, m = _control_records(cfg, in_contact=True, force_axes=(0.0, 0.0, 1.0))
    s["f_meas"] = [0.0, 0.0, 10.0]
    m.W[:, 6] = [0.0, -3.0, 10.0]
    step_calls.control(s, law, T, m.W, m.P)
    np.testing.assert_array_equal(s["f_hat"], [0.0, -3.0, 10.0])


def test_without_the_forward_model_nothing_is_predicted_or_fed_forward():
    cfg = AdaptationConfig(min_updates=0)
    s, law, T, m = _control_records(cfg, in_contact=True)
    s["use_fm"], s["f_hat"], s["h_ff"] = False, 1.0, 1.0
    m.W[:, 6] = 5.0
    step_calls.control(s, law, T, m.W, m.P)
    assert not s["f_hat"].any() and not s["h_ff"].any()
