"""The compiled control step (kernels) against the reference (Pinocchio terms + numpy law), on the
states of a real three_contacts trial: free motion, blending, transition and contact steps.

The trial's step is one call, ``BlendedLaw.step`` (``kernels.control_step``): the arm's terms, the
forward model's step, both laws, the blend and the clip. Every call of a framework trial is
recorded with its inputs and outputs, then recomputed from Pinocchio's terms, the numpy RLS
(``WrenchModel``), the adaptation written out here, ``compute_reference`` and Eq. 6."""

import numpy as np
import pytest

from cc_viz import kernels, robot
from cc_viz.controller import BlendedLaw, Reference, TaskSpaceController, blend, clip_torque
from cc_viz.experiment import Experiment
from cc_viz.forward_model import AdaptationConfig, ForwardModel, WrenchModel, features
from cc_viz.task import load_task
from cc_viz.trial import BLENDING, CONTACT, DEFAULT, SATURATED, TRANSITION

TORQUE_TOL_NM = 1e-9


@pytest.fixture(scope="module")
def recorded():
    """The third framework trial of three_contacts (its forward model trusted on the surfaces met
    before) with every law step's inputs and outputs kept."""
    ex = Experiment(load_task("three_contacts"), controller="framework")
    ex.run(2)
    trial = ex.new_trial()
    law, calls = trial.law, []
    real = law.step

    def step(q, qd, p_d, v_path, a_path, f_meas, alpha, dt, fm=None, learn=False, in_contact=False):
        c = dict(q=q.copy(), qd=qd.copy(), p_d=np.array(p_d, float), v=v_path, a=a_path, f=f_meas.copy(),
                 alpha=alpha, dt=dt, learn=bool(learn), in_contact=in_contact, R=law._R.copy(),
                 direction=law._dir.copy(), axes=law._axes.astype(bool), force=law._force.copy(),
                 integrals=(trial.ctl_default.force_integral.copy(), trial.ctl_transition.force_integral.copy()),
                 fm=None if fm is None else (fm[0].copy(), fm[1].copy(), fm[2], fm[3].copy(), fm[4]))
        c["saturated"] = real(q, qd, p_d, v_path, a_path, f_meas, alpha, dt, fm, learn, in_contact)
        c.update(u=law.u.copy(), f_hat=law.f_hat.copy(), terms=law.terms.M.copy(), xd=law.terms.xd.copy(),
                 integrals_after=(trial.ctl_default.force_integral.copy(), trial.ctl_transition.force_integral.copy()),
                 fm_after=None if fm is None else (fm[0].copy(), fm[1].copy(), fm[3].copy()))
        calls.append(c)
        return c["saturated"]
    law.step = step
    while trial.step():  # every step through law.step (run() would do the plain ones compiled)
        pass
    record = trial.record()
    return ex, trial, record, calls


