"""Closed-loop trials with learning on the built-in zigzag (the paper's H1) and a contact that never comes.

Geometry of cc_viz/scenes/zigzag.toml: table top at z = 0, the tool tip's centre stops at z = 0.015; the
first valley (z = 0.10) ends at t = 2.0 s, the real approach starts at t = 3.5 s.
"""

import numpy as np
import pytest

import oracles
from cc_viz.belief import region
from cc_viz.learning.experiment import Experiment
from cc_viz.model.sim import Simulator
from cc_viz.model.truth import Truth
from cc_viz.task.load import load_task, task_from_dict
from cc_viz.trial.trial import Trial
import step_calls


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
    # Leaving the region after the first valley without contact blends back out (the path only
    # grazes out of the wide initial region at z = 0.2, so alpha dips before it re-enters).
    rec = zigzag_runs.records[0]
    t, alpha = rec.series["t"], rec.series["alpha"]
    first, second = (e["time_s"] for e in s[0]["region_entries"][:2])
    between = (t > first) & (t < second)
    print("alpha between the two region entries of trial 1: min", alpha[between].min())
    assert alpha[between].min() < 0.9, "no blend back out after the first valley"  # seed 0: 0.78
    # The belief of every trial is the closed-form posterior of the prior and the measurements
    # before it (not just "shrinking"), and the approach velocity the learning rule's.
    oracles.assert_learning_matches_oracles(zigzag_runs.summary())
    stds = [max(t["contacts"][0]["belief_std_m"]) for t in s]
    assert stds[1] < 0.1 * stds[0]
    # README: completion 10.7 -> 6.7 s, tracking error vs P's timeline 6.8 -> 0.3 cm.
    assert s[2]["completion_time_s"] <= 0.8 * s[0]["completion_time_s"]
    assert s[2]["timeline_error_m"] <= 0.25 * s[0]["timeline_error_m"]
    assert s[2]["transition_time_s"] < 0.5 * s[0]["transition_time_s"]


def test_contact_positions_are_measured_where_the_table_is(zigzag_runs):
    for r in zigzag_runs.records:
        c = r.contacts[0]
        assert c.surface == "table"
        assert abs(c.true_position_m[2] - 0.015) < 0.003          # tip centre one radius above z = 0
        assert np.linalg.norm(c.measured_position_m - c.true_position_m) < 0.005  # encoder noise only
    mean = zigzag_runs.learned.filters["table"].belief.mean
    assert abs(mean[2] - 0.015) < 0.003


def test_each_phase_runs_with_its_own_controllers_gains(zigzag_runs):
    # The stiffness the law applied, recorded every step: in the transition phase the transition
    # controller's (the task's transition_stiffness), in the default phase the default
    # controller's (translational axes times the forward model's scale: one factor on all three,
    # in [1, max_scale]), and on every step the two blended by alpha as the torques are (Eq. 6;
    # exactly so on the rotational axes, which the scale leaves alone).
    from cc_viz.control.forward_model import AdaptationConfig
    from cc_viz.control.phases import BLENDING, DEFAULT, TRANSITION

    c = zigzag_setup().controller
    k1, k2 = np.array(c.stiffness), np.array(c.transition_stiffness)
    assert np.all(k1 > 2 * k2)                                   # (gains to tell apart)
    s = zigzag_runs.records[0].series  # trial 1: the transition phase in the first valley and before contact
    k, alpha, phase = s["stiffness"], s["alpha"][:, None], s["phase"]
    assert min(np.count_nonzero(phase == p) for p in (DEFAULT, BLENDING, TRANSITION)) > 300
    assert np.all(k[phase == TRANSITION] == k2)
    scale = k[phase == DEFAULT, :3] / k1[:3]
    assert np.all(k[phase == DEFAULT, 3:] == k1[3:])
    assert np.all(scale >= 1.0) and np.all(scale <= AdaptationConfig().max_scale)
    np.testing.assert_allclose(scale, np.repeat(scale[:, :1], 3, axis=1), rtol=1e-12)
    np.testing.assert_allclose(k[:, 3:], (1 - alpha) * k1[3:] + alpha * k2[3:], rtol=1e-12)
    blend = phase == BLENDING
    assert np.all(k[blend, :3] > k2[:3]) and np.all(k[blend, :3] < AdaptationConfig().max_scale * k1[:3])


