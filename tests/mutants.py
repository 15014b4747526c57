"""Deliberate breakages: does the test suite notice when the framework is broken?

    python tests/mutants.py                  # every mutant, 2 at a time; prints the table
    python tests/mutants.py -k kalman -j 1   # only mutants whose name contains "kalman"
    python tests/mutants.py --list           # the mutants and the tests each runs

Each mutant is one plausible single breakage, written as (file, old snippet, new snippet). The
repository is copied into a temporary directory (one per worker) and the snippet is replaced
there, never in your tree (an interrupted run leaves nothing behind). Then the mutant's own
fast subset of tests runs in that copy (``python -m pytest -x`` with the copy first on sys.path).

Results:  caught      a test failed (or the copy no longer imported)
          NOT CAUGHT  every selected test passed on the broken code
          stale       the old snippet is not in the file exactly once: update the mutant
          timeout     the tests did not finish in --timeout seconds
Before the mutants, the union of all selected tests runs once unmutated and must pass (a failing
baseline would make every mutant look caught). Exit status: 0 if every mutant was caught, else 1.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
IGNORE = shutil.ignore_patterns(".git", "runs", "test-artifacts", ".hypothesis", "__pycache__", ".benchmarks",
                                "*.egg-info", ".pytest_cache")


@dataclasses.dataclass(frozen=True)
class Mutant:
    name: str
    file: str          # relative to the repository root
    old: str           # must occur exactly once
    new: str
    tests: tuple[str, ...]   # pytest node ids / paths, relative to the root
    why: str = ""


T3 = "tests/sim/test_three_contacts.py"
TT = "tests/sim/test_trial.py"
TD = "tests/unit/test_detection_kernel.py"
TP = "tests/sim/test_paper_regime.py"
TF = "tests/unit/test_forward_model.py"

MUTANTS = [
    Mutant("release_ignored", "cc_viz/trial/trial.py",
           "            if (was := self.active.pop(name, None)) is not None:\n",
           "            if (was := self.active.get(name, None)) is not None:\n",
           ("tests/sim/test_contacts_change.py::test_a_released_contact_is_no_longer_pressed_and_the_surface_is_touched_again",),
           "a segment's release is recorded but the contact stays active (pressed on through the lift)"),
    Mutant("kalman_half_gain", "cc_viz/belief/prediction.py",
           "K = linalg.cho_solve(S_chol, H @ P).T",
           "K = 0.5 * linalg.cho_solve(S_chol, H @ P).T",
           ("tests/unit/test_prediction.py", f"{TT}::test_early_and_late_contacts_end_the_segment_and_the_belief_moves_towards_them"),
           "halve the Kalman gain"),
    Mutant("kalman_cov_not_updated", "cc_viz/belief/prediction.py",
           "cov = P - K @ S @ K.T",
           "cov = P",
           (f"{TT}::test_zigzag_learns_to_skip_the_first_valley",),
           "the covariance never shrinks"),
    Mutant("no_velocity_update", "cc_viz/learning/experiment.py",
           "            self.learned.approach_velocity[c.name] = vel.velocity_mps\n",
           "            pass\n",
           (f"{T3}::test_beliefs_and_approach_velocities_equal_the_oracles_in_every_trial",),
           "drop the velocity update"),
    Mutant("velocity_update_sign", "cc_viz/learning/learning.py",
           "v_cmd + beta * (target_n - impact_n)",
           "v_cmd - beta * (target_n - impact_n)",
           (f"{T3}::test_beliefs_and_approach_velocities_equal_the_oracles_in_every_trial",),
           "sign of the velocity update"),
    Mutant("inverted_blend_in_trial", "cc_viz/control/kernels.py",
           "s.u[i] = (1.0 - s.alpha) * s.u[i] + s.alpha * s.u2[i]",
           "s.u[i] = s.alpha * s.u[i] + (1.0 - s.alpha) * s.u2[i]",
           (f"{TT}::test_zigzag_learns_to_skip_the_first_valley", f"{TT}::test_framework_beats_reactive_impact_and_cautious_time",
            f"{TT}::test_blending_is_smooth_in_the_closed_loop"),
           "invert the blend (alpha -> 1 - alpha) where the step mixes the two laws (kernels.control)"),
    Mutant("skip_region_test", "cc_viz/planning/plan.py",
           "cross = region.region_crossing(path, belief, lam, start, extra_cov)",
           "cross = region.Crossing(None, None)",
           (f"{TT}::test_zigzag_learns_to_skip_the_first_valley",),
           "skip the region test"),
    Mutant("frozen_retiming", "cc_viz/planning/plan.py",
           "    timing = retiming.retime(one.t, one.s, events, v_nom=one.speed, dt=dt, end=\"clip\" if expects else \"stop\")\n",
           "    timing = retiming.retime(one.t, one.s, events, v_nom=one.speed, dt=dt, end=\"clip\" if expects else \"stop\")\n"
           "    timing = __import__('dataclasses').replace(retiming.retime(one.t, one.s, [], v_nom=one.speed, dt=dt),"
           " windows=timing.windows)\n",
           (f"{TT}::test_the_tool_arrives_at_the_approach_velocity",),
           "freeze the retiming: P's own timeline, windows kept"),
    Mutant("ignored_force_axis", "cc_viz/control/kernels.py",
           "                    v += s.frame[i, a] * s.frame[j, a] * s.force_axes[a]\n",
           "                    v += s.frame[i, a] * s.frame[j, a] * (s.force_axes[a] if a < 2 else 0.0)\n",
           (f"{TT}::test_a_contact_made_stays_under_force_control_when_the_next_segment_names_no_axis",),
           "the law (kernels.law_torque) ignores the z force axis"),
    Mutant("contact_normal_not_force_controlled", "cc_viz/trial/trial.py",
           "        ff = plan.force_frame(wp, list(self.active.values()), list(self.releasing.values()))\n",
           "        ff = plan.force_frame(wp, [], list(self.releasing.values()))\n",
           (f"{TT}::test_a_contact_made_stays_under_force_control_when_the_next_segment_names_no_axis",
            "tests/sim/test_contacts_change.py::test_a_ramp_is_pressed_along_its_own_normal"),
           "a contact made is not held under force control"),
    Mutant("commanded_velocity_in_pairs", "cc_viz/learning/experiment.py",
           "model.add(v_touch, res.impact_force_n)",
           "model.add(res.approach_velocity_mps, res.impact_force_n)",
           (f"{TT}::test_impact_pairs_record_the_velocity_each_trial_used",),
           "pairs record the commanded velocity, not the one measured at first touch"),
    Mutant("swapped_beliefs", "cc_viz/learning/experiment.py",
           "beliefs = {k: f.belief for k, f in self.learned.filters.items()}",
           "beliefs = dict(zip(self.learned.filters, reversed([f.belief for f in self.learned.filters.values()])))",
           (f"{T3}::test_beliefs_and_approach_velocities_equal_the_oracles_in_every_trial",),
           "swap two contacts' beliefs (table <-> obstacle)"),
    Mutant("lambda_one_dof", "cc_viz/belief/region.py",
           "return float(2.0 * special.gammaincinv(DIM / 2.0, c))",
           "return float(2.0 * special.gammaincinv(1 / 2.0, c))",
           ("tests/unit/test_prediction.py",),
           "wrong lambda dof"),
    Mutant("no_debounce", "cc_viz/control/kernels.py",
           "        if held >= (D.confirm if at_start else D.debounce):\n",
           "        if held >= (D.confirm if at_start else 0.0):\n",
           (TD, f"{TT}::test_detection_waits_out_the_debounce"),
           "no debounce"),
    Mutant("stiffness_unscaled", "cc_viz/control/kernels.py",
           "        scale = s.scale\n",
           "        scale = 1.0\n",
           (f"{TT}::test_the_forward_models_stiffness_scale_reaches_the_control_law",),
           "the forward model's stiffness scale is not applied"),
    Mutant("forward_model_never_learns", "cc_viz/control/kernels.py",
           "learn = s.free and s.alpha == 0.0",
           "learn = False",
           (f"{TF}::test_predictions_are_withheld_until_the_mode_has_enough_data",
            f"{T3}::test_resume_after_trial_2_equals_the_uninterrupted_run"),
           "forward model never learns (kernels.control)"),
    Mutant("no_friction_cancel", "cc_viz/control/kernels.py",
           "fc[i] = s.f_meas[i] - s.f_hat[i] if s.in_contact else s.f_meas[i]",
           "fc[i] = s.f_meas[i]",
           (TD, f"{T3}::test_every_contact_is_found_in_every_trial_on_its_own_surface",
            f"{T3}::test_no_impact_exceeds_twice_its_target",
            f"{T3}::test_sticky_surfaces_slide_to_their_contacts_without_false_detections"),
           "impact/detection forces without the existing contact's predicted friction removed "
           "(the closed-loop tests alone did not catch it: the detector's sliding baseline and lag test cover "
           "friction on their own; the reference detector does)"),
    Mutant("no_late_extension", "cc_viz/control/kernels.py",
           "        v = search_v[k] if k < search_v.shape[0] else s.v_approach\n",
           "        v = 0.0\n",
           (f"{TT}::test_a_contact_beyond_the_segments_end_is_found_by_extending_it_at_the_approach_velocity",),
           "late-contact extension removed"),
    Mutant("no_release", "cc_viz/trial/windows.py",
           "                self.alpha.ramp(self.t, 0.0, w.t_end - w.t_start)\n",
           "                pass\n",
           (f"{TT}::test_zigzag_learns_to_skip_the_first_valley",),
           "leaving the region never blends back out"),
    Mutant("impact_not_peak", "cc_viz/control/kernels.py",
           "        if r > D.impact:\n",
           "        if False:\n",
           (TD, f"{TT}::test_impact_pairs_record_the_velocity_each_trial_used", "tests/sim/test_headless.py::test_h2_small_sweep_fits_a_line_and_the_update_rule_slows_down"),
           "the impact force is the rise at first touch, not its peak over the window"),
    Mutant("reactive_no_switch", "cc_viz/control/policies.py",
           "        alpha.set(1.0, t)  # hard switch to the low gains on detection\n",
           "            pass\n",
           (f"{T3}::test_reactive_switches_to_low_gains_only_on_contact_and_cautious_stays_in_them",),
           "reactive never switches to the low gains"),
    Mutant("cautious_default_gains", "cc_viz/control/policies.py",
           "    initial_alpha = 1.0  # the transition controller throughout\n",
           "    initial_alpha = 0.0\n",
           (f"{T3}::test_reactive_switches_to_low_gains_only_on_contact_and_cautious_stays_in_them",),
           "cautious runs with the default gains"),
    Mutant("baselines_learn", "cc_viz/learning/experiment.py",
           "self._learn_contacts(record) if policies.policy(self.controller).learns and ok else {}",
           "self._learn_contacts(record) if ok else {}",
           (f"{T3}::test_baselines_learn_nothing_and_plan_every_trial_like_the_first",),
           "reactive and cautious learn"),
    Mutant("ft_noise_off", "cc_viz/model/sim.py",
           "        self._scale = np.array([self.ft_noise_n] * 3 + [self.encoder_noise_rad] * 7)\n",
           "        self._scale = np.array([0.0] * 3 + [self.encoder_noise_rad] * 7)\n",
           (f"{TT}::test_same_seed_same_numbers_other_seed_other_noise",
            f"{TT}::test_sensor_noise_has_the_tasks_standard_deviation_and_follows_the_seed"),
           "F/T noise off"),
    Mutant("encoder_noise_off", "cc_viz/model/sim.py",
           "        self._scale = np.array([self.ft_noise_n] * 3 + [self.encoder_noise_rad] * 7)\n",
           "        self._scale = np.array([self.ft_noise_n] * 3 + [0.0] * 7)\n",
           (f"{TT}::test_sensor_noise_has_the_tasks_standard_deviation_and_follows_the_seed",
            f"{TT}::test_the_controller_sees_the_encoders_noise"),
           "encoder noise off"),
    Mutant("resume_drops_forward_model", "cc_viz/learning/experiment.py",
           "ex.forward_model = ForwardModel.from_dict(state[\"forward_model\"])",
           "ex.forward_model = ForwardModel(); state[\"forward_model\"]",
           (f"{T3}::test_resume_after_trial_2_equals_the_uninterrupted_run",),
           "resume loses the forward model"),
    Mutant("table1_ignores_target", "cc_viz/batch/paper.py",
           "v = float(np.clip((f_d - fit.intercept) / fit.slope, ctrl.v_min_mps, ctrl.v_max_mps))",
           "v = 0.1",
           ("tests/sim/test_headless.py::test_h2_small_sweep_fits_a_line_and_the_update_rule_slows_down",),
           "H2 Table 1 ignores the target force"),
    Mutant("regions_on_P", "cc_viz/planning/plan.py",
           "    path = region.along_motion_axes(points, belief, axes)\n",
           "    path = points\n",
           ("tests/app/test_path_model.py",),
           "regions tested on P, not along the motion axes (trial and app share the plan)"),
    Mutant("gui_run_n_runs_one", "cc_viz/viz/gui.py",
           "act(event, session.run, c.trials.value)",
           "act(event, session.run, 1)",
           ("tests/app/test_app.py",),
           "'Run trials' runs one trial"),
    Mutant("reset_learning_keeps_forward_model", "cc_viz/learning/experiment.py",
           "        self.forward_model = ForwardModel()\n        self.learn_from = len(self.trials)\n",
           "        self.learn_from = len(self.trials)\n",
           ("tests/app/test_app.py",),
           "'Reset learning' keeps the forward model"),
    Mutant("no_touch_reflex", "cc_viz/control/policies.py",
           "    touch_reflex = True ",
           "    touch_reflex = False ",
           ("tests/sim/test_moved_surface.py",),
           "no touch reflex: an unforeseen contact is pushed on with the stiff gains until detection"),
    Mutant("reflex_pair_learned", "cc_viz/learning/experiment.py",
           "learning.MIN_IMPACT_SPEED_RATIO * v_cmd and not res.reflex",
           "learning.MIN_IMPACT_SPEED_RATIO * v_cmd",
           ("tests/sim/test_moved_surface.py",),
           "a touch the reflex took over feeds the force-velocity fit"),
    Mutant("reflex_on_stale_touch", "cc_viz/control/kernels.py",
           "s.t - D.touch_t <= s.reflex_fresh",
           "True",
           (TD, "tests/sim/test_moved_surface.py"),
           "a touch the plan is already blending out of starts the reflex"),
    Mutant("undamped_extrapolation", "cc_viz/learning/learning.py",
           "    if fit is not None and v > v_cmd and v > max(model.velocities):\n",
           "    if False:\n",
           ("tests/unit/test_learning.py", f"{T3}::test_beliefs_and_approach_velocities_equal_the_oracles_in_every_trial"),
           "a fit's step beyond the velocities tried is taken in full"),
    Mutant("normal_most_against_motion", "cc_viz/model/scene.py",
           "        face = self._face(geom, np.asarray(end, float) - start, entry_from=start)\n",
           "        face = self._face(geom, np.asarray(end, float) - start)\n",
           ("tests/unit/test_face_normal.py",
            "tests/sim/test_oblique_contacts.py::test_a_diagonal_descent_onto_a_table_is_pressed_and_held_along_the_tables_top"),
           "a contact's default normal is the box face most against the motion, not the face it enters"),
    Mutant("touch_travel_along_path", "cc_viz/control/kernels.py",
           "                D.touched, D.touch_p = True, D.p_in\n                events |= EV_TOUCH\n"
           "            elif s.in_contact and D.v_along >= 0.5 * s.v:\n"
           "                D.f_base += (D.f_filt - D.f_base) * D.k_base\n"
           "        elif math.isnan(D.above) and D.p_in - D.touch_p > D.travel:\n",
           "                D.touched, D.touch_p = True, D.p\n                events |= EV_TOUCH\n"
           "            elif s.in_contact and D.v_along >= 0.5 * s.v:\n"
           "                D.f_base += (D.f_filt - D.f_base) * D.k_base\n"
           "        elif math.isnan(D.above) and D.p - D.touch_p > D.travel:\n",
           ("tests/sim/test_oblique_contacts.py::test_a_glancing_touch_keeps_its_impact",),
           "a touch is dropped after 5 mm along the path (a glancing touch sliding on along the surface)"),
    Mutant("release_at_detection", "cc_viz/trial/contact_events.py",
           "        keep = self.policy.holds_contact_force and bool(self.active) and not res.reflex\n",
           "        keep = False\n",
           (f"{T3}::test_the_framework_keeps_the_force_of_a_contact_met_sliding_and_reactive_lets_go",),
           "a contact met sliding is released at detection (0 N until the press): its impact ends in a force step"),
    Mutant("release_at_once", "cc_viz/control/policies.py",
           "    fades_release = True ",
           "    fades_release = False ",
           ("tests/sim/test_release_blend.py",),
           "the framework drops a released contact's force law at once (a force step at every lift-off)"),
    Mutant("release_ends_earlier_fades", "cc_viz/trial/trial.py",
           "                    self.releasing[name] = (*was, self.t)\n",
           "                    self.releasing = {name: (*was, self.t)}\n",
           ("tests/sim/test_release_blend.py",),
           "a release ends the fade of one still fading at once (a force step when releases come close)"),
    Mutant("fading_integral_kept", "cc_viz/control/kernels.py",
           "        if s.force_axes[a] != 0.0 and s.force_axes[a] != 1.0:\n",
           "        if False:\n",
           ("tests/sim/test_dynamics.py::test_a_trials_terms_and_torques_equal_the_references_on_every_step",),
           "a fading force axis keeps its whole force integral (the law is no blend of the two)"),
    Mutant("press_during_impact", "cc_viz/trial/contact_events.py",
           "        self._press = (self.seg_expects, float(press), self.detector.impact_window_end)\n",
           "        self._press = (self.seg_expects, float(press), self.t)\n",
           ("tests/sim/test_impact_measurement.py",),
           "the press after a contact starts at detection, inside the impact window, and is measured as impact"),
    Mutant("search_past_reach", "cc_viz/control/kernels.py",
           "if ok and _stretched(T.Lambda, s.max_inertia):",
           "if False:",
           ("tests/sim/test_moved_surface.py",),
           "the search past a segment's end (and a press on nothing) goes on into a singular pose"),
    Mutant("cold_pool_workers", "cc_viz/batch/runner.py",
           '    ctx.set_forkserver_preload(["cc_viz.batch.worker"])\n',
           "    pass\n",
           ("tests/sim/test_sweeps.py::test_local_workers_start_warm_with_one_blas_thread",),
           "a sweep's workers start without the framework and its kernels loaded (~1.1 s each)"),
    Mutant("steps_without_noise", "cc_viz/control/kernels.py",
           "s.f_meas[i] = s.f_true[i] + (noise[s.noise_i, i] if s.use_noise else 0.0)",
           "s.f_meas[i] = s.f_true[i]",
           (f"{TT}::test_the_compiled_step_reads_the_wrist_force_with_the_tasks_noise",),
           "the compiled step measures the F/T force without its noise"),
    Mutant("steps_drop_deferred_events", "cc_viz/trial/trial.py",
           "            d.events(int(s[\"deferred\"]), self.t)\n",
           "            pass\n",
           (f"{TT}::test_the_result_holds_the_detectors_numbers_after_every_call",),
           "the impact and peak forces the compiled step went on through are not written into the result"),
    Mutant("impact_10_percent_high", "cc_viz/control/kernels.py",
           "        r = _median(D.ordered) - D.f_base\n",
           "        r = 1.1 * (_median(D.ordered) - D.f_base)\n",
           ("tests/sim/test_impact_measurement.py::test_measured_impact_equals_the_true_contact_force_s_peak",),
           "every impact is measured 10 % high (the learning then undershoots its targets by 10 %)"),
    Mutant("hold_from_ground_truth", "cc_viz/trial/contact_events.py",
           "        self.p_target = self.dyn.forward(self.sim.measured_joint_angles())[0]  # where the encoders say it stopped\n",
           "        self.p_target = __import__('cc_viz.model.truth', fromlist=['Truth']).Truth(self.sim).ee_position()\n",
           ("tests/sim/test_trial.py::test_the_hold_target_is_where_the_encoders_say_the_tool_stopped",),
           "the hold target after a contact is the simulator's true end-effector position"),
    Mutant("controller_reads_true_joints", "cc_viz/control/kernels.py",
           "        s.q[i] = qpos[i] + (noise[s.noise_i, 3 + i] if s.use_noise else 0.0)\n",
           "        s.q[i] = qpos[i]\n",
           ("tests/sim/test_trial.py::test_the_controller_sees_the_encoders_noise",),
           "the compiled step's controller reads the true joint angles, not the noisy encoders"),
    Mutant("mode_from_the_surface_hit", "cc_viz/trial/contact_events.py",
           "        return [on[n] for n in self.active if on.get(n)]\n",
           "        return [self.results[n].surface for n in self.active if self.results[n].surface]\n",
           ("tests/sim/test_trial.py::test_trials_run_the_same_without_ground_truth",),
           "the forward model's mode is the surface the simulator says was hit (ground truth)"),
    # Issue 31: breakages the closed-loop tests used to see only indirectly or not at all.
    Mutant("hold_pushes_away_along_x", "cc_viz/trial/trial.py",
           '        s["frame"], s["force_axes"], s["force_n"], s["fade"] = ff.frame, ff.axes, ff.force_n, ff.fading\n',
           '        s["frame"], s["force_axes"], s["force_n"], s["fade"] = ff.frame, ff.axes, ff.force_n * np.array([-1.0, 1.0, 1.0]), ff.fading\n',
           (f"{T3}::test_every_trial_ends_holding_all_three_contacts_in_the_corner",),
           "the x component of the commanded force negated: three_contacts' final hold pushes away from the obstacle"),
    Mutant("transition_with_default_gains", "cc_viz/trial/trial.py",
           "        self.law[1] = law_record(settings.transition_impedance, posture)\n",
           "        self.law[1] = law_record(settings.impedance, posture)\n",
           (f"{TT}::test_each_phase_runs_with_its_own_controllers_gains",),
           "the transition controller runs with the default controller's gains"),
    Mutant("frozen_detector_baseline", "cc_viz/control/kernels.py",
           "                D.f_base += (D.f_filt - D.f_base) * D.k_base\n",
           "                D.f_base += 0.0\n",
           (f"{TD}::test_the_baseline_follows_a_drifting_sensor_offset",),
           "the detector's bias estimate never updates (kernels._measure)"),
    Mutant("measurement_std_ignored", "cc_viz/learning/experiment.py",
           "r_std = learning.measurement_std(c.measurement_std_m, res.touch_velocity_mps, self.task.noise.encoder_rad)",
           "r_std = learning.measurement_std(prediction.DEFAULT_MEASUREMENT_STD_M, res.touch_velocity_mps, self.task.noise.encoder_rad)",
           (f"{TT}::test_a_tasks_own_measurement_and_process_noise_reach_its_beliefs",),
           "a task's measurement_std_m is ignored (the default floor used)"),
    Mutant("process_std_ignored", "cc_viz/task/schema.py",
           "Q=self.process_std_m**2 * np.eye(3)",
           "Q=0.002**2 * np.eye(3)",
           (f"{TT}::test_a_tasks_own_measurement_and_process_noise_reach_its_beliefs",),
           "a task's process_std_m is ignored (the default Q used)"),
    # Issue 28: beliefs and the update rule in the paper's regime.
    Mutant("paper_measurement_noise_dropped", "cc_viz/learning/learning.py",
           "    return MeasurementNoise(calibration_m=float(calibration_m),",
           "    return MeasurementNoise(calibration_m=min(float(calibration_m), 0.001),",
           (f"{TP}::test_the_paper_configurations_belief_shrinks_as_the_papers_did",),
           "R's calibration term capped at 1 mm: zigzag_paper's belief collapses in one trial"),
    Mutant("confidence_ignored", "cc_viz/task/schema.py",
           "        return region.confidence_to_lambda(self.confidence)\n",
           "        return region.confidence_to_lambda(0.95)\n",
           (f"{TP}::test_the_confidence_orders_the_time_in_transition",
            f"{TP}::test_the_confidence_orders_the_peak_impact_where_the_region_can_miss_the_contact"),
           "every trial plans with lambda(0.95), whatever the confidence"),
    Mutant("eq4_option_ignored", "cc_viz/learning/learning.py",
           '    eq4_only = rule in ("eq4", "update")',
           '    eq4_only = rule == "update"',
           (f"{TP}::test_eq4_alone_from_8_5_n_off_ends_within_0_5_n_by_trial_10",),
           "a task's controller.velocity_rule = \"eq4\" is ignored (the fit takes over)"),
    Mutant("approach_cap_ignored", "cc_viz/planning/plan.py",
           "    return min(v2, v_p) if enter > 0 and v_p > 0.0 else v2",
           "    return v2",
           ("tests/unit/test_approach_cap.py",),
           "controller.cap_at_path_speed has no effect: the approach may be faster than P"),
    Mutant("approach_cap_not_learned", "cc_viz/learning/experiment.py",
           "                v_cmd = min(v_cmd, res.approach_cap_mps)",
           "                pass",
           (f"{TP}::test_a_capped_approach_is_flown_and_learned_at_ps_speed",),
           "learning steps from the velocity asked for, not the capped one the tool flew"),
    Mutant("no_null_space_bias", "cc_viz/control/kernels.py",
           " - L.posture_d * s.qd[i] + T.h[i]\n",
           " - L.posture_d * s.qd[i]\n",
           ("tests/sim/test_controller.py::test_a_tilted_tool_far_from_the_ready_pose_tracks_free_space_without_drifting_to_a_joint_limit",),
           "the bias forces' null-space part left uncompensated: the elbow drifts onto a joint limit, the tool lags"),
    Mutant("turn_term_dropped", "cc_viz/planning/plan.py",
           "    extra = None if turn is None else turn.extra_cov(one.s / one.s[-1])",
           "    extra = None",
           ("tests/unit/test_tool_turn.py::test_the_region_grows_where_the_tool_turns",
            "tests/sim/test_turn_region.py"),
           "a turn near a contact no longer widens its region (plan.Turn ignored)"),
    Mutant("turn_term_absolute", "cc_viz/belief/tool_turn.py",
           '    D = Rs - finite_array(R_ref, "R_ref", (3, 3))',
           '    D = Rs + 0.0 * finite_array(R_ref, "R_ref", (3, 3))',
           ("tests/unit/test_tool_turn.py",),
           "the turn's term as R S_r R^T (absolute), not relative to the orientation the belief holds at"),
]


def _copy_repo(dest: pathlib.Path) -> pathlib.Path:
    root = dest / "repo"
    shutil.copytree(ROOT, root, ignore=IGNORE, symlinks=True)
    return root


def _pytest(root: pathlib.Path, tests, timeout: float) -> tuple[str, float, str]:
    env = dict(os.environ, PYTHONPATH=str(root), PYTHONDONTWRITEBYTECODE="1")
    env.pop("CC_VIZ_REQUIRE_BROWSER", None)
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-n", "0", "--no-header", "-rfE", *tests]
    t0 = time.monotonic()
    try:
        p = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.monotonic() - t0, ""
    out = (p.stdout + p.stderr).strip().splitlines()
    last = out[-1] if out else ""
    failed = next((line.split()[1] for line in out if line.startswith(("FAILED", "ERROR"))), "")
    if p.returncode == 0:
        return "NOT CAUGHT", time.monotonic() - t0, last
    if p.returncode == 5:
        return "no tests", time.monotonic() - t0, last
    return "caught", time.monotonic() - t0, failed or last


def _imports_from(root: pathlib.Path) -> str:
    env = dict(os.environ, PYTHONPATH=str(root))
    p = subprocess.run([sys.executable, "-c", "import cc_viz; print(cc_viz.__file__)"], cwd=root, env=env,
                       capture_output=True, text=True, check=True)
    return p.stdout.strip()


def run_one(m: Mutant, root: pathlib.Path, timeout: float) -> tuple[str, float, str]:
    path = root / m.file
    original = (root / m.file).read_text()  # the copy's: the tree may change while this runs
    if original.count(m.old) != 1:
        return "stale", 0.0, f"old snippet found {original.count(m.old)} times in {m.file}"
    try:
        path.write_text(original.replace(m.old, m.new))
        return _pytest(root, m.tests, timeout)
    finally:
        path.write_text(original)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-k", default="", help="only mutants whose name contains this")
    ap.add_argument("-j", "--jobs", type=int, default=2, help="mutants run in parallel (one repo copy each)")
    ap.add_argument("--timeout", type=float, default=900.0, help="per mutant [s]")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run of the selected tests")
    ap.add_argument("--list", action="store_true")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))  # clean up on kill
    mutants = [m for m in MUTANTS if args.k in m.name]
    if not mutants:  # (no selection would make the baseline run the whole suite)
        print(f"no mutant's name contains {args.k!r}; --list shows them")
        return 2
    if args.list:
        for m in mutants:
            print(f"{m.name:<38s} {m.file:<22s} {m.why}\n{'':<38s} tests: {' '.join(m.tests)}")
        return 0
    with tempfile.TemporaryDirectory(prefix="cc-viz-mutants-") as tmp:
        roots = [_copy_repo(pathlib.Path(tmp) / f"w{i}") for i in range(max(1, args.jobs))]
        where = _imports_from(roots[0])
        if not where.startswith(str(roots[0])):
            print(f"the copy imports cc_viz from {where}, not from the copy: mutants would test nothing")
            return 2
        if not args.no_baseline:
            tests = list(dict.fromkeys(t for m in mutants for t in m.tests))
            print(f"baseline: {len(tests)} test selections on the unmutated copy ...", flush=True)
            status, secs, detail = _pytest(roots[0], tests, args.timeout * 2)
            if status != "NOT CAUGHT":
                print(f"the unmutated suite does not pass ({status}: {detail}); fix that first")
                return 2
            print(f"baseline passes ({secs:.0f} s)", flush=True)
        free = list(roots)
        results: dict[str, tuple[str, float, str]] = {}
        with concurrent.futures.ThreadPoolExecutor(len(roots)) as pool:
            def job(m):
                root = free.pop()
                try:
                    return run_one(m, root, args.timeout)
                finally:
                    free.append(root)
            futures = {pool.submit(job, m): m for m in mutants}
            for f in concurrent.futures.as_completed(futures):
                m = futures[f]
                results[m.name] = f.result()
                status, secs, detail = results[m.name]
                print(f"  {m.name:<38s} {status:<10s} {secs:5.0f} s  {detail}", flush=True)
    print()
    print(f"| mutant | breakage | result | caught by |\n|---|---|---|---|")
    for m in mutants:
        status, secs, detail = results[m.name]
        print(f"| {m.name} | {m.why} | {status} | {detail if status == 'caught' else ''} |")
    counts = {s: sum(r[0] == s for r in results.values()) for s in ("caught", "NOT CAUGHT", "stale", "timeout", "no tests")}
    print("\n" + ", ".join(f"{k}: {v}" for k, v in counts.items() if v))
    return 0 if counts["caught"] == len(mutants) else 1


if __name__ == "__main__":
    sys.exit(main())
