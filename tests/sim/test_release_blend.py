"""A release is a contact change the task announces: the framework blends a released contact's
force law into the motion law over T (its force axis's weight falls from 1 to 0, as Eq. 6's alpha
between the laws), so breaking contact is as smooth as making it; the reactive baseline switches
the force law off at once. Over four tasks of different shapes (a lift-off, steel then rubber, a
turned wall and the table released at once, a ramp and a stop on it), in the first trial."""

import pathlib

import numpy as np
import pytest

from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task
from cc_viz.trial.records import motion_derivatives

USER = pathlib.Path(__file__).resolve().parents[2] / "benchmarks" / "tasks"
TASKS = ["lift_and_retouch", "steel_and_rubber", str(USER / "wall30_slide.toml"), str(USER / "ramp_stop.toml")]


def _release(task: str, controller: str) -> dict:
    """Trial 1's largest jerk [m/s^3] and rate of change of the contact force [N/s] over T from its
    first release, and the force when the release started and T + 0.2 s after it [N]."""
    ex = Experiment(load_task(task), controller)
    r = ex.run_trial()
    assert r.status == "ok", (task, controller, r.status)
    t0 = min(c.released_s for c in r.contacts if np.isfinite(c.released_s))
    T, s, dt = ex.task.controller.transition_time_s, r.series, ex.sim.dt
    w = (s["t"] >= t0) & (s["t"] < t0 + T)
    f = np.linalg.norm(s["force"], axis=1)
    jerk = np.linalg.norm(motion_derivatives(s["p"], dt)[1], axis=1)
    return {"jerk": float(jerk[w].max()), "rate": float(np.abs(np.diff(f[w])).max() / dt),
            "f0": float(f[w][0]), "after": float(f[np.searchsorted(s["t"], t0 + T + 0.2)])}


@pytest.fixture(scope="module")
def releases():
    return {(t, c): _release(t, c) for t in TASKS for c in ("framework", "reactive")}


@pytest.mark.parametrize("task", TASKS, ids=lambda t: pathlib.Path(t).stem)
def test_the_framework_breaks_contact_smoothly_and_fully(releases, task):
    fw, re = releases[(task, "framework")], releases[(task, "reactive")]
    print(pathlib.Path(task).stem, fw, re)
    assert fw["f0"] > 3.0 and re["f0"] > 3.0            # each was pressing when its release began
    assert fw["after"] < 0.5 and re["after"] < 0.5      # and lets go within T (+ 0.2 s)
    # Measured: framework 16-38 m/s^3 and 118-1129 N/s, reactive 78-339 m/s^3 and 906-4240 N/s.
    assert fw["jerk"] < 0.5 * re["jerk"], (fw, re)
    assert fw["rate"] < 0.5 * re["rate"], (fw, re)
