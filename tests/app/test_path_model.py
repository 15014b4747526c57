"""The app draws p_c where the trial really starts its approach (the planner's view of the path)."""

import numpy as np
import pytest

from cc_viz.belief import prediction
from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task
from cc_viz.viz.path_model import PATH_DT_S, PathModel

AXIS = {"table": 2, "wall": 1, "obstacle": 0}  # the world axis each contact is approached along


def drawn_and_actual(ex: Experiment):
    """p_c as the app draws it for the next trial, and where that trial's approach window ended."""
    task = ex.task
    beliefs = {k: f.belief for k, f in ex.learned.filters.items()}
    _, p_c = PathModel(task).regions(beliefs, task.lam, task.contact_names, dict(ex.learned.approach_velocity))
    rec = ex.run_trial()
    assert rec.status == "ok", rec.status
    first = {}
    for name, t in rec.region_entries:  # (contact, time the blend into the transition phase ends)
        first.setdefault(name, t)
    actual = {name: rec.series["p_cmd"][int(np.searchsorted(rec.series["t"], t - 1e-9))] for name, t in first.items()}
    return dict(zip(task.contact_names, p_c)), actual


def test_p_c_drawn_on_zigzag_is_where_trial_1_enters_the_region_in_the_first_valley():
    ex = Experiment(load_task("zigzag"))
    drawn, actual = drawn_and_actual(ex)
    assert drawn["table"] is not None and drawn["table"][2] > 0.15   # on the way down to the first valley
    # P sampled every 10 ms at <= 0.2 m/s: the drawn point is at most ~2 mm past the true boundary.
    assert np.linalg.norm(drawn["table"] - actual["table"]) < 2.5e-3, (drawn, actual)


def test_p_c_drawn_for_tight_beliefs_of_contacts_made_under_force_control():
    # Tight beliefs (0.8 mm) at the contacts trial 1 measured. Pressing on the table and wall puts
    # the tool ~2.4 mm off P along the force axes: P itself never enters the wall's or obstacle's
    # region; only along the motion axes (as the trial plans) does it.
    ex = Experiment(load_task("three_contacts"))
    ex.run(1)
    for name in ex.task.contact_names:
        ex.learned.filters[name] = prediction.ContactFilter(ex.learned.filters[name].belief.mean, std=[8e-4] * 3)
        # The slowest approach: the settle widening (v2 x 0.1 s = 0.5 mm) no longer hides the tool's
        # ~2.4 mm offset from P along the force axes.
        ex.learned.approach_velocity[name] = ex.task.controller.v_min_mps
    drawn, actual = drawn_and_actual(ex)
    for name, axis in AXIS.items():
        assert name in actual, f"the trial never entered {name}'s region"
        assert drawn[name] is not None, f"the app draws no p_c for {name}, but the trial enters its region"
        print(name, drawn[name], actual[name])
        assert abs(drawn[name][axis] - actual[name][axis]) < 1.5e-3, name
        assert np.linalg.norm(drawn[name] - actual[name]) < 4e-3, name   # off-axis: P vs the pressed tool


@pytest.mark.parametrize("dt", [PATH_DT_S])
def test_the_drawn_path_is_p_sampled_at_the_apps_step(dt):
    task = load_task("three_contacts")
    pm = PathModel(task)
    np.testing.assert_allclose(pm.points[0], task.start_position_m)
    np.testing.assert_allclose(pm.points[-1], task.segments[-1].position_m, atol=1e-12)
    assert len(pm.points) == pytest.approx(task.duration_s / dt + 1, abs=len(task.segments) + 1)
