"""ArmDynamics' task-space terms equal their textbook definitions (the fast paths change nothing)."""

import numpy as np
import pytest

from cc_viz import robot
from cc_viz.dynamics import ArmDynamics


def definitions(t, min_eig):
    """Lambda, Jbar, Gamma, eta from M, C, g, J, Jdot the slow, obvious way (eigenvalue cut-off)."""
    Minv = np.linalg.inv(t.M)
    w, V = np.linalg.eigh(t.J @ Minv @ t.J.T)
    Lambda = (V / np.maximum(w, min_eig)) @ V.T
    Jbar = Minv @ t.J.T @ Lambda
    return dict(Minv=Minv, Lambda=Lambda, Jbar=Jbar, Gamma=Jbar.T @ t.C @ Jbar - Lambda @ t.Jdot @ Jbar,
                eta=Jbar.T @ t.g)


def worst_relative(t, ref):
    return {k: float(np.abs(getattr(t, k) - v).max() / np.abs(v).max()) for k, v in ref.items()}


@pytest.fixture(scope="module")
def dyn():
    return ArmDynamics()


def test_terms_match_definitions_over_random_states(dyn):
    rng = np.random.default_rng(0)
    lo, hi = dyn.model.lowerPositionLimit, dyn.model.upperPositionLimit
    worst = {}
    for _ in range(200):
        q, qd = rng.uniform(lo, hi), rng.uniform(-2.0, 2.0, 7)
        t = dyn.update(q, qd)
        for name in ("M", "Minv", "Lambda"):  # exactly symmetric, as the controller assumes
            assert np.array_equal(getattr(t, name), getattr(t, name).T), name
        np.testing.assert_allclose(t.h, t.C @ qd + t.g, rtol=0, atol=1e-12)
        np.testing.assert_allclose(t.xd, t.J @ qd, rtol=0, atol=1e-12)
        for k, v in worst_relative(t, definitions(t, dyn.min_eig)).items():
            worst[k] = max(worst.get(k, 0.0), v)
    assert all(v < 1e-9 for v in worst.values()), worst


@pytest.mark.parametrize("min_eig, n_cut", [(0.02, 0), (0.05, 100)])
def test_eigenvalue_cut_off_near_singular_poses_matches_definition(min_eig, n_cut):
    """Stretched straight up, J M^-1 J^T's smallest eigenvalue is ~0.026: with min_eig 0.05 the
    cut-off bounds Lambda; with 0.02 it is inactive but trace(Lambda) ~58 > 1/min_eig, so the
    Cholesky shortcut is rejected and the eigendecomposition must give the plain inverse."""
    dyn = ArmDynamics(min_eig=min_eig)
    q_singular = np.array([0.0, 0.0, 0.0, -0.0698, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(1)
    cut = 0
    for _ in range(100):
        q = q_singular + rng.normal(0, 1e-3, 7)
        t = dyn.update(q, rng.normal(0, 0.5, 7))
        ref = definitions(t, min_eig)
        cut += np.linalg.eigvalsh(t.J @ ref["Minv"] @ t.J.T).min() < min_eig
        assert np.linalg.eigvalsh(t.Lambda).max() <= (1 + 1e-9) / min_eig
        assert all(v < 1e-9 for v in worst_relative(t, ref).values()), worst_relative(t, ref)
    assert cut == n_cut  # the samples really were (not) inside the cut-off


def test_forward_kinematics_agrees_with_update(dyn):
    q = robot.Q_READY + 0.1
    p, R = dyn.forward(q)
    t = dyn.update(q, np.zeros(7))
    np.testing.assert_allclose(p, t.p, atol=1e-15)
    np.testing.assert_allclose(R, t.R, atol=1e-15)