def test_a_tasks_own_measurement_and_process_noise_reach_its_beliefs():
    # The built-in tasks all keep the default noise (measurement_std_m 0.001, process_std_m
    # 0.002); this one has its own (4 mm, 1 cm): every trial's belief must be the oracles' closed
    # form with R's floor and Q from these numbers.
    d = load_task("approach").to_dict()
    d["contact"][0].update(measurement_std_m=0.004, process_std_m=0.01)
    ex = Experiment(task_from_dict(d, "approach (own noise)"))
    ex.run(3)
    summary = ex.summary()
    assert all(t["status"] == "ok" and t["contacts"][0]["detected"] for t in summary["trials"])
    assert all(t["contacts"][0]["measurement_std_m"] >= 0.004 for t in summary["trials"])
    oracles.assert_learning_matches_oracles(summary)


def test_a_trial_whose_hold_fell_short_keeps_its_online_learning():
    # The hold is judged from the simulator's record, which no learning may read: a trial whose
    # hold fell short teaches as an ok one, its forward model's online learning kept; an aborted
    # one's is undone.
    for status, kept in (("ok, hold short: table 1.0 N of 5 N", True), ("aborted: torques saturated for 50 ms", False)):
        ex = Experiment(load_task("approach"))
        rec = ex.new_trial().run()
        assert rec.status == "ok"
        rec.status, learned = status, ex.forward_model
        ex.learn(rec)
        assert (ex.forward_model is learned) == kept, status
        assert ex.trials[-1].contacts[0].learned.belief_update == "fused"


def test_framework_beats_reactive_impact_and_cautious_time():
    """Asked for a softer impact than reactive's at P's speed (5 N; reactive meets the table with
    ~8.6 N), the framework makes it, with less jerk, and is still faster than cautious. (At
    zigzag's own 8 N the framework must hit about as hard as reactive does.)"""
    d = zigzag_setup().to_dict()
    d["contact"][0]["target_force_n"] = 5.0
    task = task_from_dict(d, "zigzag(5 N)")
    fw = Experiment(task).run(2)[-1]
    reactive = Experiment(task, "reactive").run(1)[0]
    cautious = Experiment(task, "cautious").run(1)[0]
    print(f"impact force framework {fw.contacts[0].impact_force_n:.1f} N, reactive {reactive.contacts[0].impact_force_n:.1f} N; "
          f"jerk {fw.peak_jerk_mps3:.0f} vs {reactive.peak_jerk_mps3:.0f} m/s^3; "
          f"time {fw.completion_time_s:.2f} s vs cautious {cautious.completion_time_s:.2f} s")
    assert abs(fw.contacts[0].impact_force_n - 5.0) < 1.0  # seed 0: 4.9 N
    assert fw.contacts[0].impact_force_n <= 0.8 * reactive.contacts[0].impact_force_n  # 4.9 vs 8.6 N
    assert fw.peak_jerk_mps3 <= 0.8 * reactive.peak_jerk_mps3  # 123 vs 181 m/s^3
    assert fw.completion_time_s <= 0.8 * cautious.completion_time_s


def test_same_seed_same_numbers_other_seed_other_noise():
    a = Experiment(zigzag_setup(seed=4))
    b = Experiment(zigzag_setup(seed=4))
    c = Experiment(zigzag_setup(seed=5))
    ra, rb, rc = a.run(1)[0], b.run(1)[0], c.run(1)[0]
    assert a.summary_json() == b.summary_json()
    np.testing.assert_array_equal(ra.series["force"], rb.series["force"])
    # There is noise, and the seed drives it: the encoders' reading differs from the truth (by
    # encoder noise: 2e-5 rad per joint is ~10-100 um at the tip) and from the other seed's.
    for r in (ra, rc):
        err = np.linalg.norm(r.contacts[0].measured_position_m - r.contacts[0].true_position_m)
        assert 2e-6 < err < 5e-4, err
    assert not np.array_equal(ra.contacts[0].measured_position_m, rc.contacts[0].measured_position_m)
    assert a.summary()["trials"][0]["contacts"][0]["impact_force_n"] != c.summary()["trials"][0]["contacts"][0][
        "impact_force_n"]


