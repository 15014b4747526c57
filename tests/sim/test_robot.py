"""The Panda in both engines: Pinocchio and MuJoCo agree on the same model, scenes step cleanly."""

import mujoco
import numpy as np
from types import SimpleNamespace
import pytest

from cc_viz.model import robot, scene
from cc_viz.model.dynamics import ArmDynamics
from rig import pinocchio_terms

SCENE_FILES = sorted(p.name for p in scene.SCENES_DIR.glob("*.xml"))


def _mujoco_terms(sc, data):
    m = sc.model
    mujoco.mj_forward(m, data)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, data, jacp, jacr, sc.ee_site)
    dp, dr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacDot(m, data, dp, dr, data.site_xpos[sc.ee_site], m.site_bodyid[sc.ee_site])
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, M, data.qM) if hasattr(data, "qM") else mujoco.mj_fullM(m, data, M)
    return dict(p=data.site_xpos[sc.ee_site].copy(), R=data.site_xmat[sc.ee_site].reshape(3, 3).copy(),
                J=np.vstack([jacp, jacr]), Jdot=np.vstack([dp, dr]), M=M, h=data.qfrc_bias.copy())


def test_pinocchio_matches_mujoco_over_random_states(table_scene):
    sc, dyn = table_scene, ArmDynamics(min_eig=0.0)
    rng = np.random.default_rng(0)
    lo, hi = dyn.model.lowerPositionLimit, dyn.model.upperPositionLimit
    data = mujoco.MjData(sc.model)
    worst = {}
    for _ in range(120):
        q, qd = rng.uniform(lo, hi), rng.uniform(-2.0, 2.0, 7)
        data.qpos[sc.qpos_adr], data.qvel[sc.dof_adr] = q, qd
        mj = _mujoco_terms(sc, data)
        pt = SimpleNamespace(**pinocchio_terms(dyn, q, qd))
        Lambda_mj = np.linalg.inv(mj["J"] @ np.linalg.inv(mj["M"]) @ mj["J"].T)
        pairs = dict(p=(pt.p, mj["p"]), R=(pt.R, mj["R"]), J=(pt.J, mj["J"]), Jdot=(pt.Jdot, mj["Jdot"]),
                     M=(pt.M, mj["M"]), h=(pt.h, mj["h"]))
        for k, (a, b) in pairs.items():
            worst[k] = max(worst.get(k, 0.0), float(np.abs(a - b).max()))
        # Lambda's scale varies by orders of magnitude across poses: compare relative to its norm.
        rel = np.abs(pt.Lambda - Lambda_mj).max() / np.abs(Lambda_mj).max()
        worst["Lambda_rel"] = max(worst.get("Lambda_rel", 0.0), float(rel))
    print("worst Pinocchio-MuJoCo differences:", worst)
    assert all(v < 1e-9 for v in worst.values()), worst


def test_ee_site_is_the_pinocchio_tcp_frame(table_scene):
    data = table_scene.make_data(robot.Q_READY)
    p, R = ArmDynamics().forward(robot.Q_READY)
    np.testing.assert_allclose(data.site_xpos[table_scene.ee_site], p, atol=1e-12)
    # Tool pointing straight down in the ready pose.
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-5)


def test_motors_have_the_panda_torque_limits(table_scene):
    m = table_scene.model
    assert m.nu == 7
    np.testing.assert_array_equal(m.actuator_ctrlrange[:, 1], robot.TORQUE_LIMITS_NM)
    np.testing.assert_array_equal(m.actuator_ctrlrange[:, 0], -robot.TORQUE_LIMITS_NM)
    assert all(m.actuator_trnid[i, 0] == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, scene.ROBOT_PREFIX + n)
               for i, n in enumerate(robot.JOINT_NAMES))


def test_no_self_collision_in_random_poses(table_scene):
    sc = table_scene
    rng = np.random.default_rng(1)
    dyn = ArmDynamics()
    data = mujoco.MjData(sc.model)
    robot_geoms = set(np.flatnonzero(sc.model.geom_bodyid > 0))
    self_contacts = 0
    for _ in range(300):
        data.qpos[sc.qpos_adr] = rng.uniform(dyn.model.lowerPositionLimit, dyn.model.upperPositionLimit)
        mujoco.mj_forward(sc.model, data)
        self_contacts += sum(data.contact[i].geom1 in robot_geoms and data.contact[i].geom2 in robot_geoms
                             for i in range(data.ncon))
    assert self_contacts == 0


