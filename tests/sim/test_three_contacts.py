"""The whole framework on the built-in three_contacts task (the paper's H3), its baselines, and the
same claims on other seeds.

Learning is checked against independent oracles (tests/oracles.py): every trial's planning belief
must be the closed-form Gaussian posterior of the task's prior and the measurements before it, and
every approach velocity the learning rule applied to the (v, F) pairs before it.
"""

import json

import numpy as np
import pytest

import oracles
from cc_viz.learning import rundir
from cc_viz.learning.experiment import Experiment
from cc_viz.learning.learned import Learned
from cc_viz.task.load import load_task
from cc_viz.task.load import with_seed

NAMES = ("table", "wall", "obstacle")
SEEDS = (1, 2)        # seed 0 is the five-trial fixture; these run 5 trials too
TARGET_N = 8.0
# The corner the final hold presses into: the tip centre (radius 1.5 cm) on the obstacle's face
# x = 0.70, the wall's y = 0.25 and the table's z = 0 (scene file), and the force the last
# segment asks the tool to exert on them [N] (task file).
CORNER_M = np.array([0.685, 0.235, 0.015])
HOLD_FORCE_N = np.array([5.0, 5.0, -5.0])


def run(seed=0, trials=5, controller="framework"):
    ex = Experiment(with_seed(load_task("three_contacts"), seed), controller)
    ex.run(trials)
    return ex


@pytest.fixture(scope="module")
def five_trials():
    return run(0, 5)


@pytest.fixture(scope="module")
def other_seeds():
    return {seed: run(seed, 5) for seed in SEEDS}


@pytest.fixture(scope="module")
def baselines():
    return {kind: run(0, 1, kind) for kind in ("reactive", "cautious")}


def all_runs(five_trials, other_seeds):
    return {0: five_trials, **other_seeds}


def test_every_contact_is_found_in_every_trial_on_its_own_surface(five_trials, other_seeds):
    for seed, ex in all_runs(five_trials, other_seeds).items():
        for i, t in enumerate(ex.summary()["trials"]):
            assert t["status"] == "ok", (seed, i, t["status"])
            for c in t["contacts"]:
                assert c["detected"] and c["surface"] == c["name"], (seed, i, c["name"], c["surface"])


def test_every_trial_ends_holding_all_three_contacts_in_the_corner(five_trials, other_seeds, baselines):
    # The final hold, looked at directly: the tool ends in the corner (within 4 mm: the soft
    # contacts give ~2.3 mm under the press) exerting 5 N on each surface (the force over the
    # hold's last 0.1 s, within 1 N), and the summary records that hold per contact. A law that
    # pushed the wrong way along x ended 7.7 cm off the obstacle, its status still "ok".
    runs = {**all_runs(five_trials, other_seeds), **baselines}
    for run, ex in runs.items():
        for rec, entry in zip(ex.records, ex.summary()["trials"], strict=True):
            s, where = rec.series, (run, entry["index"])
            force = s["force"][s["t"] > s["t"][-1] - 0.1].mean(axis=0)
            assert np.all(np.abs(s["p"][-1] - CORNER_M) < 0.004), (where, s["p"][-1])
            assert np.all(np.abs(force - HOLD_FORCE_N) < 1.0), (where, force)
            assert entry["status"] == "ok", (where, entry["status"])
            for c, axis in zip(entry["contacts"], (2, 1, 0)):   # table z, wall y, obstacle x
                assert c["hold_target_n"] == 5.0, (where, c["name"])
                assert abs(c["hold_force_n"] - abs(force[axis])) < 0.2, (where, c["name"], c["hold_force_n"])
                assert abs(c["hold_error_m"]) < 0.004, (where, c["name"], c["hold_error_m"])