def test_sensor_noise_has_the_tasks_standard_deviation_and_follows_the_seed(table_scene):
    task = load_task("zigzag")
    q0 = Experiment(task).q_start
    sims = [Simulator(table_scene, q0, ft_noise_n=task.noise.ft_force_n, encoder_noise_rad=task.noise.encoder_rad,
                      seed=s) for s in (4, 4, 5)]
    forces = [np.array([s.measured_force() for _ in range(2000)]) for s in sims]
    angles = [np.array([s.measured_joint_angles() for _ in range(2000)]) for s in sims]
    true_force = table_scene.external_force_world(sims[0].data)
    q_true = Truth(sims[0]).joint_state()[0]
    np.testing.assert_allclose((forces[0] - true_force).std(0), task.noise.ft_force_n, rtol=0.1)
    np.testing.assert_allclose((angles[0] - q_true).std(0), task.noise.encoder_rad, rtol=0.1)
    np.testing.assert_array_equal(forces[0], forces[1])
    assert not np.allclose(forces[0], forces[2])


def test_noise_drawn_ahead_is_the_stream_one_draw_a_step_gives(table_scene):
    """The sensor noise is drawn a block of readings at a time (a row each: F/T, then encoders);
    readings of either sensor in any order, across block ends and a reseed, must each take the
    next row of the one stream of standard normals, scaled by the sensors' standard deviations."""
    from cc_viz.model import sim as sim_mod

    s = Simulator(table_scene, ft_noise_n=0.3, encoder_noise_rad=0.002, seed=7)
    ref = np.random.default_rng(7)
    true_f, q_true = s.true_force().copy(), Truth(s).joint_state()[0]
    rng = np.random.default_rng(1)
    for k in range(3 * sim_mod.NOISE_BLOCK + 5):  # crosses block ends, both sensors read
        if k == 2 * sim_mod.NOISE_BLOCK + 2:
            s.reset(q_true, seed=(7, 1))
            ref = np.random.default_rng((7, 1))
        row = ref.standard_normal(10)
        if rng.random() < 0.3 or k == sim_mod.NOISE_BLOCK - 1:
            np.testing.assert_array_equal(s.measured_joint_angles(), q_true + row[3:] * 0.002)
        else:
            np.testing.assert_array_equal(s.measured_force(), true_f + row[:3] * 0.3)


def test_the_controller_sees_the_encoders_noise(table_scene):
    """A trial's step reads its own row's encoder noise: the controller's joint angles are the
    true ones plus the task's encoder noise (std within 10 % over a trial), and its tool position
    is the forward kinematics of that reading (Pinocchio at the noisy angles; to first order in the
    noise, 1e-4 rad: 5e-8 m)."""
    d = load_task("zigzag").to_dict()
    d["noise"]["encoder_rad"] = 1e-4
    ex = Experiment(task_from_dict(d))
    trial = ex.new_trial()
    qs, q_true, ps = [], [], []
    while trial.status is None and len(qs) < 600:
        trial.advance(1)
        qs.append(trial.s["q"].copy())
        ps.append(trial.terms[0]["p"].copy())
        q_true.append(Truth(ex.sim).joint_state()[0])
    err = np.array(qs[1:]) - np.array(q_true[:-1])  # the step's reading is of the state before it
    np.testing.assert_allclose(err.std(0), 1e-4, rtol=0.1)
    assert np.abs(err.mean(0)).max() < 2e-5
    for q, p in zip(qs[::97], ps[::97]):
        np.testing.assert_allclose(p, ex.dyn.forward(q)[0], atol=5e-8)


def test_a_trial_that_never_meets_its_contact_times_out():
    d = load_task("zigzag").to_dict()
    d["segment"] = [{"position_m": [0.45, 0, 0.25], "duration_s": 1.0, "contact": "table"}]  # never reaches it
    d["controller"]["timeout_s"] = 2.0
    rec = Experiment(task_from_dict(d, "never")).run(1)[0]
    assert rec.status.startswith("timeout after 2.0 s: contact 'table' never detected"), rec.status
    assert not rec.contacts[0].detected


