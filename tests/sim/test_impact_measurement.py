"""The impact force is what the approach made, not the press that follows it.

After a contact is detected the controller presses along its normal (the next segment's force, or
the hold force). That press waits until the impact window has ended: pressed at once, its rise was
measured as impact (a 5 N press lifted a 3 N impact at 0.03 m/s to 5.9 N), and no target below
the press force could be learned.

And the impact is the true contact force's (issue 28): the detector measures it from the noisy
wrist sensor; the tests below recompute it from the noise-free contact force the record keeps (the
same 21 ms running median along the approach, its peak in the impact window). Every other test
compares impacts with the summary's own numbers, so a detector measuring 10 % high passed them all.
"""

import numpy as np
import pytest
from scipy.ndimage import median_filter

from cc_viz.control.detection import IMPACT_MEDIAN_N
from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task, task_from_dict
from cc_viz.trial.config import trial_settings


def approach_pressing(press_n: float):
    d = load_task("approach").to_dict()
    d["segment"][1]["force_n"] = [0.0, 0.0, -press_n]
    return task_from_dict(d, f"approach(press {press_n} N)")


@pytest.fixture(scope="module")
def trials():
    return {press: Experiment(approach_pressing(press)).run_trial(approach_velocity={"table": 0.04})
            for press in (2.0, 5.0, 10.0)}


def test_the_press_is_not_measured_as_impact(trials):
    forces = {press: r.contacts[0].impact_force_n for press, r in trials.items()}
    print("impact force by press:", forces)
    assert all(r.status == "ok" and r.contacts[0].detected for r in trials.values())
    # Same seed, same noise, the same motion until the window ends: the same impact, to the bit.
    assert forces[2.0] == forces[5.0] == forces[10.0]
    assert 3.0 < forces[2.0] < 10.0   # a real impact at 0.04 m/s (the contact threshold is 3 N)


def test_the_press_starts_when_the_impact_window_ends(trials):
    for press, r in trials.items():
        c, s = r.contacts[0], r.series
        t, fz = s["t"], -s["force"][:, 2]
        # impact_window_s, and the lag of the impact peak's running median
        window_end = c.touch_time_s + trial_settings(approach_pressing(press)).impact_window_s + IMPACT_MEDIAN_N // 2 * 0.001
        same = t <= window_end
        np.testing.assert_array_equal(fz[same], -trials[2.0].series["force"][: same.sum(), 2])
        # The press did come: 0.35-0.55 s after detection the tool presses with the segment's force.
        hold = (t > c.time_s + 0.35) & (t < c.time_s + 0.55)
        assert abs(np.median(fz[hold]) - press) < 0.1 * press + 0.3, (press, np.median(fz[hold]))


def true_impact(rec, direction) -> float:
    s = rec.series
    c = rec.contacts[0]
    along = s["force"] @ np.asarray(direction, float)  # the force the tool exerts, along its motion
    med = median_filter(along, size=IMPACT_MEDIAN_N, mode="nearest")
    window = (s["t"] >= c.touch_time_s - 0.005) & (s["t"] <= c.touch_time_s + 0.09)
    return float(med[window].max())


@pytest.mark.parametrize("task, direction", [("approach", [0.0, 0.0, -1.0]), ("ramp", [0.0, 0.0, -1.0])])
def test_measured_impact_equals_the_true_contact_force_s_peak(task, direction):
    ex = Experiment(load_task(task))
    name = ex.task.contacts[0].name
    for v in (0.05, 0.1, 0.15):
        rec = ex.new_trial({name: v}).run()
        c = rec.contacts[0]
        truth = true_impact(rec, direction)
        print(f"{task} at {v} m/s: measured {c.impact_force_n:.2f} N, true {truth:.2f} N")
        assert c.detected and truth > 3.0
        # The detector's median of the noisy F/T (0.3 N std) scatters by ~0.1 N over seeds: on the
        # ramp at 0.05 m/s seeds 0-5 measure +0.00 to +0.33 N over the truth, the approach's stay
        # within 0.2 N of 4.7-19 N. 10 % high (a mutant) is 1.9 N at 19 N.
        assert abs(c.impact_force_n - truth) <= 0.04 * truth + 0.2
