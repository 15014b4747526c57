"""Faults inside a trial: detected at once, the trial aborted with a reason. An aborted trial
teaches what it can (issue 14: the contact it was approaching gets a lower velocity and a wider
belief, so the failure cannot repeat unchanged), checked against the oracles; its online
forward-model learning is undone. A trial that raised teaches nothing."""

import json

import numpy as np
import pytest

import oracles
from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task


@pytest.fixture()
def learned_once():
    ex = Experiment(load_task("approach"))
    assert ex.run_trial().status == "ok"
    return ex


def _state(ex):
    s = ex.state()
    s.pop("trials")
    return json.dumps(s, sort_keys=True)


def _assert_the_failure_taught_safely(ex, before):
    """After an aborted trial: the forward model as before it, the learning the oracles', and the
    contact it never reached approached more slowly (and less sure of where it is) next time."""
    was, now = json.loads(before), ex.state()
    assert now["forward_model"] == was["forward_model"]
    oracles.assert_learning_matches_oracles(ex.summary())
    assert now["learned"]["approach_velocity_mps"]["table"] < was["learned"]["approach_velocity_mps"]["table"]
    assert np.trace(now["learned"]["filters"]["table"]["cov"]) > np.trace(was["learned"]["filters"]["table"]["cov"])


def _run_with(ex, sabotage, at_s=1.0):
    """Run the next trial, calling sabotage(trial) once at simulated time at_s."""
    trial = ex.new_trial()
    done = False
    while trial.step():
        if not done and trial.t >= at_s:
            sabotage(trial)
            done = True
    rec = trial.record()
    ex.learn(rec)
    return rec


def test_nan_in_the_state_aborts_within_a_step_and_learning_is_kept(learned_once):
    ex = learned_once
    before = _state(ex)

    def poison(trial):
        trial.sim.data.qvel[ex.scene.dof_adr[2]] = np.nan
        trial.t_poisoned = trial.t

    trial = ex.new_trial()
    while trial.step():
        if trial.t >= 1.0 and not hasattr(trial, "t_poisoned"):
            poison(trial)
    rec = trial.record()
    ex.learn(rec)
    assert rec.status == "aborted: simulation diverged (non-finite joint state)"
    assert rec.completion_time_s - trial.t_poisoned <= 0.002  # detected within 2 ms
    _assert_the_failure_taught_safely(ex, before)
    assert ex.trials[-1].status.startswith("aborted")
    nxt = ex.run_trial()  # the robot is reset and the next trial runs normally
    assert nxt.status == "ok" and nxt.contacts[0].detected


def test_exploding_joint_speed_aborts(learned_once):
    ex = learned_once
    before = _state(ex)
    rec = _run_with(ex, lambda tr: tr.sim.data.qvel.__setitem__(ex.scene.dof_adr[0], 50.0))
    assert rec.status.startswith("aborted: simulation diverged (joint speed")
    _assert_the_failure_taught_safely(ex, before)


def test_persistent_torque_saturation_aborts(learned_once):
    ex = learned_once
    before = _state(ex)
    import cc_viz.trial.trial as trial_mod

    # From 0.5 s on both laws' torque limits pin their output to the Panda's limits, the sign
    # flipped every step: saturated throughout, yet the arm barely moves (so it is no speed fault).
    limits, sign = trial_mod.robot.TORQUE_LIMITS_NM, 1.0
    trial = ex.new_trial()
    while trial.step():
        if trial.t >= 0.5:
            sign = -sign
            trial.law["tau_low"] = trial.law["tau_high"] = sign * limits
    rec = trial.record()
    ex.learn(rec)
    assert rec.status == "aborted: torques saturated for 50 ms"
    assert 0.549 <= rec.completion_time_s <= 0.56
    _assert_the_failure_taught_safely(ex, before)


def test_an_exception_in_the_controller_becomes_the_trial_status(learned_once, monkeypatch, caplog):
    ex = learned_once
    before = _state(ex)
    from cc_viz.control.fast import kernels

    original = kernels.run_steps  # the compiled step, as the trial calls it

    def failing(sim, st, *args):
        original(sim, st, *args)
        if st[0]["t"] >= 0.7:  # after it ran the controller's steps up to 0.7 s and on
            raise RuntimeError("forced controller failure")

    monkeypatch.setattr(kernels, "run_steps", failing)
    rec = ex.run_trial()
    assert rec.status == "error: RuntimeError: forced controller failure"
    assert "forced controller failure" in caplog.text  # logged with its traceback
    assert _state(ex) == before
    monkeypatch.setattr(kernels, "run_steps", original)
    assert ex.run_trial().status == "ok"