def test_a_contact_not_found_within_the_late_limit_is_missed():
    """P ends 18.5 cm above the table, believed to be there: the search goes on down at the
    approach velocity for late_limit_m (15 cm) and stops, 3.5 cm short of the table."""
    d = load_task("zigzag").to_dict()
    d["segment"] = [{"position_m": [0.45, 0, 0.2], "duration_s": 1.0, "contact": "table"}]
    d["contact"][0]["guess_m"] = [0.45, 0.0, 0.2]
    rec = Experiment(task_from_dict(d, "short")).run(1)[0]
    assert rec.status == "missed: contact 'table' not found within 0.15 m past its segment's end", rec.status
    assert not rec.contacts[0].detected
    assert 0.2 - 0.15 - 0.005 < rec.series["p"][-1][2] < 0.2 - 0.15 + 0.005   # the search's end


@pytest.mark.parametrize("guess_z, entered", [(-0.04, False), (0.09, True)])
def test_early_and_late_contacts_end_the_segment_and_the_belief_moves_towards_them(guess_z, entered):
    # (P here runs on to z = -0.09, so the guess below the table is not past P's end: a contact
    # believed past P's end is approached at v2 from P's end, see the next test; and T = 0.1 s, so
    # the blend towards that region has not begun when the table comes.)
    # A confident but wrong guess: 5.5 cm below the table (the table comes early, before the
    # region: found at default speed, with the default controller) or 7.5 cm above it (the path
    # leaves the region without contact on the segment that ends in it: the table comes late and
    # is met at the approach velocity in the transition phase, no blend back out). Either way the
    # trial finishes and the belief moves to where the table really is.
    d = load_task("approach").to_dict()
    d["contact"][0].update(guess_m=[0.45, 0.0, guess_z], std_m=[0.004] * 3)
    d["segment"][0]["position_m"][2] = -0.09
    d["controller"]["transition_time_s"] = 0.1  # the blend towards a region 4 cm down starts below the table
    ex = Experiment(task_from_dict(d, "wrong guess"))
    rec = ex.run_trial()
    c = rec.contacts[0]
    k = int(round(c.time_s / 0.001)) - 10
    assert rec.status == "ok" and c.detected and c.surface == "table"
    assert c.entered_region == entered
    if entered:  # late: met in the transition phase at the approach velocity
        assert rec.series["alpha"][k] == pytest.approx(1.0) and not c.reflex
        assert c.touch_velocity_mps == pytest.approx(c.approach_velocity_mps, rel=0.05)
    else:  # early: hit with the default controller, harder than the planned 0.1 m/s approach would
        assert rec.series["alpha"][k] < 1e-9
        assert c.impact_force_n > 10.0
    # A detection this far outside a 4 mm belief widens it by the innovation's outer product
    # before it is fused (issue 14): the oracle rebuilds that in closed form, and the belief
    # then sits at the measurement, not 20 % of the way back towards the wrong guess.
    s = ex.summary()
    assert s["trials"][0]["contacts"][0]["belief_update"] == "widened"
    oracles.assert_learning_matches_oracles(s)
    before = abs(guess_z - 0.015)
    after = abs(ex.learned.filters["table"].belief.mean[2] - 0.015)
    assert after < 0.05 * before, (before, after)


def test_a_contact_believed_past_the_end_of_p_is_approached_at_v2_from_there():
    # The table moved 4 cm down (belief there, tight): P ends 2 cm above it. The framework reaches
    # the approach velocity at P's end and searches on at it, never stopping in between.
    d = load_task("approach").to_dict()
    d["contact"][0].update(guess_m=[0.45, 0.0, -0.025], std_m=[0.003] * 3)
    d["segment"][0]["position_m"][2] = 0.035  # P ends 2 cm above the table (and 6 cm above the belief)
    rec = Experiment(task_from_dict(d, "past the end")).run_trial()
    c = rec.contacts[0]
    assert rec.status == "ok" and c.detected and c.surface == "table" and c.entered_region
    v2 = d["contact"][0]["approach_velocity_mps"]
    assert c.touch_velocity_mps == pytest.approx(v2, rel=0.1)       # met at the approach velocity
    s = rec.series
    past_end = (s["p_cmd"][:, 2] <= 0.0351) & (s["t"] < c.touch_time_s)  # from P's end to first touch
    assert past_end.sum() > 50                                         # the search past P's end ran
    assert s["v_plan"][past_end].min() > 0.8 * v2, s["v_plan"][past_end].min()  # never stopped at P's end


