"""plan.force_frame: the force-controlled subspace from a segment's world axes and the active
contacts' normals (any unit vector)."""

import numpy as np
from hypothesis import given, settings, strategies as st

from cc_viz.planning import plan
from cc_viz.planning.trajectory import Waypoint

DOWN = (0.0, 1.0, 0.0, 0.0)


def wp(axes=(False, False, False), force=(0.0, 0.0, 0.0)):
    return Waypoint(position=(0.4, 0.0, 0.2), quat_wxyz=DOWN, duration_s=1.0, force_axes=axes, target_force_n=force)


def test_world_axis_normals_give_the_world_frame_and_the_forces_of_before():
    # three_contacts' slide into the obstacle: table (z) and wall (y) made, the segment presses y and z
    ff = plan.force_frame(wp((False, True, True), (0.0, 5.0, -5.0)),
                          [(np.array([0.0, 0.0, 1.0]), 5.0), (np.array([0.0, -1.0, 0.0]), 5.0)])
    assert np.array_equal(ff.frame, np.eye(3))
    assert ff.axes.tolist() == [False, True, True]
    np.testing.assert_array_equal(ff.force_n, [0.0, 5.0, -5.0])
    # A contact normal the segment does not control is pressed with its own force: -n P
    ff = plan.force_frame(wp(), [(np.array([-1.0, 0.0, 0.0]), 3.0)])
    assert ff.axes.tolist() == [True, False, False]
    np.testing.assert_array_equal(ff.force_n, [3.0, 0.0, 0.0])


unit = st.lists(st.floats(-1, 1), min_size=3, max_size=3).map(np.array).filter(lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(unit, st.floats(0.0, 20.0)), min_size=0, max_size=3),
       st.lists(st.booleans(), min_size=3, max_size=3))
def test_the_frame_spans_every_normal_and_axis_and_the_force_lies_in_it(contacts, seg_axes):
    contacts = [(n / np.linalg.norm(n), p) for n, p in contacts]
    force = np.where(seg_axes, -4.0, 0.0)
    ff = plan.force_frame(wp(tuple(seg_axes), tuple(force)), contacts)
    np.testing.assert_allclose(ff.frame.T @ ff.frame, np.eye(3), atol=1e-12)
    S = ff.projector
    np.testing.assert_allclose(S, S.T, atol=1e-12)
    np.testing.assert_allclose(S @ S, S, atol=1e-9)
    for n, _ in contacts:  # (directions within 1e-9 of each other count as one)
        np.testing.assert_allclose(S @ n, n, atol=1e-8)
    for k in np.flatnonzero(seg_axes):
        np.testing.assert_allclose(S[:, k], np.eye(3)[k], atol=1e-9)
    np.testing.assert_allclose(S @ ff.force_n, ff.force_n, atol=1e-7)
    dims = np.linalg.matrix_rank(np.column_stack([np.eye(3)[:, seg_axes], *[n for n, _ in contacts]]), tol=1e-9) \
        if contacts or any(seg_axes) else 0
    assert int(ff.axes.sum()) == dims