def test_a_hold_made_impossible_ends_with_a_status_saying_so():
    # The obstacle moved 10 cm away along +x once the tool has found it: the final hold's press
    # along x meets nothing and pushes the tool on along the wall, to about where the arm's
    # workspace ends as the hold ends (x 0.76). Every contact was met, the hold was not: the
    # status says which contact and by how much (after the abort, if the arm's edge came first),
    # and so does the summary.
    ex = Experiment(load_task("three_contacts"))
    trial = ex.new_trial()
    while not trial.results["obstacle"].detected:
        assert trial.advance(10)
    ex.move_geom("obstacle", [0.10, 0.0, 0.0])
    rec = trial.run()
    ex.learn_or_fail(rec)
    ob = next(c for c in ex.summary()["trials"][-1]["contacts"] if c["name"] == "obstacle")
    print(rec.status)
    assert rec.series["p"][-1][0] > CORNER_M[0] + 0.05          # the tool went on past where it was
    assert ob["hold_error_m"] < -0.05 and ob["hold_target_n"] == 5.0
    held = f"hold short: obstacle {ob['hold_force_n']:.1f} N of 5 N, {-ob['hold_error_m'] * 100:.1f} cm off"
    assert rec.status in (f"ok, {held}", "aborted: the arm reached the edge of its workspace (task-space inertia "
                                         f"above 100 kg), {held}"), rec.status


def test_beliefs_and_approach_velocities_equal_the_oracles_in_every_trial(five_trials, other_seeds):
    # Catches a filter with the wrong gain, contacts' beliefs swapped, a velocity update dropped
    # or of the wrong sign, pairs recorded with the wrong velocity.
    for seed, ex in all_runs(five_trials, other_seeds).items():
        s = ex.summary()
        print("seed", seed, "velocities", [[round(c["approach_velocity_mps"], 4) for c in t["contacts"]]
                                           for t in s["trials"]])
        oracles.assert_learning_matches_oracles(json.loads(json.dumps(s)))
        # The velocity really was learned (not just the prior kept): each contact's changes.
        for j, name in enumerate(NAMES):
            v = [t["contacts"][j]["approach_velocity_mps"] for t in s["trials"]]
            assert max(abs(x - v[0]) for x in v) > 1e-4, (seed, name, v)


def test_beliefs_converge_within_2_5_mm_and_the_task_gets_25_percent_faster(five_trials, other_seeds):
    for seed, ex in all_runs(five_trials, other_seeds).items():
        s = ex.summary()["trials"]
        # Trial 1 started badly wrong (~0.1 m off along each contact's main axis) ...
        assert all(c["prediction_error_m"] > 0.08 for c in s[0]["contacts"]), seed
        # ... every later trial plans with a belief within 2.5 mm of the true contact (seed 0: <= 1.5 mm
        # with R from the detection's uncertainty, ~2 mm; the paper's ended at 1-2 cm).
        for t in s[1:]:
            for c in t["contacts"]:
                assert c["prediction_error_m"] < 2.5e-3, (seed, t["index"], c["name"], c["prediction_error_m"])
        t1, tn = s[0]["completion_time_s"], s[-1]["completion_time_s"]
        print(seed, "completion", [round(t["completion_time_s"], 2) for t in s])
        assert tn <= 0.75 * t1, seed
        assert s[-1]["transition_time_s"] < 0.5 * s[0]["transition_time_s"], seed


def test_no_impact_exceeds_twice_its_target(five_trials, other_seeds):
    for seed, ex in all_runs(five_trials, other_seeds).items():
        for t in ex.summary()["trials"]:
            for c in t["contacts"]:
                assert 0.25 * TARGET_N < c["impact_force_n"] < 2.0 * TARGET_N, (seed, t["index"], c["name"],
                                                                               c["impact_force_n"])


def test_learning_makes_the_force_error_no_worse_than_trial_1(five_trials):
    s = five_trials.summary()["trials"]
    for j, name in enumerate(NAMES):
        errors = np.abs([t["contacts"][j]["force_error_n"] for t in s])
        print(name, "force error per trial [N]", np.round(errors, 2))
        assert np.mean(errors[2:]) <= errors[0] + 0.5, name  # 0.5 N: the sensor noise's worth