def test_a_contact_made_stays_under_force_control_when_the_next_segment_names_no_axis():
    # After the table the hold segment lists no force axis: the contact's normal stays under force
    # control anyway, pressing with Settings.hold_force_n (5 N), not held by position.
    d = load_task("approach").to_dict()
    d["segment"][1].update(force_axes=[], force_n=[0.0, 0.0, 0.0], duration_s=1.0)
    rec = Experiment(task_from_dict(d, "hold without axes")).run_trial()
    c = rec.contacts[0]
    assert rec.status == "ok" and c.detected
    s = rec.series
    hold = s["t"] > c.time_s + 0.6      # settled: stable contact (0.15 s) and the blend out (0.4 s)
    fz = s["force"][hold, 2]            # the force the tool applies on the table (down: negative)
    assert hold.sum() > 300
    assert abs(fz.mean() + 5.0) < 0.7, fz.mean()


def approach_with(segment=None, controller=None, **contact):
    d = load_task("approach").to_dict()
    d["segment"][0].update(segment or {})
    d["controller"].update(controller or {})
    d["contact"][0].update(contact)
    return task_from_dict(d, "approach (edited)")


def test_a_contact_beyond_the_segments_end_is_found_by_extending_it_at_the_approach_velocity():
    # The segment ends 1 cm above where the table stops the tip; the belief is right, so the
    # segment's end lies inside the region and the path is there at the approach velocity.
    ex = Experiment(approach_with(segment={"position_m": [0.45, 0.0, 0.025]}, guess_m=[0.45, 0.0, 0.015],
                                  std_m=[0.004] * 3))
    trial = ex.new_trial()
    t_end = trial.seg_timing.t_end
    rec = trial.run()
    c = rec.contacts[0]
    assert rec.status == "ok" and c.detected and c.surface == "table", rec.status
    assert c.time_s > t_end + 0.05                     # found past the end of the plan ...
    assert abs(c.true_position_m[2] - 0.015) < 0.003   # ... on the table, 1 cm beyond P's end
    k = int(np.searchsorted(rec.series["t"], c.time_s)) - 20
    assert rec.series["v_plan"][k] == pytest.approx(c.approach_velocity_mps)


def test_a_contact_beyond_the_segments_end_is_found_even_when_the_belief_is_wrong():
    # Issue 14 item 10: the extension used to move at the plan's last speed, 0 at P's end: timeout.
    ex = Experiment(approach_with(segment={"position_m": [0.45, 0.0, 0.025]}, guess_m=[0.45, 0.0, 0.3],
                                  std_m=[0.004] * 3, controller={"timeout_s": 6.0}))
    rec = ex.run_trial()
    assert rec.status == "ok" and rec.contacts[0].detected, rec.status


def test_the_tool_arrives_at_the_approach_velocity():
    # The retimed plan reaches v2 at p_c and keeps it: the measured tip speed just before contact
    # is the approach velocity, not P's nominal (min-jerk) speed there.
    for v2 in (0.04, 0.1):
        rec = Experiment(approach_with(approach_velocity_mps=v2)).run_trial()
        c = rec.contacts[0]
        t = rec.series["t"]
        before = (t > c.time_s - 0.1) & (t < c.time_s - 0.02)
        nominal = rec.series["v_nominal"][before]
        print(v2, rec.series["v"][before].mean(), nominal.mean())
        np.testing.assert_allclose(rec.series["v"][before], v2, rtol=0.05)
        np.testing.assert_allclose(rec.series["v_plan"][before], v2, rtol=1e-9)


def test_detection_waits_out_the_debounce():
    for debounce in (0.004, 0.03):
        rec = Experiment(approach_with(controller={"debounce_s": debounce})).run_trial()
        c = rec.contacts[0]
        t, fz = rec.series["t"], -rec.series["force"][:, 2]     # force on the table (true), +z down
        first = t[np.argmax(fz > 3.0 + 1.5)]                    # surely above the threshold despite 0.3 N noise
        print(debounce, first, c.time_s)
        assert c.time_s >= first + debounce - 0.004
        assert c.time_s <= first + debounce + 0.004


