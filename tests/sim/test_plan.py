"""The viewer's plan (plan.nominal_segments + pending_intervals) is the trial's own plan."""

import numpy as np

from cc_viz.learning.experiment import Experiment
from cc_viz.planning import plan
from cc_viz.task.load import load_task
from cc_viz.trial.config import trial_segments


def test_nominal_plan_is_the_trials_first_segment_plan():
    # zigzag trial 1: the wide initial guess puts the first valley in the region.
    ex = Experiment(load_task("zigzag"))
    trial = ex.new_trial()
    first = trial.seg_plan
    assert first.intervals, "trial 1 of zigzag enters the region in the first valley"
    nominal = plan.nominal_segments(trial_segments(ex.task), ex.task.start_position_m, ex.sim.dt, ex.task.orientation_wxyz)[0]
    name = nominal.pending
    assert name == ex.task.contact_names[0]
    got = plan.pending_intervals(nominal.path, trial.beliefs[name], trial.v_approach[name], ex.settings.lam,
                                 nominal.axes, ex.settings.settle_s)
    assert got == list(first.intervals)
    np.testing.assert_array_equal(nominal.path.position, first.path.position)


def test_nominal_segments_make_each_contact_at_its_segment_end():
    task = load_task("three_contacts")
    segs = plan.nominal_segments(trial_segments(task), task.start_position_m, 0.01, task.orientation_wxyz)
    pending = [s.pending for s in segs]
    names = task.contact_names
    # Each contact is pending up to and including the segment ending in it, then the next.
    ends = [i for i, s in enumerate(task.segments) if s.contact]
    for k, name in enumerate(names):
        lo = ends[k - 1] + 1 if k else 0
        assert pending[lo:ends[k] + 1] == [name] * (ends[k] + 1 - lo)
    # After the table (contact 1, moving down), z is force-controlled in every later segment.
    assert all(s.axes[2, 2] == 1.0 for s in segs[ends[0] + 1:])