@pytest.mark.parametrize("env", SCENE_FILES)
@pytest.mark.parametrize("mode", ["zero_torque", "gravity_compensation"])
def test_every_scene_steps_one_second_without_warnings(env, mode):
    sc = scene.load_scene(env)
    assert sc.model.opt.timestep == 0.001
    assert sc.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert sc.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    dyn = ArmDynamics()
    data = sc.make_data()
    p0 = data.site_xpos[sc.ee_site].copy()
    for _ in range(1000):
        if mode == "gravity_compensation":
            data.ctrl[:] = pinocchio_terms(dyn, data.qpos[sc.qpos_adr], data.qvel[sc.dof_adr])["g"]
        mujoco.mj_step(sc.model, data)
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    assert np.all(np.isfinite(data.qpos))
    drift = np.linalg.norm(data.site_xpos[sc.ee_site] - p0)
    if mode == "gravity_compensation":
        assert drift < 0.01, drift  # only the URDF joint damping and the integrator act
    else:
        assert drift > 0.05, drift  # the unpowered arm falls


def test_ft_sensor_equals_contact_forces_while_pressing(table_scene):
    sc, dyn = table_scene, ArmDynamics()
    R_down = np.diag([1.0, -1.0, -1.0])
    q, err = dyn.solve_ik(np.array([0.45, 0.0, robot.TIP_RADIUS_M + 0.002]), R_down)
    assert err < 1e-6
    data = sc.make_data(q)
    push = np.array([0.0, 0.0, -10.0, 0, 0, 0])
    for _ in range(600):  # gravity compensation + a 10 N downward push, joint damping for rest
        t = pinocchio_terms(dyn, data.qpos[sc.qpos_adr], data.qvel[sc.dof_adr])
        data.ctrl[:] = t["g"] + t["J"].T @ push - 2.0 * data.qvel[sc.dof_adr]
        mujoco.mj_step(sc.model, data)
    mujoco.mj_forward(sc.model, data)  # sensor and contacts of the same state
    total = np.zeros(3)
    f6 = np.zeros(6)
    n_tool = 0
    for i in range(data.ncon):
        c = data.contact[i]
        b1, b2 = sc.model.geom_bodyid[c.geom1], sc.model.geom_bodyid[c.geom2]
        if sc.tool_body not in (b1, b2):
            continue
        n_tool += 1
        mujoco.mj_contactForce(sc.model, data, i, f6)
        f_world = c.frame.reshape(3, 3).T @ f6[:3]  # force of geom1 on geom2
        total += f_world if b2 == sc.tool_body else -f_world
    assert n_tool >= 1
    f_sensor = sc.external_force_world(data)
    print("F/T:", f_sensor, "contacts:", total)
    assert abs(f_sensor[2] - 10.0) < 1.0  # the push is held by the table
    np.testing.assert_allclose(f_sensor, total, atol=1e-6)


def test_the_panda_is_read_from_the_package_and_every_mesh_it_names_is_there():
    desc = robot.panda_description()
    assert desc.package_dir == robot.PANDA_DIR and desc.package_dir.is_relative_to(robot.pathlib.Path(robot.__file__).parents[1])
    uris = set(__import__("re").findall(r'package://[^"]+\.(?:stl|dae)', desc.urdf))
    assert len(uris) == 18  # 9 links (base, 7 arm links, hand): a collision STL and a visual .dae each
    for u in uris:
        assert (desc.package_dir / u.removeprefix(robot._PACKAGE_PREFIX)).is_file(), u
    for link in robot.LINK_NAMES:  # what the app draws
        assert desc.mesh_path(link, "visual").is_file() and desc.mesh_path(link, "collision").is_file()
    assert "Apache License" in (desc.package_dir / "LICENSE").read_text()


def test_no_file_of_an_installed_example_robot_data_is_opened(tmp_path):
    # An audit hook in a fresh process sees every file opened while both engines load the Panda
    # and the app's meshes are read: none may come from outside the package.
    import subprocess
    import sys

    code = """
import sys
opened = []
sys.addaudithook(lambda event, args: opened.append(str(args[0])) if event == "open" else None)
from cc_viz.model import robot
robot.pinocchio_model(); robot.arm_spec().compile()
for link in robot.LINK_NAMES:
    robot.panda_description().mesh_path(link, "visual").read_bytes()
bad = [p for p in opened if "example-robot-data/" in p]  # its files (a scan of every dist-info aside)
assert not bad, bad
assert any("model_data/panda/meshes/visual" in p for p in opened)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