def test_the_forward_models_stiffness_scale_reaches_the_control_law():
    # Variable impedance: the default law runs with the forward model's current stiffness scale.
    # Where the scale is up, the applied torque is the default law's at that scale, not at 1:
    # after each step (one at a time) its torque is compared with the default law at the
    # step's state (its record and terms) from the law's state before the step.
    seen = []  # (the scale, |u - law at the scale|, |u - law at scale 1|) on default-only steps
    trial = Experiment(load_task("approach")).new_trial()
    law_before, u = trial.law.copy(), np.empty(7)
    while trial.advance(1):
        s = trial.s
        scale = float(s["scale"])
        assert scale == trial.fm.stiffness_scale  # the forward model's, handed back after the call
        if s["alpha"] == 0.0 and (scale > 1.05 or len(seen) % 50 == 0):
            d = []
            for k in (scale, 1.0):
                law = law_before.copy()
                step_calls.law_torque(s, trial.terms[0], law[0], k, u, np.empty(6))
                d.append(np.abs(s["u"] - u).max())
            seen.append((scale, *d))
        law_before = trial.law.copy()
    scale, at_scale, at_one = np.array(seen).T
    assert trial.status == "ok" and len(seen) > 100
    assert at_scale.max() <= 1e-9
    assert scale.max() > 1.05, "the impact's prediction error must stiffen the default controller"
    assert np.all(at_one[scale > 1.05] > 1e-6)


def test_the_result_holds_the_detectors_numbers_after_every_call():
    # The compiled step goes on through the peak and impact events (deferrable) and the trial
    # completes them after the call: after each call the contact's result holds the detector's
    # peak and impact, in runs of one step and of many.
    for chunk in (1, 37):
        trial = Experiment(load_task("approach")).new_trial()
        checked = 0
        while trial.advance(chunk):
            d = trial.detector
            if d is not None:
                D, r = d.state[0], d.r
                assert r.peak_force_n == D["peak"]
                assert np.array_equal([r.impact_force_n], [D["impact"]], equal_nan=True)
                checked += bool(D["touched"])
        assert trial.status == "ok" and checked >= 100 // chunk  # calls in the touch's 150 ms
        c = trial.record().contacts[0]
        assert c.detected and c.peak_force_n > 0 and c.impact_force_n > 0


def test_impact_pairs_record_the_velocity_each_trial_used():
    ex = Experiment(load_task("approach"))
    for v in (0.03, 0.09):
        ex.run_trial({"table": v})
    model = ex.learned.impact["table"]
    # Each pair's velocity is the speed measured along the approach at first touch (issue 14),
    # close to the command but not the command itself.
    touch = [t.contacts[0].touch_velocity_mps for t in ex.trials]
    np.testing.assert_array_equal(model.velocities, touch)
    np.testing.assert_allclose(touch, [0.03, 0.09], rtol=0.05)
    assert all(v != c for v, c in zip(touch, (0.03, 0.09)))
    np.testing.assert_array_equal(model.forces, [t.contacts[0].impact_force_n for t in ex.trials])
    assert model.forces[1] > 2 * model.forces[0]       # three times faster hits much harder


