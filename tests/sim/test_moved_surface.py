"""The changing-contact case live: a person moves three_contacts' wall 3 cm between trials
(towards and away from the robot); within 3 trials the framework has re-learned it (issue 16:
belief within 1 cm of the new face, impact force within 2 N of the target)."""

from types import SimpleNamespace

import numpy as np
import pytest

from cc_viz.learning.experiment import Experiment
from cc_viz.learning.history import ContactEntry
from cc_viz.task.load import load_task
from cc_viz.task.load import with_seed
from cc_viz.viz.status_text import results_markdown

WALL_TIP_Y = 0.235   # tip centre on the wall's face: face y 0.25 minus the 1.5 cm tip radius (scene file)


def _wall(entry):
    return next(c for c in entry.contacts if c.name == "wall")


@pytest.mark.parametrize("dy", [-0.03, 0.03])
def test_a_moved_wall_is_relearned_within_three_trials(dy):
    ex = Experiment(with_seed(load_task("three_contacts"), 0))
    ex.run(3)
    before = _wall(ex.trials[-1])
    assert before.belief_mean_m[1] == pytest.approx(WALL_TIP_Y, abs=0.005)
    pos = ex.scene.model.geom_pos[ex.scene.env_geoms["wall"]].copy()
    ex.move_geom_to("wall", pos + [0.0, dy, 0.0])
    face = WALL_TIP_Y + dy
    target = ex.task.contact("wall").target_force_n
    after, statuses = [], []
    for _ in range(3):
        statuses.append(ex.run_trial().status)
        after.append(_wall(ex.trials[-1]))   # belief_mean_m: the belief this trial planned with
    # Moved 3 cm away, the wall leaves the obstacle (y <= 0.25) 2 mm short of the tool sliding
    # along it: the search past the segment's end stops where the arm's reach ends (it used to
    # stretch the arm into a singular pose until the simulation diverged). Or the tool jams on the
    # obstacle's edge and that is taken for the obstacle (no tool contact with it): the final hold's
    # press on it then pushes the tool away along x until the arm's reach ends, which aborts the
    # trial (it used to end "ok", the hold not judged, or diverge).
    for st in statuses:
        assert st == "ok" or (dy > 0 and ((st.startswith("missed: contact 'obstacle'") and "reach ends" in st)
                                          or st.startswith("aborted: the arm reached the edge of its workspace"))), st
    for c in after:   # met on the wall, at the moved face (the simulator agrees with the geometry)
        assert c.detected and c.surface == "wall"
        assert c.true_position_m[1] == pytest.approx(face, abs=0.004)   # + soft-contact penetration
    # The first trial after the move still believed the old place: the move was real news.
    assert abs(after[0].belief_mean_m[1] - face) > 0.02
    last = after[-1]
    assert abs(last.belief_mean_m[1] - face) < 0.01
    assert np.linalg.norm(np.subtract(last.belief_mean_m, last.true_position_m)) < 0.01
    assert abs(last.impact_force_n - target) < 2.0


@pytest.mark.parametrize("dy", [-0.035, -0.05])
def test_a_wall_moved_towards_the_tool_is_met_with_the_touch_reflex(dy):
    """Moved 3.5-5 cm towards the tool, the wall is met before the plan slows for it, at P's speed
    (~0.15 m/s, 1.5x the approach velocity) with the stiff gains. Without a reflex they push on
    through the ~30 ms detection takes (17 N at 5 cm for an 8 N target); the reflex drops to the
    low gains and the approach velocity at first touch."""
    ex = Experiment(with_seed(load_task("three_contacts"), 0))
    ex.run(3)
    pos = ex.scene.model.geom_pos[ex.scene.env_geoms["wall"]].copy()
    ex.move_geom_to("wall", pos + [0.0, dy, 0.0])
    rec = ex.run_trial()
    wall = _wall(ex.trials[-1])
    assert rec.status == "ok" and wall.detected and wall.surface == "wall"
    s = rec.series
    touch = int(np.searchsorted(s["t"], wall.touch_at_s))
    detect = int(np.searchsorted(s["t"], wall.detected_at_s))
    assert s["alpha"][touch - 1] < 1.0 and wall.touch_velocity_mps > 1.3 * wall.approach_velocity_mps
    # Within 10 ms of first touch (sliding on the table, the tool must lag the path first) and
    # until detection the path runs at the approach velocity...
    start = touch + int(np.argmax(s["v_plan"][touch:] == wall.approach_velocity_mps))
    assert touch < start <= touch + 10
    np.testing.assert_allclose(s["v_plan"][start:detect], wall.approach_velocity_mps, rtol=1e-12)
    # ... in the low gains within the reflex's 10 ms.
    assert s["alpha"][start + 11] == 1.0
    assert wall.impact_force_n < 1.5 * wall.target_force_n
    # Met at P's speed with stiff gains, its force says nothing about the approach at v2: no pair,
    # the velocity kept (the belief still learns where the wall is).
    assert wall.learned.pair is None and wall.learned.next_approach_velocity_mps == wall.approach_velocity_mps
    assert wall.learned.belief_update in ("fused", "widened")
    # Recorded (summary, saved state) and shown in the app's results table.
    assert wall.reflex and not any(c.reflex for c in ex.trials[-2].contacts)
    assert ContactEntry.from_dict(wall.to_dict()) == wall
    snap = SimpleNamespace(rows=[ex.trials[-1]], task=ex.task, save_dir=None)
    assert results_markdown(snap).count("met early (reflex)") == 1


def test_a_slow_touch_detected_after_the_plan_blends_out_is_no_reflex():
    """At 14 mm/s the table's force builds so slowly that detection comes ~0.5 s after first touch,
    after the plan has begun blending out of the (tight) region. That touch was met in the region,
    in the low gains, at the approach velocity: the reflex must not take it over (it did once, and
    then the velocity was kept trial after trial, 1.7 N for an 8 N target)."""
    ex = Experiment(with_seed(load_task("three_contacts"), 0))
    ex.run(2)
    ex.learned.approach_velocity["table"] = 0.014
    rec = ex.run_trial()
    table = ex.trials[-1].contact("table")
    assert rec.status == "ok" and table.detected and table.surface == "table"
    assert table.detected_at_s - table.touch_at_s > 0.3   # the slow case: detected long after touch
    touch = int(np.searchsorted(rec.series["t"], table.touch_at_s))
    assert rec.series["alpha"][touch] == 1.0               # touched in the low gains
    assert not table.reflex and table.learned.pair is not None
    assert table.learned.next_approach_velocity_mps > 0.014  # 1.7 N for 8 N: faster next time