def test_framework_against_reactive_and_cautious_on_the_same_seed(five_trials, baselines):
    fw = five_trials.records[-1]
    reactive, cautious = baselines["reactive"].records[0], baselines["cautious"].records[0]
    peak = lambda r: max(c.impact_force_n for c in r.contacts)  # noqa: E731
    print(f"peak impact {peak(fw):.1f} vs reactive {peak(reactive):.1f} N; jerk {fw.peak_jerk_mps3:.0f} vs "
          f"{reactive.peak_jerk_mps3:.0f}; time {fw.completion_time_s:.2f} vs cautious {cautious.completion_time_s:.2f} s")
    assert reactive.status == cautious.status == "ok"
    # The paper's H3 claim: fewer and lower impacts, and smooth transitions. Reactive (impedance
    # control at P's speed that stops at contact) meets the wall slowly by the geometry (P ends
    # just past it), so its jerk is the bar (its worst: the obstacle's release at detection). The
    # framework's friction feed-forward at full strength at a mode switch made it 1,339 against
    # 404; releasing the wall at detection, 398 (the wall's impact at the 0.10 m/s 8 N needed).
    assert peak(fw) <= 0.7 * peak(reactive)                            # seed 0: 7.9 vs 19.0 N
    assert fw.peak_jerk_mps3 <= 0.95 * reactive.peak_jerk_mps3         # 359 vs 403 m/s^3
    assert fw.completion_time_s <= 0.75 * cautious.completion_time_s   # 7.51 vs 15.95 s


def test_the_last_trial_is_as_smooth_as_reactive_in_seeds_0_to_2(five_trials, other_seeds, baselines):
    """H3's smoothness over seeds: the framework's last trial has peak jerk and peak acceleration
    at or below the reactive baseline's (which learns nothing: its first trial on the seed).
    Seeds 0-19 (benchmarks/bench_seeds.py): below in all 20, jerk 349-377 against 403-406 m/s^3
    (at most 93 % of it), acceleration 1.94-2.07 against 2.59-2.60 m/s^2. The framework's peak
    is the wall's impact, proportional to the speed it is met at (~3.9e3 m/s^3 per m/s); released
    at detection, the wall needed ~0.10 m/s for 8 N and the peak was within +- 2 % of reactive's
    (above it in 5 of 20 seeds); kept pressed (the next test), 8 N takes ~0.094 m/s."""
    reactive = {0: baselines["reactive"], **{seed: run(seed, 1, "reactive") for seed in SEEDS}}
    for seed, ex in all_runs(five_trials, other_seeds).items():
        fw, base = ex.records[-1], reactive[seed].records[0]
        print(f"seed {seed}: jerk {fw.peak_jerk_mps3:.0f} vs {base.peak_jerk_mps3:.0f} m/s^3, acceleration "
              f"{fw.peak_acceleration_mps2:.2f} vs {base.peak_acceleration_mps2:.2f} m/s^2")
        assert fw.peak_jerk_mps3 <= base.peak_jerk_mps3, seed
        assert fw.peak_acceleration_mps2 <= base.peak_acceleration_mps2, seed


def test_the_framework_keeps_the_force_of_a_contact_met_sliding_and_reactive_lets_go(five_trials, baselines):
    # Wall and obstacle are met sliding on earlier contacts: detected once they stop the tool, they
    # carry their whole impact then. Until the press the framework force-controls the new normal
    # at that force (released at 0 N, seed 0's wall fell 9.0 -> 3.5 N in a millisecond, the impact
    # ended there and the wall needed 0.10 m/s for 8 N, as jerky as reactive's worst); reactive
    # releases it (0 N), then presses (seed 0: wall 10.4 -> 1.3 N, obstacle 23.5 -> 0.5 N).
    def kept(rec):
        s, out = rec.series, {}
        for c, axis in zip(rec.contacts, (2, 1, 0)):   # table z, wall y, obstacle x
            k = int(np.searchsorted(s["t"], c.time_s))
            f = np.abs(s["force"][:, axis])
            out[c.name] = float(f[k:k + 20].min() / f[k - 1])
        return out
    fw, reactive = kept(five_trials.records[-1]), kept(baselines["reactive"].records[0])
    print("force kept over 20 ms after detection (fraction): framework", fw, "reactive", reactive)
    assert fw["wall"] > 0.8 and fw["obstacle"] > 0.8, fw
    assert reactive["wall"] < 0.3 and reactive["obstacle"] < 0.3, reactive


