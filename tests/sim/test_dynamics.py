"""The arm's terms the compiled step takes from MuJoCo (mj_step1, mj_jacSite, mj_jacDot, mj_solveM)
equal Pinocchio's algorithms and the textbook definitions (tests/rig.py), over random states,
near singular poses and on the states of a real trial."""

import numpy as np
import pytest

from cc_viz.control import kernels
from cc_viz.learning.experiment import Experiment
from cc_viz.model import robot
from cc_viz.model.dynamics import ArmDynamics
from cc_viz.model.sim import Simulator
from cc_viz.task.load import load_task, task_from_dict
from rig import mujoco_terms, pinocchio_terms, reference_law
import step_calls

NAMES = ("p", "R", "J", "Jdot", "Lambda", "Jbar", "xd", "bias")


def worst_relative(t, ref):
    return {k: float(np.abs(t[k] - ref[k]).max() / max(np.abs(ref[k]).max(), 1e-12)) for k in NAMES}


@pytest.fixture(scope="module")
def dyn():
    return ArmDynamics()


def test_terms_equal_pinocchio_over_random_states(table_scene, dyn):
    rng = np.random.default_rng(0)
    lo, hi = dyn.model.lowerPositionLimit, dyn.model.upperPositionLimit
    sim = Simulator(table_scene, robot.Q_READY)
    worst = {}
    for _ in range(200):
        q, qd = rng.uniform(lo, hi), rng.uniform(-2.0, 2.0, 7)
        t = mujoco_terms(sim, q, qd, dyn.min_eig)
        assert t["ok"]
        assert np.array_equal(t["Lambda"], t["Lambda"].T)  # exactly symmetric, as the law assumes
        for k, v in worst_relative(t, pinocchio_terms(dyn, q, qd)).items():
            worst[k] = max(worst.get(k, 0.0), v)
    print("worst relative difference, MuJoCo's terms vs Pinocchio's:", worst)
    assert all(v < 1e-9 for v in worst.values()), worst


@pytest.mark.parametrize("min_eig, n_cut", [(0.02, 0), (0.05, 100)])
def test_eigenvalue_cut_off_near_singular_poses_matches_definition(table_scene, min_eig, n_cut):
    """Stretched straight up, J M^-1 J^T's smallest eigenvalue is ~0.026: with min_eig 0.05 the
    cut-off bounds Lambda; with 0.02 it is inactive but trace(Lambda) ~58 > 1/min_eig, so the
    Cholesky shortcut is rejected and the eigendecomposition must give the plain inverse."""
    dyn = ArmDynamics(min_eig=min_eig)
    sim = Simulator(table_scene, robot.Q_READY)
    q_singular = np.array([0.0, 0.0, 0.0, -0.0698, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(1)
    cut = 0
    for _ in range(100):
        q, qd = q_singular + rng.normal(0, 1e-3, 7), rng.normal(0, 0.5, 7)
        t, ref = mujoco_terms(sim, q, qd, min_eig), pinocchio_terms(dyn, q, qd)
        cut += np.linalg.eigvalsh(ref["J"] @ np.linalg.inv(ref["M"]) @ ref["J"].T).min() < min_eig
        assert np.linalg.eigvalsh(t["Lambda"]).max() <= (1 + 1e-9) / min_eig
        assert all(v < 1e-8 for v in worst_relative(t, ref).values()), worst_relative(t, ref)
    assert cut == n_cut  # the samples really were (not) inside the cut-off


def test_non_finite_terms_are_reported_not_used(table_scene):
    """(MuJoCo's mj_step1 resets a non-finite state itself, with a warning; the trial's joint check
    aborts before it.) Non-finite Jacobians make ``task_space`` report failure."""
    sim = Simulator(table_scene, robot.Q_READY)
    t = mujoco_terms(sim, robot.Q_READY, np.zeros(7))
    T = np.zeros(1, kernels.TERMS)[0]
    for k in kernels.TERMS.names:
        T[k] = t[k]
    assert step_calls.task_space(T, np.zeros(7), 1e-3)
    T["J"][0, 3] = np.nan
    assert not step_calls.task_space(T, np.zeros(7), 1e-3)


@pytest.mark.parametrize("task, before, kinds", [
    ("three_contacts", 2, {"blend", "alpha 1", "alpha 0", "force", "motion", "h_ff", "no h_ff"}),
    ("lift_and_retouch", 1, {"fading", "force", "motion"})])
def test_a_trials_terms_and_torques_equal_the_references_on_every_step(dyn, task, before, kinds):
    """A framework trial after ``before`` others, one step a call: after each step the terms it
    used equal Pinocchio's at its state, and its torques equal the reference law's (both laws at
    the step's reference, blended by alpha, Eq. 6). three_contacts' third trial has blending,
    transition, contact, force control, the forward model's feed-forward and stiffness in use;
    lift_and_retouch's second the lift-off, where the released contact's force law fades out."""
    d = load_task(task).to_dict()
    d["noise"]["encoder_rad"] = 0.0  # the terms at the state (the encoders' reading: test_trial)
    ex = Experiment(task_from_dict(d), controller="framework")
    ex.run(before)
    trial = ex.new_trial()
    s, worst_terms, worst_u, seen, skipped = trial.s, 0.0, 0.0, set(), 0
    while True:
        integrals = trial.law["integral"].copy()
        target = (s["frame"].copy(), s["force_n"].copy(), np.where(s["fade"] != 0, -1.0, s["force_axes"]))
        if not trial.step():
            break
        if not all(np.array_equal(a, b) for a, b in
                   zip(target, (s["frame"], s["force_n"], np.where(s["fade"] != 0, -1.0, s["force_axes"])))):
            skipped += 1  # a contact made or released in the step: Python changed the law's target after it ran
            continue
        q, qd, alpha = s["q"].copy(), s["qd"].copy(), float(s["alpha"])
        T = {k: trial.terms[0][k] for k in kernels.TERMS.names}
        ref = pinocchio_terms(dyn, q, qd)
        worst_terms = max(worst_terms, max(worst_relative(T, ref).values()))
        us = []
        for i, (scale, use) in enumerate(((float(s["scale"]) if s["use_fm"] else 1.0, alpha < 1.0), (1.0, alpha > 0.0))):
            L = trial.law[i].copy()
            L["integral"] = integrals[i]
            us.append(reference_law(L, s, ref, scale)[0] if use else np.zeros(7))
        u = (1 - alpha) * us[0] + alpha * us[1]
        worst_u = max(worst_u, float(np.abs(u - s["u"]).max()))
        seen |= {("blend" if 0 < alpha < 1 else "alpha 1" if alpha == 1 else "alpha 0"),
                 "force" if s["force_axes"].any() else "motion", "h_ff" if s["h_ff"].any() else "no h_ff"}
        if ((s["fade"] != 0) & (s["force_axes"] > 0) & (s["force_axes"] < 1)).any():
            seen.add("fading")
    record = trial.record()
    print(f"worst relative term difference {worst_terms:.2e}, worst torque difference {worst_u:.2e} Nm")
    assert record.status == "ok"
    # each contact made and then pressed on, and a segment's start (its force target, releases)
    assert skipped <= 2 * len(record.contacts) + len(trial.segments), skipped
    assert kinds <= seen, seen
    assert worst_terms < 1e-9
    assert worst_u < 1e-7
