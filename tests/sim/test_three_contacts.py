"""The whole framework on the built-in three_contacts task (the paper's H3), and its baselines."""

import numpy as np
import pytest

from cc_viz.experiment import Experiment
from cc_viz.task import load_task


@pytest.fixture(scope="module")
def five_trials():
    ex = Experiment(load_task("three_contacts"))
    ex.run(5)
    return ex


def test_every_contact_is_found_in_every_trial_on_its_own_surface(five_trials):
    for i, r in enumerate(five_trials.records):
        assert r.status == "ok", (i, r.status)
        for c in r.contacts:
            assert c.detected, (i, c.name)
            assert c.surface == c.name, (i, c.name, c.surface)  # the built-in names them after their geoms


def test_beliefs_converge_within_2_cm_and_the_task_gets_25_percent_faster(five_trials):
    s = five_trials.summary()["trials"]
    for c in s[-1]["contacts"]:
        err = np.linalg.norm(np.array(c["belief_mean_m"]) - np.array(c["true_position_m"]))
        print(c["name"], "trial 1 error", s[0]["contacts"][[x["name"] for x in s[0]["contacts"]].index(c["name"])]
              ["prediction_error_m"], "trial 5 error", err)
        assert err < 0.02, c["name"]
    # Trial 1 started badly wrong (~0.1 m off along each contact's main axis).
    assert all(c["prediction_error_m"] > 0.08 for c in s[0]["contacts"])
    t1, t5 = s[0]["completion_time_s"], s[-1]["completion_time_s"]
    print("completion", [round(t["completion_time_s"], 2) for t in s])
    assert t5 <= 0.75 * t1
    assert s[-1]["transition_time_s"] < 0.5 * s[0]["transition_time_s"]


def test_impact_forces_of_contacts_made_while_sliding_approach_the_target(five_trials):
    # Contacts 2 and 3 are made while already pressing on the table (and wall): their impact
    # force is measured after subtracting the forward model's prediction of the existing contact's
    # friction. Each contact's force error is reported per trial; over trials 3-5 it stays small.
    s = five_trials.summary()["trials"]
    for j, name in enumerate(("table", "wall", "obstacle")):
        errors = [t["contacts"][j]["force_error_n"] for t in s]
        print(name, "force error per trial [N]", np.round(errors, 1))
        assert all(e is not None for e in errors)
        assert np.mean(np.abs(errors[2:])) < 3.5, name


def test_framework_against_reactive_and_cautious_on_the_same_seed(five_trials):
    fw = five_trials.records[-1]
    reactive = Experiment(load_task("three_contacts"), "reactive").run(1)[0]
    cautious = Experiment(load_task("three_contacts"), "cautious").run(1)[0]
    peak = lambda r: max(c.impact_force_n for c in r.contacts)  # noqa: E731
    print(f"peak impact {peak(fw):.1f} vs reactive {peak(reactive):.1f} N; jerk {fw.peak_jerk_mps3:.0f} vs "
          f"{reactive.peak_jerk_mps3:.0f}; time {fw.completion_time_s:.2f} vs cautious {cautious.completion_time_s:.2f} s")
    assert reactive.status == cautious.status == "ok"
    # Reactive meets each surface at P's own speed, slow near the wall by the geometry (P ends just
    # past it), so its jerk there is no worse; what the framework must beat is the impact.
    assert peak(fw) < 0.8 * peak(reactive)
    assert fw.completion_time_s < 0.6 * cautious.completion_time_s
