"""plan.force_frame: the force-controlled subspace from a segment's world axes and the active
contacts' normals (any unit vector)."""

import numpy as np
from hypothesis import assume, given, settings, strategies as st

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


def test_a_released_world_axis_normal_fades_unless_still_pressed():
    table, wall = (np.array([0.0, 0.0, 1.0]), 5.0, 2.0), (np.array([0.0, -1.0, 0.0]), 7.0, 2.3)
    ff = plan.force_frame(wp(), [], [table, wall])  # both released: both fade, their presses kept
    assert np.array_equal(ff.frame, np.eye(3))
    assert ff.axes.tolist() == ff.fading.tolist() == [False, True, True]
    np.testing.assert_array_equal(ff.force_n, [0.0, 7.0, -5.0])
    np.testing.assert_array_equal(ff.fade_t0, [0.0, 2.3, 2.0])  # each from its own release
    ff = plan.force_frame(wp((False, False, True), (0.0, 0.0, -3.0)), [], [table])  # the segment presses z
    assert ff.axes.tolist() == [False, False, True] and not ff.fading.any()
    np.testing.assert_array_equal(ff.force_n, [0.0, 0.0, -3.0])


def test_a_release_keeps_its_own_start_while_a_later_one_fades_beside_it():
    ramp = np.array([0.5, 0.0, np.sqrt(0.75)])
    first, later = (ramp, 5.0, 1.0), (np.array([0.0, -1.0, 0.0]), 7.0, 1.3)
    ff = plan.force_frame(wp(), [], [first, later])
    assert ff.fading.tolist() == [True, True, False]
    np.testing.assert_allclose(abs(ff.frame[:, 0] @ ramp), 1.0, atol=1e-12)  # the first's column is its normal
    np.testing.assert_array_equal(ff.fade_t0[:2], [1.0, 1.3])
    # a later release along a direction already fading adds its press, not a column: the
    # first's start stays (its weight never rises back to 1)
    ff = plan.force_frame(wp(), [], [first, (ramp, 2.0, 1.3)])
    assert ff.fading.tolist() == [True, False, False] and ff.fade_t0[0] == 1.0
    np.testing.assert_allclose(ff.force_n, -7.0 * ramp, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(unit, st.floats(0.0, 20.0)), min_size=0, max_size=2),
       st.lists(st.tuples(unit, st.floats(0.0, 20.0), st.floats(0.0, 10.0)), min_size=1, max_size=2),
       st.lists(st.booleans(), min_size=3, max_size=3))
def test_released_normals_fade_only_where_the_kept_contacts_do_not_reach(contacts, released, seg_axes):
    """The columns in force control and not fading span what the active contacts and the segment
    control (its projector as without the releases); the fading ones are orthogonal to it and, with it,
    span each released normal; the force they add is the releases' press outside the kept span; the
    first fading column is the first release's and starts when it did."""
    contacts = [(n / np.linalg.norm(n), p) for n, p in contacts]
    released = [(n / np.linalg.norm(n), p, t) for n, p, t in released]
    # two releases along one direction: one press along a world axis (as two active contacts), so
    # the sum below holds for distinct directions only
    assume(len(released) < 2 or abs(released[0][0] @ released[1][0]) < 1 - 1e-9)
    force = np.where(seg_axes, -4.0, 0.0)
    kept = plan.force_frame(wp(tuple(seg_axes), tuple(force)), contacts)
    ff = plan.force_frame(wp(tuple(seg_axes), tuple(force)), contacts, released)
    np.testing.assert_allclose(ff.frame.T @ ff.frame, np.eye(3), atol=1e-12)
    assert not (ff.fading & ~ff.axes).any()
    firm = ff.axes & ~ff.fading
    assert firm.sum() == kept.axes.sum()
    np.testing.assert_allclose((ff.frame * firm) @ ff.frame.T, kept.projector, atol=1e-8)
    S, fade = ff.projector, (ff.frame * ff.fading) @ ff.frame.T
    np.testing.assert_allclose(fade @ kept.projector, 0.0, atol=1e-8)
    # each released normal's part off the kept span (counted from 1e-6 rad: the same direction below)
    offs = [((np.eye(3) - kept.projector) @ n, p, t) for n, p, t in released]
    offs = [(o, p, t) for o, p, t in offs if np.linalg.norm(o) > 1e-6]
    for n, _, _ in released:
        np.testing.assert_allclose(S @ n, n, atol=2e-6)
    for o, _, _ in offs:
        np.testing.assert_allclose(fade @ o, o, atol=1e-8)
    np.testing.assert_allclose(ff.force_n - kept.force_n, sum((-o * p for o, p, _ in offs), np.zeros(3)), atol=1e-7)
    if offs:  # the first release has a fading column of its own, along its off part
        cols = np.flatnonzero(ff.fading)
        j = cols[np.argmax(np.abs(ff.frame[:, cols].T @ offs[0][0]))]
        np.testing.assert_allclose(abs(ff.frame[:, j] @ offs[0][0]), np.linalg.norm(offs[0][0]), atol=1e-9)
        assert ff.fade_t0[j] == offs[0][2]


def test_a_released_normal_a_hair_off_a_kept_one_fades_nothing_and_the_frame_stays_orthonormal():
    # hypothesis's case: 1.2e-7 off the kept normal left a column orthogonal only to 1e-9
    kept, n = np.array([1.0, 0.0, 1.0]) / np.sqrt(2), np.array([1.0, 1.192092896e-07, 1.0])
    ff = plan.force_frame(wp(), [(kept, 5.0)], [(n / np.linalg.norm(n), 3.0, 0.0)])
    np.testing.assert_allclose(ff.frame.T @ ff.frame, np.eye(3), atol=1e-12)
    assert not ff.fading.any() and ff.axes.sum() == 1
    ff = plan.force_frame(wp(), [(kept, 5.0)], [(np.array([0.0, 1.0, 0.0]), 3.0, 0.0)])  # well off it: fades
    np.testing.assert_allclose(ff.frame.T @ ff.frame, np.eye(3), atol=1e-12)
    assert ff.fading.sum() == 1 and ff.axes.sum() == 2
