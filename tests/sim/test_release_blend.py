"""A release is a contact change the task announces: the framework blends a released contact's
force law into the motion law over T (its force axis's weight falls from 1 to 0, as Eq. 6's alpha
between the laws), so breaking contact is as smooth as making it; the reactive baseline switches
the force law off at once. Over four tasks of different shapes (a lift-off, steel then rubber, a
turned wall and the table released at once, a ramp and a stop on it) and one whose two releases
come 0.25 s apart, the first still fading when the second begins (each fades from its own start),
in the first trial."""

import pathlib
import shutil

import numpy as np
import pytest

from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task
from cc_viz.trial.records import motion_derivatives

USER = pathlib.Path(__file__).resolve().parents[2] / "benchmarks" / "tasks"
TASKS = ["lift_and_retouch", "steel_and_rubber", str(USER / "wall30_slide.toml"), str(USER / "ramp_stop.toml")]


BACK_TO_BACK = ("""[[segment]]
position_m = [0.45, 0.2307, 0.015]
duration_s = 0.6

[[segment]]
position_m = [0.45, 0.15, 0.10]
duration_s = 1.0
release = ["table", "wall"]""", """[[segment]]
position_m = [0.45, 0.2307, 0.015]
duration_s = 0.25
release = ["wall"]

[[segment]]
position_m = [0.45, 0.15, 0.10]
duration_s = 1.0
release = ["table"]""")


def _back_to_back(folder: pathlib.Path) -> str:
    """wall30_slide with the wall released as the tool backs off it, and the table 0.25 s later."""
    text = (USER / "wall30_slide.toml").read_text()
    assert BACK_TO_BACK[0] in text
    shutil.copy(USER / "wall30.xml", folder / "wall30.xml")
    path = folder / "wall30_back_to_back.toml"
    path.write_text(text.replace(BACK_TO_BACK[0], BACK_TO_BACK[1]))
    return str(path)


def _release(task: str, controller: str) -> dict:
    """Trial 1's largest jerk [m/s^3] and rate of change of the contact force [N/s] from its
    first release to T after its last, and the force when the first began and T + 0.2 s after
    the last [N]."""
    ex = Experiment(load_task(task), controller)
    r = ex.run_trial()
    assert r.status == "ok", (task, controller, r.status)
    released = [c.released_s for c in r.contacts if np.isfinite(c.released_s)]
    t0, t1 = min(released), max(released)
    T, s, dt = ex.task.controller.transition_time_s, r.series, ex.sim.dt
    w = (s["t"] >= t0) & (s["t"] < t1 + T)
    f = np.linalg.norm(s["force"], axis=1)
    jerk = np.linalg.norm(motion_derivatives(s["p"], dt)[1], axis=1)
    return {"jerk": float(jerk[w].max()), "rate": float(np.abs(np.diff(f[w])).max() / dt),
            "f0": float(f[w][0]), "after": float(f[np.searchsorted(s["t"], t1 + T + 0.2)]), "apart_s": t1 - t0}


@pytest.fixture(scope="module")
def releases(tmp_path_factory):
    paths = {t: t for t in TASKS} | {"back_to_back": _back_to_back(tmp_path_factory.mktemp("back_to_back"))}
    return {(t, c): _release(p, c) for t, p in paths.items() for c in ("framework", "reactive")}


@pytest.mark.parametrize("task", [*TASKS, "back_to_back"], ids=lambda t: pathlib.Path(t).stem)
def test_the_framework_breaks_contact_smoothly_and_fully(releases, task):
    fw, re = releases[(task, "framework")], releases[(task, "reactive")]
    if task == "back_to_back":  # the second release came while the first was still fading
        assert 0.0 < fw["apart_s"] < 0.4 and 0.0 < re["apart_s"] < 0.4, (fw, re)
    print(pathlib.Path(task).stem, fw, re)
    assert fw["f0"] > 3.0 and re["f0"] > 3.0            # each was pressing when its release began
    assert fw["after"] < 0.5 and re["after"] < 0.5      # and lets go within T (+ 0.2 s)
    # Measured: framework 16-38 m/s^3 and 118-1129 N/s, reactive 78-339 m/s^3 and 906-4240 N/s;
    # back_to_back 19 m/s^3 and 252 N/s against 158 and 2883 (104 and 518 when the second
    # release ended the first's fade at once).
    assert fw["jerk"] < 0.5 * re["jerk"], (fw, re)
    assert fw["rate"] < 0.5 * re["rate"], (fw, re)
