"""SceneView and overlays against a live in-process viser server (no browser)."""

import socket

import mujoco
import numpy as np
import pytest
import viser
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from cc_viz.model import robot
from cc_viz.model.scene import ROBOT_PREFIX
from cc_viz.viz import overlays, trace_overlays
from cc_viz.viz.scene_view import SceneView, _rpy_to_matrix, link_meshes


@pytest.fixture
def server():
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def _node_names(server: viser.ViserServer) -> set[str]:
    # viser keeps no public registry of scene nodes; its private one tells what was really added.
    return set(server.scene._handle_from_node_name)


@pytest.mark.parametrize("scene_fixture", ["table_scene", "three_scene"])
@pytest.mark.parametrize("low_poly", [True, False])
def test_a_node_for_every_robot_body_and_env_geom(server, request, scene_fixture, low_poly):
    sc = request.getfixturevalue(scene_fixture)
    model = sc.model
    view = SceneView(server, sc, low_poly=low_poly)
    names = _node_names(server)

    robot_bodies = [model.body(b).name for b in range(model.nbody) if model.body(b).name.startswith(ROBOT_PREFIX)]
    assert sorted(view.body_nodes) == sorted(robot_bodies)
    for body in robot_bodies:
        link = body[len(ROBOT_PREFIX):]
        node = f"/robot/{link}"
        assert view.body_nodes[body].name == node and node in names
        children = [n for n in names if n.startswith(node + "/")]
        if link in robot.LINK_NAMES:  # every URDF link with a mesh has it drawn
            assert children, f"{node} has no mesh"
    for geom in ("tool_rod", robot.TIP_GEOM):
        assert f"/robot/{robot.TOOL_BODY}/{geom}" in names

    assert sc.env_geoms and set(sc.env_geoms) <= set(view.env_nodes)
    for name, g in sc.env_geoms.items():
        h = view.env_nodes[name]
        assert h.name == f"/env/{name}" and h.name in names
        np.testing.assert_allclose(h.position, model.geom_pos[g], atol=1e-6)
        np.testing.assert_allclose(h.wxyz, model.geom_quat[g], atol=1e-6)


def test_update_poses_the_links_from_mujoco(server, three_scene):
    sc = three_scene
    view = SceneView(server, sc, low_poly=True)
    data = sc.make_data()
    q = robot.Q_READY + np.array([0.7, -0.3, 0.4, 0.5, -0.6, 0.2, 0.9])
    data.qpos[sc.qpos_adr] = q
    mujoco.mj_forward(sc.model, data)
    with server.atomic():
        view.update(data)
    moved = 0
    for body, h in view.body_nodes.items():
        b = mujoco.mj_name2id(sc.model, mujoco.mjtObj.mjOBJ_BODY, body)
        np.testing.assert_allclose(h.position, data.xpos[b], atol=1e-6)
        np.testing.assert_allclose(h.wxyz, data.xquat[b], atol=1e-6)
        moved += not np.allclose(data.xpos[b], sc.make_data().xpos[b], atol=1e-3)
    assert moved >= 8  # everything past joint 1's axis really moved

    view.remove()
    assert not any(n.startswith(("/robot/", "/env/")) for n in _node_names(server))


def test_urdf_rpy_is_fixed_axis_xyz():
    rpy = np.array([0.3, -0.7, 1.1])
    np.testing.assert_allclose(_rpy_to_matrix(rpy), Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-12)


def test_low_poly_meshes_coincide_with_mujoco_collision_meshes(three_scene):
    """The STLs placed by the URDF origin in the body frame == MuJoCo's compiled collision mesh."""
    model = three_scene.model
    for link in robot.LINK_NAMES:
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROBOT_PREFIX + link)
        (g,) = [g for g in range(model.body_geomadr[b], model.body_geomadr[b] + model.body_geomnum[b])
                if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
        mid = model.geom_dataid[g]
        v = model.mesh_vert[model.mesh_vertadr[mid]:model.mesh_vertadr[mid] + model.mesh_vertnum[mid]]
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, model.geom_quat[g])
        v_body = v @ R.reshape(3, 3).T + model.geom_pos[g]
        (part,) = link_meshes(link, low_poly=True)
        dist, _ = cKDTree(part.vertices).query(v_body)
        assert dist.max() < 1e-5, f"{link}: collision mesh off by {dist.max():.2e} m"
        # The visual mesh spans the same box to within a few millimetres.
        vis = np.concatenate([p.vertices for p in link_meshes(link)])
        np.testing.assert_allclose(vis.min(0), v_body.min(0), atol=6e-3, err_msg=link)
        np.testing.assert_allclose(vis.max(0), v_body.max(0), atol=6e-3, err_msg=link)


