"""The paper's claims in the paper's regime (issue 28, items 3 and 4).

* zigzag_paper (H1 the paper's way): the belief along the table's normal shrinks 0.175 -> ~0.092
  -> ~0.070 m over three trials, as the paper's did; the first valley is still inside trial 3's
  region (the README says why); the confidence (lambda) orders the time in transition.
* H2's Eq. 4 run started ~8.5 N off its target ends within 0.5 N by trial 10, every step Eq. 4.

One seed, the fewest trials each claim needs.
"""

import copy

import numpy as np
import pytest

from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task, task_from_dict

CONFIDENCES = (0.5, 0.9, 0.99, 0.999)


@pytest.fixture(scope="module")
def zigzag_paper_by_confidence():
    """zigzag_paper: trial 1 once (its region holds the whole path at every confidence, so it is the
    same trial), then trials 2 and 3 at each confidence; {confidence: experiment}."""
    ex = Experiment(load_task("zigzag_paper"))
    ex.run_trial()
    state = ex.state()
    out = {}
    for conf in CONFIDENCES:
        e = Experiment.from_state(copy.deepcopy(state))
        e.set_confidence(conf)
        e.run(2)
        out[conf] = e
    return out


def test_the_paper_configurations_belief_shrinks_as_the_papers_did(zigzag_paper_by_confidence):
    # The paper: "covariance 0.175 -> 0.07 in just three iterations" (std along each axis [m]).
    # The quantity: the std of the belief each trial planned with, along the table's normal (z).
    ex = zigzag_paper_by_confidence[0.9]
    trials = ex.summary()["trials"]
    assert [t["status"] for t in trials] == ["ok"] * 3
    std_z = [t["contacts"][0]["belief_std_m"][2] for t in trials]
    assert std_z[0] == pytest.approx(0.175, rel=1e-12)
    assert std_z[1] == pytest.approx(0.092, abs=0.002)
    assert std_z[2] == pytest.approx(0.070, abs=0.002)
    # R is its stated sum: the task's 0.108 m calibration term dominates (the others add < 1 mm).
    r = [t["contacts"][0]["measurement_std_m"] for t in trials]
    assert all(0.108 < x < 0.1081 for x in r)


def test_the_first_valley_is_still_in_trial_3s_region(zigzag_paper_by_confidence):
    # With 0.07 m along z, even the smallest region (confidence 0.5, lambda 2.37: 1.54 sigma = 0.11 m
    # above a mean at z ~ 0.02) reaches the valley at z = 0.10: the region is entered in the first
    # valley (before 2.0 s + T) in every trial at every confidence; the paper's was avoided.
    for conf, ex in zigzag_paper_by_confidence.items():
        trials = ex.summary()["trials"]
        valley_end = ex.task.segments[0].duration_s + ex.task.controller.transition_time_s
        entered = [any(e["time_s"] <= valley_end for e in t["region_entries"]) for t in trials]
        assert entered == [True, True, True], conf


def test_the_confidence_orders_the_time_in_transition(zigzag_paper_by_confidence):
    # A larger lambda, a larger region: trial 3 spends longer in the transition phase (measured,
    # seed 0: 4.76, 7.36, 8.44, 8.85 s for 0.5, 0.9, 0.99, 0.999).
    time = [zigzag_paper_by_confidence[c].trials[-1].transition_time_s for c in CONFIDENCES]
    assert all(a < b for a, b in zip(time, time[1:])), time
    assert time[-1] - time[0] > 2.0, time


