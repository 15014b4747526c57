"""A contact's default normal is the face of its surface that the approach enters first
(``Scene.face_normal``), not the face most against the motion: an oblique approach onto a table
moving more sideways than down still meets the table's top."""

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cc_viz.model import scene as scene_mod

TIP_RADIUS_M = 0.015


def test_an_oblique_approach_meets_the_tables_top(table_scene):
    # moves 10 cm along -x, 8 along -y and 8.5 down: the old rule (argmax of |motion|) gave +x
    n = table_scene.face_normal("table", [0.45, 0.18, 0.08], [0.35, 0.10, -0.005])
    np.testing.assert_allclose(n, [0.0, 0.0, 1.0], atol=1e-12)
    # straight down, and a wall met sideways, as before
    np.testing.assert_allclose(table_scene.face_normal("table", [0.4, 0.0, 0.2], [0.4, 0.0, -0.01]), [0, 0, 1], atol=1e-12)


def test_a_motion_that_never_reaches_the_box_gets_the_face_most_against_it(table_scene):
    # stops 5 cm above the table: the entry is unknown, so the face most against the motion
    n = table_scene.face_normal("table", [0.45, 0.18, 0.08], [0.35, 0.10, 0.05])
    np.testing.assert_allclose(n, [1.0, 0.0, 0.0], atol=1e-12)
    assert table_scene.face_normal("no such geom", [0, 0, 0.1], [0, 0, 0]) is None


def _box_scene(tmp_path, euler_deg):
    xml = (f'<mujoco><worldbody><frame name="robot_base" pos="0 0 0"/>'
           f'<geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02"/>'
           f'<geom name="box" type="box" pos="0.5 0.0 0.1" euler="{euler_deg[0]} {euler_deg[1]} {euler_deg[2]}"'
           f' size="0.08 0.05 0.03"/></worldbody></mujoco>')
    path = tmp_path / "box.xml"
    path.write_text(xml)
    return scene_mod.load_scene(path, ("box",))


@settings(max_examples=60, deadline=None)
@given(euler=st.tuples(*[st.floats(-60, 60)] * 3),
       start_dir=st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 0.2),
       end=st.tuples(*[st.floats(-0.6, 0.6)] * 3))
def test_the_face_is_where_the_segment_enters_the_grown_box(tmp_path_factory, euler, start_dir, end):
    """Property: the segment start -> end (start 25 cm out, end inside the box) crosses the returned
    face's plane (grown by the tip radius) at a point inside every other slab: it enters there."""
    sc = _box_scene(tmp_path_factory.mktemp("b"), euler)
    data = mujoco.MjData(sc.model)
    mujoco.mj_kinematics(sc.model, data)
    R = data.geom_xmat[sc.env_geoms["box"]].reshape(3, 3)
    half = np.array([0.08, 0.05, 0.03])
    centre = np.array([0.5, 0.0, 0.1])
    end_w = centre + R @ (np.array(end) * half)            # inside the box
    start_w = centre + 0.25 * np.array(start_dir) / np.linalg.norm(start_dir)
    local = R.T @ (start_w - centre)
    if np.all(np.abs(local) <= half + TIP_RADIUS_M):
        return                                               # starts inside: no entry
    n = sc.face_normal("box", start_w, end_w)
    # the entry point along the segment on n's plane (n . (p - centre) = reach along n)
    n_local = R.T @ n
    axis = int(np.argmax(np.abs(n_local)))
    assert abs(n_local[axis]) == pytest.approx(1.0, abs=1e-9)
    reach = half[axis] + TIP_RADIUS_M
    d = end_w - start_w
    s = (reach - n @ (start_w - centre)) / (n @ d)
    assert 0.0 <= s <= 1.0 + 1e-9
    p_local = R.T @ (start_w + s * d - centre)
    assert np.all(np.abs(p_local) <= half + TIP_RADIUS_M + 1e-9)   # on the grown box's surface
    assert n @ d < 0.0                                               # coming in, not leaving