def test_along_motion_axes_replaces_only_the_force_controlled_coordinates():
    b = region.Belief(mean=[0.4, 0.2, 0.015], cov=np.diag([1e-4, 4e-4, 9e-6]))
    path = np.column_stack([np.linspace(0.3, 0.5, 5), np.full(5, 0.1), np.full(5, 0.013)])
    before = path.copy()
    out = region.along_motion_axes(path, b, np.array([False, False, True]))
    np.testing.assert_array_equal(path, before)             # a copy: the path is not changed
    np.testing.assert_array_equal(out[:, :2], path[:, :2])
    np.testing.assert_array_equal(out[:, 2], 0.015)
    out = region.along_motion_axes(path, b, np.array([False, True, True]))
    np.testing.assert_array_equal(out[:, 0], path[:, 0])
    np.testing.assert_array_equal(out[:, 1:], np.tile([0.2, 0.015], (5, 1)))
    np.testing.assert_array_equal(region.along_motion_axes(path, b, np.zeros(3, bool)), path)
    # Pressing 2 mm into the table puts P 2 mm below a belief with a 1 mm std (3 mm in lambda = 9):
    # outside the region on P, inside along the motion axes.
    tight = region.Belief(mean=[0.4, 0.1, 0.015], cov=np.diag([1e-4, 1e-4, 1e-6]))
    assert not region.in_region(path[2], tight, 2.0)
    assert region.in_region(region.along_motion_axes(path, tight, np.array([False, False, True]))[2], tight, 2.0)
    with pytest.raises(ValueError, match="force_axes"):
        region.along_motion_axes(path, b, np.array([True, False]))


