"""The app's drawn regions and p_c are the trial's plan (cc_viz.planning.plan), settle widening included."""

import numpy as np

from cc_viz.belief import region
from cc_viz.task.load import load_task
from cc_viz.viz.path_model import PathModel


def test_a_tight_belief_is_drawn_widened_to_the_settle_distance():
    task = load_task("approach")
    name = task.contact_names[0]
    model = PathModel(task)
    lam = task.lam
    mean = np.array([0.45, 0.0, 0.015])  # on the path, where the tip meets the table
    tight = region.Belief(mean, (1e-4) ** 2 * np.eye(3))  # 0.1 mm: a region far smaller than settling
    for v2 in (0.05, 0.1):
        masks, (p_c,) = model.regions({name: tight}, lam, [name], {name: v2})
        # The trial plans with the region's radius at least v2 * settle_s (0.1 s): 5 mm, 10 mm.
        assert abs((p_c[2] - mean[2]) - v2 * 0.1) < 0.002, (v2, p_c)
        assert masks[0].any()