def test_eq4_alone_from_8_5_n_off_ends_within_0_5_n_by_trial_10():
    # The paper's Eq. 4 run: v0 = 0.1 m/s was 8.5 N off its 10 N target, beta = 0.003, 10 trials,
    # to 0.2 N. Our softer tip gives ~11.7 N at 0.1 m/s, so the run starts where it is ~8.5 N off
    # (0.148 m/s). Eq. 4 only, as a task file asks for it (controller.velocity_rule = "eq4").
    d = load_task("approach").to_dict()
    d["contact"][0].update(approach_velocity_mps=0.148, target_force_n=10.0, beta=0.003)
    d["controller"]["velocity_rule"] = "eq4"
    ex = Experiment(task_from_dict(d, "approach (Eq. 4 from 8.5 N off)"))
    ex.run(10)
    trials = ex.summary()["trials"]
    f = [t["contacts"][0]["impact_force_n"] for t in trials]
    v = [t["contacts"][0]["approach_velocity_mps"] for t in trials]
    rules = [t["contacts"][0]["velocity_rule"] for t in trials]
    print(np.round(f, 2), np.round(v, 4), rules)
    assert 7.0 < f[0] - 10.0 < 10.0           # starts ~8.5 N off
    assert abs(f[-1] - 10.0) < 0.5            # ends within 0.5 N
    assert rules == ["Eq. 4"] * 10            # the rule each trial used, in the summary
    for k in range(9):                        # and each step is Eq. 4 itself
        assert v[k + 1] == pytest.approx(v[k] + 0.003 * (10.0 - f[k]), rel=1e-12)


@pytest.fixture(scope="module")
def confident_zigzag_by_confidence():
    """zigzag with a confident wrong guess (std 1.5 cm, the guess 4.5 cm above the table: 3 sigma),
    trial 1 at each confidence; {confidence: trial entry}."""
    d = load_task("zigzag").to_dict()
    d["contact"][0].pop("cov_m2", None)
    d["contact"][0]["std_m"] = [0.015] * 3
    out = {}
    for conf in CONFIDENCES:
        d["controller"]["confidence"] = conf
        ex = Experiment(task_from_dict(copy.deepcopy(d), f"zigzag, std 1.5 cm, confidence {conf}"))
        ex.run_trial()
        out[conf] = ex.trials[-1]
    return out


def test_the_confidence_orders_the_peak_impact_where_the_region_can_miss_the_contact(
        confident_zigzag_by_confidence):
    # In the paper's configuration every region holds its contact with room to spare, so lambda
    # moves only where the transition starts, not the impact (README). With a confident wrong guess
    # a small lambda's region ends above the table: the tool meets it before it has slowed to the
    # approach velocity and hits harder (seed 0: 8.54, 5.52, 4.71, 4.87 N). Non-increasing, up to
    # 0.3 N between two regions that both hold the contact (the same approach, other noise).
    by = confident_zigzag_by_confidence
    impact = [by[c].contacts[0].impact_force_n for c in CONFIDENCES]
    time = [by[c].transition_time_s for c in CONFIDENCES]
    assert all(b <= a + 0.3 for a, b in zip(impact, impact[1:])), impact
    assert impact[0] - impact[-1] > 2.0, impact
    assert all(a < b for a, b in zip(time, time[1:])), time


def test_a_capped_approach_is_flown_and_learned_at_ps_speed():
    # approach at 0.25 m/s with controller.cap_at_path_speed: the region starts where P moves
    # slower, so the tool meets the table at P's speed there, and Eq. 4 steps from that velocity
    # (not from the 0.25 m/s asked for, which the tool never flew).
    d = load_task("approach").to_dict()
    d["contact"][0].update(approach_velocity_mps=0.25, target_force_n=30.0, max_impact_force_n=50.0)
    d["controller"].update(cap_at_path_speed=True, velocity_rule="eq4")
    ex = Experiment(task_from_dict(d, "approach, capped"))
    rec = ex.run_trial()
    c = rec.contacts[0]
    assert rec.status == "ok" and c.detected
    assert 0.05 < c.approach_cap_mps < 0.24                       # P's speed where the region starts
    assert c.touch_velocity_mps <= 1.05 * c.approach_cap_mps      # flown at it, not at 0.25
    learned = ex.learned.approach_velocity["table"]
    assert learned == pytest.approx(c.approach_cap_mps + 0.003 * (30.0 - c.impact_force_n), rel=1e-12)