def test_reactive_switches_to_low_gains_only_on_contact_and_cautious_stays_in_them(baselines):
    r = baselines["reactive"].records[0]
    first = r.contacts[0].time_s
    t, alpha = r.series["t"], r.series["alpha"]
    assert np.all(alpha[t < first - 1e-9] == 0.0)          # no prediction: default gains until contact
    after = (t > first + 1e-6) & (t < first + 0.1)
    assert after.any() and np.all(alpha[after] == 1.0)     # a hard switch on detection
    assert r.transition_time_s < 0.5 * r.completion_time_s
    c = baselines["cautious"].records[0]
    assert np.all(c.series["alpha"] == 1.0)                 # the whole path in the transition phase
    assert c.transition_time_s == pytest.approx(c.completion_time_s, abs=2e-3)


def test_baselines_learn_nothing_and_plan_every_trial_like_the_first():
    task = load_task("approach")
    initial = Learned.initial(task).to_dict()
    for kind in ("reactive", "cautious"):
        ex = Experiment(task, kind)
        ex.run(2)
        s = ex.summary()
        assert [t["status"] for t in s["trials"]] == ["ok", "ok"], kind
        assert all(t["contacts"][0]["detected"] for t in s["trials"])
        assert s["learned"] == initial, kind
        a, b = (t["contacts"][0] for t in s["trials"])
        assert a["belief_mean_m"] == b["belief_mean_m"] and a["belief_std_m"] == b["belief_std_m"]
        assert a["approach_velocity_mps"] == b["approach_velocity_mps"] == task.contacts[0].approach_velocity_mps


def test_the_reactive_baseline_completes_a_second_trial(baselines):
    # Issue 14 item 5: it used to diverge from trial 2 on (225 N on the wall).
    ex = baselines["reactive"]
    rec = ex.run_trial()
    assert rec.status == "ok", rec.status
    assert max(c.impact_force_n for c in rec.contacts) < 50.0


def test_resume_after_trial_2_equals_the_uninterrupted_run(tmp_path, five_trials):
    """Stopped after trial 2 (saved state.json, as headless and the app write it) and resumed for 2
    more: the trials equal the uninterrupted run's to the last bit, so every contact mode's forward
    model (table, table+wall, ...) and all learning round-tripped."""
    ex = run(0, 2)
    rundir.write_run(ex, tmp_path, 5)
    saved = json.loads((tmp_path / rundir.STATE_FILE).read_text())
    assert {"table", "table+wall"} <= set(saved["forward_model"]["models"])
    assert all(m["n_updates"] > 200 for k, m in saved["forward_model"]["models"].items() if k != "obstacle+table+wall")
    resumed, _ = rundir.load_run(tmp_path)
    assert resumed.forward_model.to_dict() == ex.forward_model.to_dict()
    assert resumed.learned.to_dict() == ex.learned.to_dict()
    resumed.run(2)
    assert resumed.trials == five_trials.trials[:4]


def test_sticky_surfaces_slide_to_their_contacts_without_false_detections(tmp_path):
    # Friction 0.5 on table and wall: sliding on both resists with ~5 N, above the 3 N contact
    # threshold. What keeps that from reading as the next contact: a detection needs the tool to
    # lag the path (friction lets it follow), none is taken in a slide's first cm, and the force is
    # measured against what sliding leaves (the forward model's friction prediction and the
    # detector's baseline; either alone suffices here: without the prediction, at friction 0.5 and
    # 0.8, the same surfaces are found and impacts differ by < 1 N).
    from cc_viz.model.scene import SCENES_DIR
    from cc_viz.task.load import task_from_dict

    xml = (SCENES_DIR / "table_wall_obstacle.xml").read_text()
    xml = xml.replace('friction="0.3 0.005 0.0001"', 'friction="0.5 0.005 0.0001"')
    xml = xml.replace('friction="0.2 0.005 0.0001"', 'friction="0.5 0.005 0.0001"')
    (tmp_path / "sticky.xml").write_text(xml)
    d = load_task("three_contacts").to_dict()
    d["environment"] = str(tmp_path / "sticky.xml")
    ex = Experiment(task_from_dict(d, "sticky"))
    ex.run(4)
    for t in ex.trials:
        assert t.status == "ok", t.status
        for c in t.contacts:
            assert c.detected and c.surface == c.name, (t.index, c.name, c.surface)
            assert c.impact_force_n <= 2 * c.target_force_n or t.index == 1, (t.index, c.name)
