"""Faults inside a trial: detected at once, the trial aborted with a reason, earlier learning kept,
and the failure taught (the contact it failed on: half the velocity, a wider belief)."""

import json

import numpy as np
import pytest

from cc_viz.experiment import Experiment
from cc_viz.task import load_task


@pytest.fixture()
def learned_once():
    ex = Experiment(load_task("approach"))
    assert ex.run_trial().status == "ok"
    return ex


def _state(ex):
    s = ex.state()
    s.pop("trials")
    return json.dumps(s, sort_keys=True)


def _taught_the_failure(ex, before):
    """An abort before the table was touched: what was learned stays (forward model, impact pairs,
    the belief's mean), and the failure is taught: velocity halved, std doubled (missed), plus Q."""
    after = ex.state()
    assert after["forward_model"] == before["forward_model"]  # the trial's online learning undone
    assert after["learned"]["impact"] == before["learned"]["impact"]
    c = ex.task.contacts[0]
    v0, v1 = before["learned"]["approach_velocity_mps"][c.name], after["learned"]["approach_velocity_mps"][c.name]
    assert v1 == pytest.approx(max(0.5 * v0, ex.task.controller.v_min_mps))
    f0, f1 = before["learned"]["filters"][c.name], after["learned"]["filters"][c.name]
    np.testing.assert_array_equal(f0["mean"], f1["mean"])
    np.testing.assert_allclose(np.array(f1["cov"]), 4 * np.array(f0["cov"]) + c.process_std_m**2 * np.eye(3),
                               rtol=1e-9, atol=1e-15)
    assert ex.trials[-1]["contacts"][0]["velocity_rule"] == "lowered (trial failed)"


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


def test_nan_in_the_state_aborts_within_a_step_and_the_failure_is_taught(learned_once):
    ex = learned_once
    before = ex.state()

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
    _taught_the_failure(ex, before)
    assert ex.trials[-1]["status"].startswith("aborted")
    nxt = ex.run_trial()  # the robot is reset and the next trial runs normally
    assert nxt.status == "ok" and nxt.contacts[0].detected


def test_exploding_joint_speed_aborts(learned_once):
    ex = learned_once
    before = ex.state()
    rec = _run_with(ex, lambda tr: tr.sim.data.qvel.__setitem__(ex.scene.dof_adr[0], 50.0))
    assert rec.status.startswith("aborted: simulation diverged (joint speed")
    _taught_the_failure(ex, before)


def test_persistent_torque_saturation_aborts(learned_once, monkeypatch):
    ex = learned_once
    before = ex.state()
    import cc_viz.trial as trial_mod

    def saturate(trial):
        # From now on the controllers ask for twice the limits, alternating in sign every step:
        # saturated throughout, yet the arm barely moves (so it is not a speed fault).
        sign = [1.0]

        def flip(*a, **k):
            sign[0] = -sign[0]
            return 2 * sign[0] * trial_mod.robot.TORQUE_LIMITS_NM
        trial.ctl_default.compute = trial.ctl_transition.compute = flip
    rec = _run_with(ex, saturate, at_s=0.5)
    assert rec.status == "aborted: torques saturated for 50 ms"
    assert 0.549 <= rec.completion_time_s <= 0.56
    _taught_the_failure(ex, before)


def test_an_exception_in_the_controller_becomes_the_trial_status(learned_once, monkeypatch, caplog):
    ex = learned_once
    before = _state(ex)
    calls = {"n": 0}
    import cc_viz.controller as controller_mod
    original = controller_mod.TaskSpaceController.compute

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 700:
            raise RuntimeError("forced controller failure")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(controller_mod.TaskSpaceController, "compute", failing)
    rec = ex.run_trial()
    assert rec.status == "error: RuntimeError: forced controller failure"
    assert "forced controller failure" in caplog.text  # logged with its traceback
    assert _state(ex) == before
    monkeypatch.setattr(controller_mod.TaskSpaceController, "compute", original)
    assert ex.run_trial().status == "ok"
