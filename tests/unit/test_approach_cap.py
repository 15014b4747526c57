"""controller.cap_at_path_speed: the approach velocity planned for a region is never above P's own
speed where the path enters it (the transition only slows the tool), over the generated families.

Planning only (no simulation): each generated task's segments of P, planned for their pending
contact with its initial belief and with a learned-looking tight belief at the true contact, at
the task's approach velocity and at the fastest one allowed.
"""

import numpy as np
import pytest

from cc_viz.belief import prediction
from cc_viz.control import policies
from cc_viz.planning import plan, retiming
from cc_viz.task import families
from cc_viz.trial.config import trial_segments

SEEDS = range(12)
DT = 0.002


def planned_approaches(task, truth, cap: bool):
    """(v2 planned, v2 asked, P's speed at the region's start) of every Approach of a region entered
    after a segment's start, over the task's segments, both beliefs and both velocities."""
    framework = policies.policy("framework")
    segments = trial_segments(task, None)
    nominal = plan.nominal_segments(segments, task.start_position_m, DT, task.orientation_wxyz)
    truth_by_name = {t.name: np.array(t.point_m) for t in truth} if truth else {}
    out = []
    for seg in nominal:
        if seg.path is None or seg.pending is None:
            continue
        c = task.contact(seg.pending)
        beliefs = [c.belief()]
        if seg.pending in truth_by_name:
            beliefs.append(prediction.Belief(truth_by_name[seg.pending], 0.002**2 * np.eye(3)))
        for belief in beliefs:
            for v2 in (c.approach_velocity_mps, task.controller.v_max_mps):
                events, intervals, _ = framework.events_and_intervals(
                    seg.path, belief, v2, task.lam, seg.axes, task.controller.transition_time_s, plan.SETTLE_S,
                    cap_at_path_speed=cap)
                approaches = [e for e in events if isinstance(e, retiming.Approach)]
                for ev, (enter, _leave) in zip(approaches, intervals):
                    if enter > 0:
                        out.append((ev.v2, v2, float(seg.path.speed[enter])))
    return out


@pytest.mark.parametrize("family", ["axis", "changing"])
def test_the_capped_approach_velocity_is_never_above_ps_speed_where_the_region_starts(family):
    checked = uncapped_faster = 0
    for seed in SEEDS:
        g = families.generate(seed, family)
        truth = g.truth
        for v_planned, v_asked, v_path in planned_approaches(g.task, truth, cap=True):
            assert v_planned <= v_path + 1e-12, (seed, v_planned, v_path)
            assert v_planned <= v_asked
            assert v_planned == pytest.approx(min(v_asked, v_path), rel=1e-12)
            checked += 1
        uncapped_faster += sum(v > p for v, _, p in planned_approaches(g.task, truth, cap=False))
    assert checked > 20
    assert uncapped_faster > 0  # without the cap some region's approach would speed the tool up


def test_a_region_entered_at_the_segments_start_keeps_its_approach_velocity():
    # P starts from rest there: capping v2 at 0 would stop the tool; the cap at v2 only lowers P's
    # later speed, so it is no speed-up.
    g = families.generate(0, "axis")
    task = g.task
    seg = plan.nominal_segments(trial_segments(task, None), task.start_position_m, DT, task.orientation_wxyz)[0]
    wide = prediction.Belief(np.array(task.start_position_m), 0.5**2 * np.eye(3))
    events, intervals, _ = policies.policy("framework").events_and_intervals(
        seg.path, wide, 0.05, task.lam, seg.axes, 0.4, plan.SETTLE_S, cap_at_path_speed=True)
    assert intervals[0][0] == 0 and events[0].v2 == 0.05


def test_a_segment_that_ends_in_its_contact_does_not_leave_the_region():
    """Past a tight belief the path leaves the region: on a segment that ends in that contact the
    contact is then late (the tip under the low gains may lag the plan by a centimetre), so no
    Release: v2 holds to the plan's end (the late-contact search goes on at it). A segment that
    does not end in it (the zig-zag's first valley) still returns to P's speed."""
    g = families.generate(0, "axis")
    task = g.task
    seg = plan.nominal_segments(trial_segments(task, None), task.start_position_m, DT, task.orientation_wxyz)[0]
    assert seg.pending == task.segments[0].contact  # the first segment ends in its contact
    mid = seg.path.position[int(0.6 * len(seg.path.position))]
    tight = prediction.Belief(mid, 0.002**2 * np.eye(3))
    framework = policies.policy("framework")
    kinds = {}
    for ends in (False, True):
        events, intervals, _ = framework.events_and_intervals(
            seg.path, tight, 0.02, task.lam, seg.axes, 0.4, plan.SETTLE_S, ends_in_contact=ends)
        assert len(intervals) == 1 and intervals[0][1] is not None  # the path leaves the region
        kinds[ends] = [type(e).__name__ for e in events]
        timing = retiming.retime(seg.path.t, seg.path.s, events, v_nom=seg.path.speed, dt=DT, end="clip")
        after = timing.v[np.searchsorted(timing.s, seg.path.s[intervals[0][1]]) + int(0.5 / DT):]
        if ends:
            np.testing.assert_allclose(after[:-1], 0.02, rtol=1e-6)  # v2 to the plan's end
        else:
            assert after.max() > 0.03  # back to P's speed
    assert kinds == {False: ["Approach", "Release"], True: ["Approach"]}
