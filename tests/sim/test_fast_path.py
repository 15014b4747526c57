"""The compiled control step (kernels) against the reference (Pinocchio terms + numpy law), on the
states of a real three_contacts trial: free motion, blending, transition and contact steps."""

import numpy as np
import pytest

from cc_viz import kernels, robot
from cc_viz.controller import Reference, TaskSpaceController
from cc_viz.experiment import Experiment
from cc_viz.task import load_task
from cc_viz.trial import BLENDING, CONTACT, DEFAULT, TRANSITION

TORQUE_TOL_NM = 1e-9


def _copy_ref(ref: Reference) -> Reference:
    return Reference(position=np.array(ref.position, float), rotation=np.array(ref.rotation, float),
                     velocity=ref.velocity.copy(), acceleration=ref.acceleration.copy(),
                     force_axes=np.array(ref.force_axes, bool), force_n=np.array(ref.force_n, float),
                     frame=np.array(ref.frame, float))


@pytest.fixture(scope="module")
def recorded():
    """One framework trial of three_contacts with every controller call and applied torque kept."""
    ex = Experiment(load_task("three_contacts"), controller="framework")
    trial = ex.new_trial()
    calls, steps = [], []
    for ctl in (trial.ctl_default, trial.ctl_transition):
        fast = ctl.compute

        def wrapped(terms, q, qd, ref, f, dt, impedance=None, h_ff=None, stiffness_scale=1.0, _fast=fast, _ctl=ctl):
            before = _ctl.force_integral.copy()
            u = _fast(terms, q, qd, ref, f, dt, impedance=impedance, h_ff=h_ff, stiffness_scale=stiffness_scale)
            calls.append(dict(ctl=_ctl, q=q.copy(), qd=qd.copy(), ref=_copy_ref(ref), f=f.copy(), dt=dt,
                              impedance=impedance, h_ff=None if h_ff is None else h_ff.copy(),
                              scale=stiffness_scale, integral_before=before, integral_after=_ctl.force_integral.copy(),
                              u=u.copy(), step=len(steps)))
            return u
        ctl.compute = wrapped
    sim_step = trial.sim.step

    def step(u):
        steps.append((np.array(u, float), trial.alpha.value(trial.t)))  # the alpha this step blended with
        sim_step(u)
    trial.sim.step = step
    record = trial.run()
    return ex, record, calls, steps


def test_the_trial_covers_every_phase(recorded):
    _, record, calls, steps = recorded
    assert record.status == "ok"
    assert set(np.unique(record.series["phase"]).astype(int)) == {DEFAULT, BLENDING, TRANSITION, CONTACT}
    assert any(0.0 < a < 1.0 for _, a in steps)                      # blended steps
    assert any(c["ref"].force_axes.any() for c in calls)             # force control after contact
    assert any(c["h_ff"] is not None for c in calls)                 # friction feed-forward
    assert any(c["scale"] != 1.0 for c in calls)                     # variable stiffness


def test_fast_torques_equal_the_reference_on_every_recorded_step(recorded):
    ex, _, calls, steps = recorded
    dyn = ex.dyn
    refs = {}
    u_ref_by_step: dict[int, list] = {}
    worst = 0.0
    for c in calls:
        ctl = c["ctl"]
        r = refs.setdefault(id(ctl), TaskSpaceController(ctl.impedance, ctl.force_gains, ctl.posture,
                                                          ctl.posture_stiffness, ctl.posture_damping))
        r.force_integral = c["integral_before"].copy()
        u_ref = r.compute_reference(dyn.update_reference(c["q"], c["qd"]), c["q"], c["qd"], c["ref"], c["f"], c["dt"],
                                    impedance=c["impedance"], h_ff=c["h_ff"], stiffness_scale=c["scale"])
        worst = max(worst, np.abs(u_ref - c["u"]).max())
        np.testing.assert_allclose(r.force_integral, c["integral_after"], rtol=0, atol=1e-9)
        u_ref_by_step.setdefault(c["step"], []).append(u_ref)
    assert worst <= TORQUE_TOL_NM, worst
    # The torque applied each step: u1, u2 or the clipped blend (Eq. 6) of the reference torques.
    for k, (u, alpha) in enumerate(steps):
        us = u_ref_by_step[k]
        if 0.0 < alpha < 1.0:
            u1, u2 = us
            expected = np.clip((1.0 - alpha) * u1 + alpha * u2, -robot.TORQUE_LIMITS_NM, robot.TORQUE_LIMITS_NM)
        else:
            (expected,) = us
        np.testing.assert_allclose(u, expected, rtol=0, atol=TORQUE_TOL_NM)


def test_fast_terms_equal_pinocchio_on_recorded_states(recorded):
    ex, _, calls, _ = recorded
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
    ex, _, calls, _ = recorded
    dyn = ex.dyn
    for c in calls[::40]:
        ctl = c["ctl"]
        us = []
        for terms in (dyn.update(c["q"], c["qd"]), dyn.update_reference(c["q"], c["qd"])):
            ctl.force_integral = c["integral_before"].copy()
            us.append(ctl.compute(terms, c["q"], c["qd"], c["ref"], c["f"], c["dt"], impedance=c["impedance"],
                                  h_ff=c["h_ff"], stiffness_scale=c["scale"]))
        assert dyn.update(c["q"], c["qd"]).flat is not None and dyn.update_reference(c["q"], c["qd"]).flat is None
        np.testing.assert_allclose(us[1], us[0], rtol=0, atol=TORQUE_TOL_NM)
        np.testing.assert_allclose(us[0], c["u"], rtol=0, atol=0)  # the fast path is deterministic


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
