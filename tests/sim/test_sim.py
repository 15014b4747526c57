"""Simulator: what the controller reads is a copy of the state, and the checks see every NaN."""

import numpy as np
import pytest

from cc_viz.model import robot
from cc_viz.model.sim import Simulator, _as_index
from cc_viz.model.truth import Truth


def test_joint_state_is_a_copy_of_the_arm_joints(table_scene):
    sim = Simulator(table_scene, robot.Q_READY)
    q, qd = Truth(sim).joint_state()
    np.testing.assert_array_equal(q, sim.data.qpos[table_scene.qpos_adr])
    np.testing.assert_array_equal(qd, sim.data.qvel[table_scene.dof_adr])
    q[:] = 9.0
    qd[:] = 9.0
    assert not np.any(sim.data.qpos == 9.0) and not np.any(sim.data.qvel == 9.0)


def test_joint_addresses_become_slices_only_when_contiguous():
    assert _as_index(np.arange(3, 10)) == slice(3, 10)
    idx = _as_index(np.array([0, 2, 3]))
    np.testing.assert_array_equal(np.arange(10)[idx], [0, 2, 3])


def test_is_finite_sees_nan_inf_and_survives_overflowing_sums(table_scene):
    sim = Simulator(table_scene, robot.Q_READY)
    assert sim.is_finite()
    for bad in (np.nan, np.inf, -np.inf):
        sim.reset(robot.Q_READY)
        sim.data.qvel[2] = bad
        assert not sim.is_finite()
    sim.reset(robot.Q_READY)
    sim.data.qvel[:2] = 1.7e308  # finite, but their sum is not
    with np.errstate(over="ignore"):
        assert sim.is_finite()


def test_same_seed_same_noise(table_scene):
    a, b = (Simulator(table_scene, robot.Q_READY, ft_noise_n=0.3, encoder_noise_rad=1e-4, seed=5) for _ in range(2))
    for _ in range(20):
        np.testing.assert_array_equal(a.measured_force(), b.measured_force())
        np.testing.assert_array_equal(a.measured_joint_angles(), b.measured_joint_angles())


def test_the_c_step_halves_are_the_bindings_step_to_the_bit(table_scene):
    # The compiled step steps MuJoCo through these: mj_step1, the control, mj_step2 from the same
    # state with the same torques must give the state mujoco.mj_step gives.
    a, b = Simulator(table_scene), Simulator(table_scene)
    fns, views = a.compiled()
    step1, step2, m, d = fns[0], fns[1], fns[5], fns[6]
    assert d == a.data._address and views[0] is a.data.qpos or np.shares_memory(views[0], a.data.qpos)
    torque = np.array([5.0, -3.0, 2.0, -4.0, 1.0, 0.5, -0.2])
    for _ in range(20):
        step1(m, d)
        a.data.ctrl[:] = torque
        step2(m, d)
        b.step(torque)
    assert a.data.time == b.data.time == pytest.approx(20 * a.dt)
    for field in ("qpos", "qvel", "qacc_warmstart", "sensordata"):
        assert np.array_equal(getattr(a.data, field), getattr(b.data, field)), field
    assert not np.array_equal(a.data.qpos, Simulator(table_scene).data.qpos)  # it did move


def test_a_mujoco_library_of_another_version_is_not_used(monkeypatch, table_scene):
    import mujoco

    from cc_viz.model import sim as sim_mod

    sim_mod._c_functions.cache_clear()
    monkeypatch.setattr(mujoco, "mj_versionString", lambda: "0.0.0")
    try:
        assert sim_mod._c_functions() is None
        with pytest.raises(RuntimeError, match="C library"):
            Simulator(table_scene).compiled()
    finally:
        monkeypatch.undo()
        sim_mod._c_functions.cache_clear()
    assert sim_mod._c_functions() is not None
