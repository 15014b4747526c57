"""Closed loop: a tool that turns near its contact plans the region larger where it turns
(``plan.Turn``: the calibration error seen at another orientation than the belief's), so the
transition starts earlier than without the term, and the trial still succeeds."""

import copy

import numpy as np
import pytest

from cc_viz.learning.experiment import Experiment
from cc_viz.planning import plan
from cc_viz.task.load import load_task, task_from_dict

UPRIGHT, TILTED = [0.0, 1.0, 0.0, 0.0], [-0.300706, 0.953717, 0.0, 0.0]  # 35 degrees about x


def turn_near_contact():
    """Down to 4.5 cm above the table upright, then onto it turning 35 degrees over the last 6.5 cm;
    the guess 1.5 cm above the table (std 1 cm), a tool whose calibration is known to 2 cm."""
    d = load_task("tilt").to_dict()
    free, last = copy.deepcopy(d["segment"][0]), copy.deepcopy(d["segment"][0])
    free.pop("contact")
    free.update(position_m=[0.45, -0.05, 0.06], duration_s=1.5, orientation_wxyz=UPRIGHT)
    last.update(position_m=[0.45, -0.05, -0.005], duration_s=1.5, orientation_wxyz=TILTED)
    d.update(name="turn_near_contact", start_position_m=[0.45, -0.05, 0.20], segment=[free, last])
    c = d["contact"][0]
    c.pop("std_m", None)
    c.update(guess_m=[0.45, -0.05, 0.03], cov_m2=(1e-4 * np.eye(3)).tolist(), measurement_std_m=0.02)
    return task_from_dict(d, "turn_near_contact")


def first_trial(with_term: bool):
    with pytest.MonkeyPatch.context() as mp:
        if not with_term:
            mp.setattr(plan, "pending_turn", lambda *args, **kwargs: None)
        r = Experiment(turn_near_contact()).run_trial()
    alpha = r.series["alpha"]
    return r, float(r.series["t"][np.argmax(alpha > 0.0)])


def test_a_turn_near_the_contact_starts_the_transition_earlier_and_the_trial_succeeds():
    (on, start_on), (off, start_off) = first_trial(True), first_trial(False)
    for r in (on, off):
        assert r.status == "ok", r.status
        c = r.contacts[0]
        assert c.detected and c.surface == "table"
        assert abs(c.impact_force_n - 6.0) < 1.5, c.impact_force_n
    [(_, enter_on)], [(_, enter_off)] = on.region_entries, off.region_entries
    # Without the term the region is entered just after the turning segment starts (1.56 s). The
    # belief holds at the orientation P has nearest its mean, 16 degrees into the turn; upright,
    # the tool adds (2 sin(8 deg) x 2 cm)^2 = (5.6 mm)^2 to the variance along z (across the turn's
    # axis x): the region is entered before the turn starts (1.36 s) and the blend into the
    # transition controller starts 0.5 s earlier.
    assert enter_off > 1.5 and enter_on < 1.45, (enter_on, enter_off)
    assert start_off - start_on > 0.3, (start_on, start_off)


def test_the_viewer_plans_the_turn_as_the_trial_does():
    """The app's path highlight and p_c (viz.path_model, plan.nominal_segments) test the same
    widened region as the trial: entered on the free segment, before the turn."""
    from cc_viz.trial.config import trial_segments
    from cc_viz.viz.path_model import PathModel

    ex = Experiment(turn_near_contact())
    trial, segs = ex.new_trial(), trial_segments(ex.task)
    first, name = trial.seg_plan, "table"
    belief, v2, st = trial.beliefs[name], trial.v_approach[name], ex.settings
    nominal = plan.nominal_segments(segs, ex.task.start_position_m, ex.sim.dt, ex.task.orientation_wxyz)[0]
    turn = plan.pending_turn(segs, 0, nominal.path.position[0], nominal.start_rotation, name, belief)
    got = plan.pending_intervals(nominal.path, belief, v2, st.lam, nominal.axes, st.settle_s, turn)
    assert got and got == list(first.intervals)
    _, [p_c] = PathModel(ex.task).regions({name: belief}, st.lam, [name], {name: v2})
    assert 0.06 < p_c[2] < 0.065, p_c  # without the term: 0.058, on the turning segment