def test_old_trials_keep_a_thinned_copy_of_their_series_not_the_full_arrays():
    from cc_viz.learning.experiment import KEEP_FULL_SERIES, THIN_OLD_SERIES

    ex = Experiment(load_task("approach"))
    ex.run(KEEP_FULL_SERIES + 2)
    first, old, *latest = ex.records
    assert all(len(r.series["t"]) > 2000 for r in (first, *latest))  # full 1 kHz series
    n = len(old.series["t"])
    full = int(round(old.completion_time_s / 0.001))
    assert n == -(-full // THIN_OLD_SERIES)  # every 20th sample ...
    for key, arr in old.series.items():
        assert arr.base is None, key          # ... in its own memory: the 1 kHz arrays are freed
    assert ex.trials[1].completion_time_s == old.completion_time_s  # the metrics are all kept


def test_blending_is_smooth_in_the_closed_loop():
    # Eq. 6 mixes the two laws continuously: while blending (and when the blend starts or ends)
    # no joint torque jumps. The two laws' outputs differ by ~1 Nm; a blend with alpha and
    # 1 - alpha swapped jumps by that much at each end of every window (measured: 1.5 Nm).
    torques = []  # the torque of each step (the step's record after it)
    trial = Experiment(zigzag_setup()).new_trial()
    while trial.advance(1):
        torques.append(trial.s["u"].copy())
    rec = trial.record()
    assert rec.status == "ok" and len(torques) == len(rec.series["t"])
    jumps = np.abs(np.diff(np.array(torques), axis=0)).max(1)   # per step [Nm]
    phase = rec.series["phase"][1:]
    assert np.count_nonzero(phase == 1) > 500                     # it did blend (several windows)
    free = phase <= 1                                             # default and blending, no contact
    print("largest torque step while blending", jumps[phase == 1].max(), "default", jumps[phase == 0].max())
    assert jumps[free].max() < 0.5


# ---------------------------------------------------------------------- running in chunks
def _trials(task, controller: str, n: int, runner):
    """n trials of an Experiment, each run by runner(trial) and learned from; the records and the
    Experiment."""
    ex = Experiment(task, controller=controller)
    records = []
    for _ in range(n):
        trial = ex.new_trial()
        runner(trial)
        records.append(trial.record())
        ex.learn(records[-1])
    return records, ex


def _by_step(trial: Trial) -> None:
    while trial.step():
        pass


def _by_advance(chunk: int):
    def run(trial: Trial) -> None:
        while trial.advance(chunk) == chunk:
            pass
    return run


def _differences(a, b) -> list:
    """Where two lists of TrialRecords differ (empty: the same to the bit)."""
    import dataclasses

    out = []
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        for f in dataclasses.fields(x):
            if f.name == "series":
                for k in x.series:
                    if not np.array_equal(x.series[k], y.series[k], equal_nan=True):
                        out.append((i, k))
            elif f.name == "contacts":
                for cx, cy in zip(x.contacts, y.contacts, strict=True):
                    if repr(cx) != repr(cy):  # every field, NaN included (repr of floats is exact)
                        out.append((i, cx.name, repr(cx), repr(cy)))
            elif repr(getattr(x, f.name)) != repr(getattr(y, f.name)):
                out.append((i, f.name, getattr(x, f.name), getattr(y, f.name)))
    return out


@pytest.mark.parametrize("chunk", [7, 250, 1 << 30])
def test_advance_in_chunks_is_the_same_trial(chunk):
    # A chunk ends a compiled call anywhere (before a window, inside the impact window, ...): the
    # trial is the one of single steps (Trial.step) to the bit, and so is what is learned from it.
    task = load_task("approach")
    slow, ex_slow = _trials(task, "framework", 2, _by_step)
    fast, ex_fast = _trials(task, "framework", 2, _by_advance(chunk))
    assert [r.status for r in fast] == ["ok", "ok"]
    assert _differences(slow, fast) == []
    assert repr(ex_slow.state()) == repr(ex_fast.state())


def test_advance_does_fewer_steps_than_asked_only_when_the_trial_is_over():
    trial = Experiment(load_task("approach")).new_trial()
    counts = []
    while True:
        counts.append(trial.advance(500))
        if counts[-1] < 500:
            break
        assert trial.status is None or trial.status == "ok"
    assert trial.status == "ok" and trial.advance(10) == 0 and not trial.step()
    assert sum(counts) == len(trial.record().series["t"])  # every step it did, recorded once


def test_the_hold_target_is_where_the_encoders_say_the_tool_stopped():
    """Only what a robot knows: after a contact the reference holds at the forward kinematics of
    the noisy encoders (here 1 mrad, ~1 mm at the tip), not at the simulator's true position."""
    d = load_task("approach").to_dict()
    d["noise"] = {"ft_force_n": 0.3, "encoder_rad": 1e-3}
    tr = Experiment(task_from_dict(d, "noisy encoders")).new_trial()
    name = tr.order[0]
    while not tr.results[name].detected:
        assert tr.step()
    off = np.linalg.norm(tr.p_target - Truth(tr.sim).ee_position())
    print(f"hold target {off * 1000:.2f} mm from the true position")
    assert 1e-4 < off < 0.005


def test_the_compiled_step_reads_the_wrist_force_with_the_tasks_noise():
    """In free space the true force is zero, so what the step measures is the sensor's noise: its
    std per axis is the task's ft_force_n (0.3 N), the seed's draws."""
    tr = Experiment(zigzag_setup(seed=4)).new_trial()
    samples = []
    for _ in range(400):
        assert tr.step()
        np.testing.assert_array_equal(tr.s["f_true"], 0.0)
        samples.append(tr.s["f_meas"].copy())
    std = np.std(samples, axis=0)
    print("measured force std in free space [N]:", np.round(std, 3))
    assert np.all((0.25 < std) & (std < 0.35))


def test_trials_run_the_same_without_ground_truth(monkeypatch):
    """Only what a robot knows drives a trial: with every ground-truth accessor raising and no
    ``Truth`` given, two noisy three_contacts trials (framework, forward model on) still run, and
    everything the robot measured and learned is the same to the bit as with the truth read for
    judging; only the judged fields (true position, surface hit) are missing."""
    def run(judge: bool):
        ex = Experiment(load_task("three_contacts"))
        if not judge:
            ex.truth = None
        ex.run(2)
        return ex

    judged = run(True)

    def raises(*_):
        raise AssertionError("ground truth read while running a trial")

    for name in ("joint_state", "ee_position", "tool_contacts", "contact_forces"):
        monkeypatch.setattr(Truth, name, raises)
    blind = run(False)
    for a, b in zip(judged.records, blind.records, strict=True):
        assert a.status == b.status and a.status.startswith("ok"), (a.status, b.status)
        assert a.completion_time_s == b.completion_time_s and a.peak_jerk_mps3 == b.peak_jerk_mps3
        for ca, cb in zip(a.contacts, b.contacts, strict=True):
            assert ca.detected and cb.detected
            np.testing.assert_array_equal(ca.measured_position_m, cb.measured_position_m)
            assert ca.impact_force_n == cb.impact_force_n and ca.time_s == cb.time_s
            assert ca.true_position_m is not None and ca.surface == ca.name
            assert cb.true_position_m is None and cb.surface is None
    for k, f in judged.learned.filters.items():
        np.testing.assert_array_equal(f.belief.mean, blind.learned.filters[k].belief.mean)
    assert judged.learned.approach_velocity == blind.learned.approach_velocity
