"""Closed-loop trials with learning on the built-in zigzag (the paper's H1) and a contact that never comes.

Geometry of cc_viz/scenes/zigzag.toml: table top at z = 0, the tool tip's centre stops at z = 0.015; the
first valley (z = 0.10) ends at t = 2.0 s, the real approach starts at t = 3.5 s.
"""

import numpy as np
import pytest

from cc_viz.experiment import Experiment
from cc_viz.task import load_task, task_from_dict


def zigzag_setup(seed=0):
    d = load_task("zigzag").to_dict()
    d["seed"] = seed
    return task_from_dict(d, "zigzag(seed)")


@pytest.fixture(scope="module")
def zigzag_runs():
    ex = Experiment(zigzag_setup())
    ex.run(3)
    return ex


def test_zigzag_learns_to_skip_the_first_valley(zigzag_runs):
    s = zigzag_runs.summary()["trials"]
    for t in s:
        print(t["index"], t["status"], f"T={t['completion_time_s']:.2f} s trans={t['transition_time_s']:.2f} s "
              f"err={t['tracking_error_m'] * 100:.2f} cm timeline={t['timeline_error_m'] * 100:.2f} cm",
              "entries", [round(e["time_s"], 2) for e in t["region_entries"]],
              "std", round(max(t["contacts"][0]["belief_std_m"]), 4))
    assert all(t["status"] == "ok" and t["contacts"][0]["detected"] for t in s)
    # Trial 1 enters the region in the first valley (before t = 2.0 s) and again on the way down;
    # by trial 3 the belief is tight and only the real approach enters it.
    assert any(e["time_s"] < 2.1 for e in s[0]["region_entries"])
    assert not any(e["time_s"] < 2.1 for e in s[2]["region_entries"])
    stds = [max(t["contacts"][0]["belief_std_m"]) for t in s]
    assert stds[0] > stds[1] > stds[2]
    assert s[2]["completion_time_s"] < s[0]["completion_time_s"]
    assert s[2]["timeline_error_m"] < s[0]["timeline_error_m"]
    assert s[2]["transition_time_s"] < 0.5 * s[0]["transition_time_s"]


def test_contact_positions_are_measured_where_the_table_is(zigzag_runs):
    for r in zigzag_runs.records:
        c = r.contacts[0]
        assert c.surface == "table"
        assert abs(c.true_position_m[2] - 0.015) < 0.003          # tip centre one radius above z = 0
        assert np.linalg.norm(c.measured_position_m - c.true_position_m) < 0.005  # encoder noise only
    mean = zigzag_runs.learned.filters["table"].belief.mean
    assert abs(mean[2] - 0.015) < 0.003


def test_framework_beats_reactive_impact_and_cautious_time(zigzag_runs):
    fw = zigzag_runs.records[-1]
    reactive = Experiment(zigzag_setup(), "reactive").run(1)[0]
    cautious = Experiment(zigzag_setup(), "cautious").run(1)[0]
    print(f"impact force framework {fw.contacts[0].impact_force_n:.1f} N, reactive {reactive.contacts[0].impact_force_n:.1f} N; "
          f"jerk {fw.peak_jerk_mps3:.0f} vs {reactive.peak_jerk_mps3:.0f} m/s^3; "
          f"time {fw.completion_time_s:.2f} s vs cautious {cautious.completion_time_s:.2f} s")
    assert fw.contacts[0].impact_force_n < reactive.contacts[0].impact_force_n
    assert fw.peak_jerk_mps3 < reactive.peak_jerk_mps3
    assert fw.completion_time_s < cautious.completion_time_s


def test_same_seed_same_numbers_other_seed_other_noise():
    a = Experiment(zigzag_setup(seed=4))
    b = Experiment(zigzag_setup(seed=4))
    c = Experiment(zigzag_setup(seed=5))
    ra, rb, rc = a.run(1)[0], b.run(1)[0], c.run(1)[0]
    assert a.summary_json() == b.summary_json()
    assert not np.array_equal(ra.contacts[0].measured_position_m, rc.contacts[0].measured_position_m)
    np.testing.assert_array_equal(ra.series["force"], rb.series["force"])


def test_a_trial_that_never_meets_its_contact_times_out():
    d = load_task("zigzag").to_dict()
    d["segment"] = [{"position_m": [0.45, 0, 0.25], "duration_s": 1.0, "contact": "table"}]  # never reaches it
    d["controller"]["timeout_s"] = 2.0
    rec = Experiment(task_from_dict(d, "never")).run(1)[0]
    assert rec.status.startswith("timeout after 2.0 s: contact 'table' never detected"), rec.status
    assert not rec.contacts[0].detected


@pytest.mark.parametrize("guess_z, entered", [(-0.04, False), (0.09, True)])
def test_early_and_late_contacts_end_the_segment_and_the_belief_moves_towards_them(guess_z, entered):
    # A confident but wrong guess: 5.5 cm below the table (the table comes early, before the
    # region) or 7.5 cm above it (the path leaves the region without contact and blends back
    # out; the table comes late). Either way the contact is found at default speed, the trial
    # finishes, and the belief moves to where the table really is.
    d = load_task("approach").to_dict()
    d["contact"][0].update(guess_m=[0.45, 0.0, guess_z], std_m=[0.004] * 3)
    ex = Experiment(task_from_dict(d, "wrong guess"))
    rec = ex.run_trial()
    c = rec.contacts[0]
    k = int(round(c.time_s / 0.001)) - 10
    assert rec.status == "ok" and c.detected and c.surface == "table"
    assert c.entered_region == entered
    assert rec.series["alpha"][k] < 1e-9            # hit with the default controller
    assert c.impact_force_n > 10.0                   # harder than the planned 0.1 m/s approach would
    before = abs(guess_z - 0.015)
    after = abs(ex.learned.filters["table"].belief.mean[2] - 0.015)
    assert after < 0.5 * before


def test_old_trials_keep_a_thinned_copy_of_their_series_not_the_full_arrays():
    from cc_viz.experiment import KEEP_FULL_SERIES, THIN_OLD_SERIES

    ex = Experiment(load_task("approach"))
    ex.run(KEEP_FULL_SERIES + 2)
    first, old, *latest = ex.records
    assert all(len(r.series["t"]) > 2000 for r in (first, *latest))  # full 1 kHz series
    n = len(old.series["t"])
    full = int(round(old.completion_time_s / 0.001))
    assert n == -(-full // THIN_OLD_SERIES)  # every 20th sample ...
    for key, arr in old.series.items():
        assert arr.base is None, key          # ... in its own memory: the 1 kHz arrays are freed
    assert ex.trials[1]["completion_time_s"] == old.completion_time_s  # the metrics are all kept