def test_belief_overlay_scale_is_the_semi_axes(server):
    belief = overlays.BeliefOverlay(server, "/beliefs/c0", (200, 60, 40))
    belief.set(np.array([0.5, 0.0, 0.1]), np.array([0.03, 0.05, 0.01]), np.array([1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(belief.ellipsoid.scale, (0.03, 0.05, 0.01))
    np.testing.assert_allclose(belief.ellipsoid.position, (0.5, 0.0, 0.1))
    np.testing.assert_allclose(belief.mean.position, (0.5, 0.0, 0.1))
    assert belief.ellipsoid.opacity == pytest.approx(0.3)

    # From a covariance: R diag(a^2) R^T == lambda * Sigma.
    A = np.array([[2.0, 0.3, 0.1], [0.3, 1.0, -0.2], [0.1, -0.2, 0.5]]) * 1e-3
    lam = 7.815
    belief.set_from_covariance(np.zeros(3), A, lam)
    a = np.asarray(belief.ellipsoid.scale)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(belief.ellipsoid.wxyz, dtype=float))
    R = R.reshape(3, 3)
    np.testing.assert_allclose(R @ np.diag(a**2) @ R.T, lam * A, atol=1e-12)

    belief.add_true_point([0.5, 0.0, 0.0])
    belief.add_true_point([0.51, 0.01, 0.0])
    assert belief.true_points.shape == (2, 3)
    belief.clear_true_points()
    assert belief.true_points.shape == (0, 3)
    belief.visible = False
    assert not belief.visible


def test_path_overlay_highlights_the_inside_part(server):
    path = overlays.PathOverlay(server, "/path")
    pts = np.linspace([0.4, 0.0, 0.3], [0.6, 0.0, 0.0], 31)
    inside = pts[:, 2] <= 0.1
    path.set_path(pts, [inside, np.zeros(31, bool)], [(255, 0, 0), (0, 0, 255)], [pts[np.argmax(inside)], None])
    assert path.path.points.shape == (30, 2, 3)
    n_inside = int(inside.sum())
    assert path.inside[0].points.shape == (n_inside, 2, 3)  # plus the segment that crosses in
    assert path.inside[0].thickness > path.path.thickness
    np.testing.assert_allclose(path.markers[0].position, pts[np.argmax(inside)], atol=1e-6)
    assert path.markers[1] is None and not path.inside[1].visible
    with pytest.raises(ValueError):
        path.set_path(pts, [inside], [(255, 0, 0), (0, 0, 255)])


def test_trace_overlay_buffers_and_stays_bounded(server):
    trace = trace_overlays.TraceOverlay(server, "/trace", max_points=50, flush_every=10)
    for i in range(9):
        trace.append(np.array([i, 0.0, 0.0]), 0)
    assert trace.handle.points.shape == (0, 2, 3)  # nothing pushed yet
    trace.append(np.array([9.0, 0.0, 0.0]), 3)
    assert trace.handle.points.shape == (9, 2, 3)
    np.testing.assert_array_equal(trace.handle.colors[-1, 0], trace_overlays.PHASE_COLORS[3])
    np.testing.assert_array_equal(trace.handle.colors[0, 0], trace_overlays.PHASE_COLORS[0])
    for i in range(10, 200):
        trace.append(np.array([i, 0.0, 0.0]), i % 4)
    trace.flush()
    assert len(trace) <= 50
    np.testing.assert_array_equal(trace.points[-1], (199.0, 0.0, 0.0))  # newest kept, oldest dropped
    assert np.all(np.diff(trace.points[:, 0]) == 1.0)
    trace.clear()
    assert len(trace) == 0 and not trace.handle.visible


def test_stopping_the_server_frees_its_port(three_scene):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    SceneView(server, three_scene, low_poly=True)
    port = server.get_port()
    server.stop()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", port))
