"""The changing-contact case live: a person moves three_contacts' wall 3 cm between trials
(towards and away from the robot); within 3 trials the framework has re-learned it (issue 16:
belief within 1 cm of the new face, impact force within 2 N of the target)."""

import numpy as np
import pytest

from cc_viz import paper
from cc_viz.experiment import Experiment
from cc_viz.task import load_task

WALL_TIP_Y = 0.235   # tip centre on the wall's face: face y 0.25 minus the 1.5 cm tip radius (scene file)


def _wall(entry):
    return next(c for c in entry.contacts if c.name == "wall")


@pytest.mark.parametrize("dy", [-0.03, 0.03])
def test_a_moved_wall_is_relearned_within_three_trials(dy):
    ex = Experiment(paper.with_seed(load_task("three_contacts"), 0))
    ex.run(3)
    before = _wall(ex.trials[-1])
    assert before.belief_mean_m[1] == pytest.approx(WALL_TIP_Y, abs=0.005)
    pos = ex.scene.model.geom_pos[ex.scene.env_geoms["wall"]].copy()
    ex.move_geom_to("wall", pos + [0.0, dy, 0.0])
    face = WALL_TIP_Y + dy
    target = ex.task.contact("wall").target_force_n
    after = []
    for _ in range(3):
        ex.run_trial()
        after.append(_wall(ex.trials[-1]))   # belief_mean_m: the belief this trial planned with
    for c in after:   # met on the wall, at the moved face (the simulator agrees with the geometry)
        assert c.detected and c.surface == "wall"
        assert c.true_position_m[1] == pytest.approx(face, abs=0.004)   # + soft-contact penetration
    # The first trial after the move still believed the old place: the move was real news.
    assert abs(after[0].belief_mean_m[1] - face) > 0.02
    last = after[-1]
    assert abs(last.belief_mean_m[1] - face) < 0.01
    assert np.linalg.norm(np.subtract(last.belief_mean_m, last.true_position_m)) < 0.01
    assert abs(last.impact_force_n - target) < 2.0