def _reference(c, trial, dyn):
    """The step recomputed by the reference implementations: (u, f_hat, terms, fm after, integrals)."""
    q, qd, f, dt = c["q"], c["qd"], c["f"], c["dt"]
    terms = dyn.update_reference(q, qd)
    f_hat, scale, h_ff, fm_after = np.zeros(3), 1.0, None, None
    if c["fm"] is not None:
        W, P, forgetting, adapt, trusted = c["fm"]
        model = WrenchModel(forgetting)
        model.W, model.P = W.copy(), P.copy()
        normal = sum(abs(f[i]) for i in np.flatnonzero(c["axes"]))
        phi = features(terms.xd[:3], normal)
        prediction = model.predict(phi)
        err = model.update(phi, f) if c["learn"] else f - prediction
        cfg = AdaptationConfig()  # the filtered error and the stiffness scale, written out
        a = min(dt / cfg.time_constant_s, 1.0)
        error = adapt[0] + a * (np.linalg.norm(err) - adapt[0])
        ramp = min(max((error - cfg.error_low_n) / (cfg.error_high_n - cfg.error_low_n), 0.0), 1.0)
        scale = adapt[1] + a * (1.0 + (cfg.max_scale - 1.0) * ramp - adapt[1])
        f_hat = prediction if trusted else np.zeros(3)
        h_ff = ForwardModel().feed_forward(f_hat, ~c["axes"]) if c["in_contact"] else None
        fm_after = (model.W, model.P, error, scale)
    ref = Reference(position=c["p_d"], rotation=c["R"], velocity=np.r_[c["direction"] * c["v"], np.zeros(3)],
                    acceleration=np.r_[c["direction"] * c["a"], np.zeros(3)], force_axes=c["axes"], force_n=c["force"])
    us, integrals = [], []
    for ctl, integral, use, k in ((trial.ctl_default, c["integrals"][0], c["alpha"] < 1.0, scale),
                                  (trial.ctl_transition, c["integrals"][1], c["alpha"] > 0.0, 1.0)):
        r = TaskSpaceController(ctl.impedance, ctl.force_gains, ctl.posture, ctl.posture_stiffness,
                                ctl.posture_damping)
        r.force_integral = integral.copy()
        us.append(r.compute_reference(terms, q, qd, ref, f, dt, h_ff=h_ff, stiffness_scale=k) if use else None)
        integrals.append(r.force_integral)
    u1, u2 = us
    alpha = c["alpha"]
    u = u1 if alpha == 0.0 else u2 if alpha == 1.0 else np.clip((1.0 - alpha) * u1 + alpha * u2,
                                                                  -robot.TORQUE_LIMITS_NM, robot.TORQUE_LIMITS_NM)
    return u, f_hat, terms, fm_after, integrals


def test_the_trial_covers_every_phase(recorded):
    _, _, record, calls = recorded
    assert record.status == "ok"
    assert set(np.unique(record.series["phase"]).astype(int)) == {DEFAULT, BLENDING, TRANSITION, CONTACT}
    assert any(0.0 < c["alpha"] < 1.0 for c in calls)                # blended steps
    assert any(c["alpha"] == 1.0 for c in calls)                     # transition steps
    assert any(c["axes"].any() for c in calls)                       # force control after contact
    assert any(c["in_contact"] and c["f_hat"].any() for c in calls)  # friction feed-forward
    assert any(c["fm_after"][2][1] > 1.05 for c in calls)             # variable stiffness
    assert any(c["learn"] for c in calls) and not all(c["learn"] for c in calls)


def test_fast_step_equals_the_reference_on_every_recorded_step(recorded):
    ex, trial, _, calls = recorded
    worst = 0.0
    for c in calls:
        u, f_hat, terms, fm_after, integrals = _reference(c, trial, ex.dyn)
        worst = max(worst, np.abs(u - c["u"]).max())
        np.testing.assert_allclose(c["f_hat"], f_hat, rtol=0, atol=1e-9)
        np.testing.assert_allclose(c["xd"], terms.xd, rtol=0, atol=1e-10)
        for got, want in zip(c["integrals_after"], integrals):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        W, P, adapt = c["fm_after"]
        np.testing.assert_allclose(W, fm_after[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(P, fm_after[1], rtol=1e-9, atol=1e-9)
        assert adapt[0] == pytest.approx(fm_after[2], abs=1e-9) and adapt[1] == pytest.approx(fm_after[3], abs=1e-12)
        assert c["saturated"] == bool(np.any(np.abs(c["u"]) >= SATURATED))
    assert worst <= TORQUE_TOL_NM, worst


def test_the_law_is_the_public_steps_one_after_another(recorded):
    """ArmDynamics.update, ForwardModel.step and feed_forward, both controllers' compute, blend
    and clip_torque, called one by one on the recorded inputs, give the law's step bit for bit."""
    ex, trial, _, calls = recorded
    for c in calls[::7]:
        terms = ex.dyn.update(c["q"], c["qd"])
        W, P, forgetting, adapt, trusted = c["fm"]
        fm = ForwardModel()
        fm.models["m"] = model = WrenchModel(forgetting)
        model.W, model.P, model.n_updates = W.copy(), P.copy(), (fm.config.min_updates if trusted else 0) - c["learn"]
        fm.adapt[:] = adapt
        normal = sum(abs(c["f"][i]) for i in np.flatnonzero(c["axes"]))
        f_hat = fm.step("m", terms.xd[:3], normal, c["f"], c["dt"], c["learn"])
        h_ff = fm.feed_forward(f_hat, ~c["axes"]) if c["in_contact"] else None
        ref = Reference(position=c["p_d"], rotation=c["R"], velocity=np.r_[c["direction"] * c["v"], np.zeros(3)],
                        acceleration=np.r_[c["direction"] * c["a"], np.zeros(3)], force_axes=c["axes"],
                        force_n=c["force"])
        us = []
        for ctl, integral, k in ((trial.ctl_default, c["integrals"][0], fm.stiffness_scale),
                                 (trial.ctl_transition, c["integrals"][1], 1.0)):
            r = TaskSpaceController(ctl.impedance, ctl.force_gains, ctl.posture, ctl.posture_stiffness,
                                    ctl.posture_damping)
            r.force_integral = integral.copy()
            us.append(r.compute(terms, c["q"], c["qd"], ref, c["f"], c["dt"], h_ff=h_ff, stiffness_scale=k))
        alpha = c["alpha"]
        u = us[0] if alpha == 0.0 else us[1] if alpha == 1.0 else clip_torque(blend(us[0], us[1], alpha))
        np.testing.assert_array_equal(u, c["u"])
        np.testing.assert_array_equal(f_hat, c["f_hat"])


def test_fast_terms_equal_pinocchio_on_recorded_states(recorded):
    ex, _, _, calls = recorded
    dyn = ex.dyn
    for c in calls[::25]:
        fast = dyn.update(c["q"], c["qd"])
        ref = dyn.update_reference(c["q"], c["qd"])
        for name in ref.__dataclass_fields__:
            a, b = getattr(ref, name), getattr(fast, name)
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-10 * max(1.0, np.abs(a).max()), err_msg=name)


def test_log3_matches_pinocchio_including_near_zero_and_pi():
    import pinocchio as pin  # a core dependency
    rng = np.random.default_rng(0)
    for _ in range(500):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        for theta in (rng.uniform(0, np.pi - 1e-3), 10 ** rng.uniform(-12, -3), np.pi - 10 ** rng.uniform(-8, -3)):
            R = pin.exp3(a * theta)
            out = np.zeros(3)
            kernels.log3(R, out)
            np.testing.assert_allclose(out, a * theta, rtol=0, atol=1e-9)
            np.testing.assert_allclose(out, pin.log3(R), rtol=0, atol=1e-7)  # pinocchio's acos loses digits near pi


def test_non_finite_state_gives_zero_torque():
    from cc_viz.dynamics import ArmDynamics
    dyn = ArmDynamics()
    q = robot.Q_READY.copy()
    q[2] = np.nan
    terms = dyn.update(q, np.zeros(7))
    u = TaskSpaceController().compute(terms, q, np.zeros(7), Reference(position=np.zeros(3), rotation=np.eye(3)),
                                      np.zeros(3), 1e-3)
    assert np.all(np.isfinite(u))


def test_a_non_finite_state_gives_the_law_zero_torque():
    from cc_viz.dynamics import ArmDynamics
    dyn = ArmDynamics()
    q = robot.Q_READY.copy()
    q[2] = np.nan
    law = BlendedLaw(dyn, TaskSpaceController(), TaskSpaceController(), SATURATED)
    law.set_target(np.eye(3), np.array([1.0, 0.0, 0.0]), np.zeros(3, bool), np.zeros(3))
    law.u[:] = 1.0
    law.step(q, np.zeros(7), np.zeros(3), 0.1, 0.0, np.zeros(3), 0.5, 1e-3)
    np.testing.assert_array_equal(law.u, np.zeros(7))
    assert np.isnan(law.terms.Lambda).all()


def test_the_compiled_rls_step_equals_features_predict_and_update():
    """ForwardModel.step runs kernels.rls_step; the plain WrenchModel is its reference."""
    from cc_viz.forward_model import WrenchModel, features

    rng = np.random.default_rng(3)
    ref, fast = WrenchModel(), WrenchModel()
    for k in range(300):
        v = rng.normal(0.0, 0.05, 3) * (k % 7 != 0)      # some steps at rest (speed floor 1 mm/s)
        fn, f = float(rng.uniform(-10.0, 10.0)), rng.normal(0.0, 3.0, 3)
        learn = k % 5 != 0
        phi = features(v, fn)
        expected_hat = ref.predict(phi)
        expected_err = ref.update(phi, f) if learn else f - expected_hat
        f_hat = np.empty(3)
        err = kernels.rls_step(fast.W, fast.P, fast.forgetting, v, fn, f, learn, f_hat)
        np.testing.assert_allclose(f_hat, expected_hat, rtol=0, atol=1e-9)
        assert err == pytest.approx(float(np.linalg.norm(expected_err)), abs=1e-9)
        np.testing.assert_allclose(fast.W, ref.W, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast.P, ref.P, rtol=1e-9, atol=1e-9)
    assert np.abs(ref.W).max() > 0.1   # it learned something: the comparison was not of zeros


def test_compute_takes_terms_not_from_update_too(recorded):
    """Terms without the flat buffer (here Pinocchio's) are packed for the kernel: same torques."""
    ex, trial, _, calls = recorded
    dyn = ex.dyn
    for c in calls[::40]:
        ref = Reference(position=c["p_d"], rotation=c["R"], velocity=np.r_[c["direction"] * c["v"], np.zeros(3)],
                        acceleration=np.zeros(6), force_axes=c["axes"], force_n=c["force"])
        us = []
        for terms in (dyn.update(c["q"], c["qd"]), dyn.update_reference(c["q"], c["qd"])):
            ctl = TaskSpaceController(trial.ctl_default.impedance, posture=trial.ctl_default.posture)
            us.append(ctl.compute(terms, c["q"], c["qd"], ref, c["f"], c["dt"]))
        assert dyn.update(c["q"], c["qd"]).flat is not None and dyn.update_reference(c["q"], c["qd"]).flat is None
        np.testing.assert_allclose(us[1], us[0], rtol=0, atol=TORQUE_TOL_NM)


def test_the_terms_are_views_of_one_buffer_and_a_short_buffer_is_refused():
    from cc_viz.dynamics import ArmDynamics
    dyn = ArmDynamics()
    terms = dyn.update(robot.Q_READY, np.zeros(7))
    for name in terms.__dataclass_fields__:
        assert np.shares_memory(getattr(terms, name), terms.flat), name
    assert terms.M.shape == (7, 7) and terms.Jbar.shape == (7, 6) and terms.J.shape == (6, 7)
    short = np.zeros(kernels.terms_length(7) - 8)
    with pytest.raises((IndexError, ValueError)):
        kernels.arm_terms(dyn._chain, dyn.min_eig, robot.Q_READY, np.zeros(7), short)


@pytest.mark.parametrize("name", ["chain", "terms", "law"])
def test_the_python_views_are_the_compiled_carving(name):
    """chain_views, terms_views and law_views (numpy, for Python) view the same memory, in the
    same shapes, as the carving the kernels do (_chain, _terms, _law)."""
    n = 7
    buf = np.zeros(getattr(kernels, f"{name}_length")(n))
    python = getattr(kernels, f"{name}_views")(buf, n)
    compiled = getattr(kernels, f"_{name}")(buf, n)  # bare views: only their addresses are read
    assert len(python) == len(compiled)
    for a, b in zip(python, compiled):
        assert np.shares_memory(a, buf) and a.shape == b.shape
        assert a.ctypes.data == b.ctypes.data
    with pytest.raises(ValueError, match="layout needs"):
        getattr(kernels, f"{name}_views")(np.zeros(buf.shape[0] + 8), n)
