"""The app's session without any browser: ordered commands, deferred edits, validation, failures.

Trials run on the built-in ``approach`` task (one contact, ~0.7 s of CPU per trial) at full
speed; waits are on conditions (``wait_idle``), never on fixed sleeps.
"""

import math
import pathlib
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from cc_viz.app.commands import STEP_STEPS, Refused
from cc_viz.app.session import Session
from cc_viz.app.tasks import task_choices
from cc_viz.belief import region
from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task
from cc_viz.trial import trial as trial_mod

WAIT_S = 120.0


@pytest.fixture
def session():
    s = Session("approach", speed=math.inf).start()
    yield s
    s.stop()


def _metrics(records):
    return [(r.status, r.completion_time_s, r.contacts[0].impact_force_n, tuple(r.contacts[0].measured_position_m))
            for r in records]


def test_trials_reproduce_the_headless_experiment_even_when_paused_and_stepped(session):
    """Commands are applied between steps and pacing only sleeps: the numbers equal Experiment.run."""
    expected = _metrics(Experiment(load_task("approach")).run(2))
    session.pause(True)
    session.run(2)              # a run unpauses
    session.pause(True)
    for _ in range(3):
        session.step()
    assert session.wait_until(lambda s: s.trial is not None and s.trial.k == 3 * STEP_STEPS, WAIT_S)
    session.set_speed(1.0)
    session.set_speed(math.inf)
    session.pause(False)
    assert session.wait_idle(WAIT_S)
    assert _metrics(session.experiment.records) == expected
    rows = session.snapshot().rows
    assert [r.index for r in rows] == [1, 2] and all(r.status == "ok" for r in rows)
    assert max(rows[1].contacts[0].belief_std_m) < max(rows[0].contacts[0].belief_std_m)


def test_invalid_values_are_refused_and_change_nothing(session):
    before = session.accepted_task
    bad = [
        lambda: session.set_confidence(float("nan")),
        lambda: session.set_confidence(1.0),
        lambda: session.set_confidence("0.9"[::-1] + "x"),
        lambda: session.set_contact("table", guess_m=[float("nan"), 0.0, 0.1]),
        lambda: session.set_contact("table", guess_m=[5.0, 0.0, 0.1]),        # outside the workspace box
        lambda: session.set_contact("table", guess_m=[0.5, 0.0]),
        lambda: session.set_contact("table", std_m=[0.01, -0.01, 0.01]),
        lambda: session.set_contact("table", std_m=[0.01, 0.01, float("inf")]),
        lambda: session.set_contact("table", target_force_n=0.0),
        lambda: session.set_contact("table", beta=float("nan")),
        lambda: session.set_contact("nope", beta=0.001),
        lambda: session.run(0), lambda: session.run(2.5), lambda: session.run(float("nan")), lambda: session.run(True),
        lambda: session.set_speed(3.0), lambda: session.set_speed(float("nan")),
        lambda: session.set_controller("magic"),
        lambda: session.select_task("../../etc/passwd"),   # only labels of the known list
        lambda: session.select_task(str(task_choices()["zigzag"])),
    ]
    for call in bad:
        with pytest.raises(Refused):
            call()
    assert session.wait_idle(WAIT_S)
    assert session.accepted_task == before and session.experiment.task == before
    assert session.snapshot().lam == pytest.approx(before.lam)
    assert session.posted == 0  # nothing reached the queue


def test_edits_during_a_trial_apply_when_it_ends(session):
    session.pause(True)
    session.run(1)
    session.pause(True)
    session.step()
    assert session.wait_until(lambda s: s.trial is not None and s.trial.k >= STEP_STEPS, WAIT_S)
    lam0 = session.experiment.settings.lam
    msg = session.set_confidence(0.8)
    assert "applies when trial 1 ends" in msg
    assert "applies when trial 1 ends" in session.set_controller("reactive")
    assert session.wait_until(lambda s: s.pending == ("edit", "controller"), WAIT_S)
    assert session.experiment.settings.lam == lam0 and session.experiment.controller == "framework"
    lam08 = region.confidence_to_lambda(0.8)
    assert session.snapshot().lam == pytest.approx(lam08)  # shown at once, used from the next trial
    session.pause(False)
    assert session.wait_idle(WAIT_S)
    assert session.experiment.records[0].controller == "framework"
    assert session.experiment.settings.lam == pytest.approx(lam08)
    assert session.experiment.controller == "reactive" and session.snapshot().pending == ()


def test_an_edit_between_the_trials_of_a_run_does_not_jump_the_queue(session, monkeypatch):
    """An edit made during trial 1 waits for its end; one posted between trials 1 and 2 (while the
    first still waits) must apply after it, as posted: the last edit wins."""
    ex = session.experiment
    learn = ex.learn

    def learn_then_edit(record):
        learn(record)
        if len(ex.trials) == 1:
            session.set_confidence(0.7)   # reaches the queue before trial 2 begins
    monkeypatch.setattr(ex, "learn", learn_then_edit)
    session.pause(True)
    session.run(2)
    session.pause(True)
    session.step()
    assert session.wait_until(lambda s: s.trial is not None, WAIT_S)
    session.set_confidence(0.8)           # deferred: trial 1 is running
    session.pause(False)
    assert session.wait_idle(WAIT_S)
    assert [e.arg.controller.confidence for e in session.applied_log if e.kind == "edit"] == [0.8, 0.7]
    assert session.experiment.task.controller.confidence == 0.7
    assert session.experiment.settings.lam == pytest.approx(region.confidence_to_lambda(0.7))
    assert session.snapshot().pending == ()


def test_commands_apply_in_the_order_posted(session):
    values = [0.9, 0.7, 0.85, 0.6, 0.95, 0.75]
    for v in values:
        session.set_confidence(v)
    assert session.wait_idle(WAIT_S)
    assert session.experiment.task.controller.confidence == values[-1]
    assert session.snapshot().applied == len(values)


def test_moving_a_guess_moves_the_belief_and_reset_learning_restores_it(session):
    session.set_contact("table", guess_m=[0.5, 0.02, 0.08], std_m=[0.03, 0.03, 0.04])
    assert session.wait_idle(WAIT_S)
    b = session.snapshot().beliefs["table"]
    np.testing.assert_allclose(b.mean, [0.5, 0.02, 0.08])
    np.testing.assert_allclose(b.std, [0.03, 0.03, 0.04])
    session.run(1)
    assert session.wait_idle(WAIT_S)
    learned = session.snapshot().beliefs["table"]
    assert learned.std.max() < 0.005  # one measurement with R = (2 mm)^2
    # A new guess after learning: the new prior updated again with that measurement.
    preview = session.preview_belief("table", [0.3, 0.0, 0.3])
    session.set_contact("table", guess_m=[0.3, 0.0, 0.3])
    assert session.wait_idle(WAIT_S)
    after = session.snapshot().beliefs["table"]
    np.testing.assert_allclose(after.mean, preview.mean)
    assert np.linalg.norm(after.mean - learned.mean) < 0.01  # the measurement dominates a 3-4 cm prior
    session.reset_learning()
    assert session.wait_idle(WAIT_S)
    reset = session.snapshot().beliefs["table"]
    np.testing.assert_allclose(reset.mean, [0.3, 0.0, 0.3])
    np.testing.assert_allclose(reset.std, [0.03, 0.03, 0.04])
    assert len(session.experiment.records) == 1  # history kept; learning starts over


def test_a_diverging_trial_is_reported_the_robot_reset_and_learning_kept(session, monkeypatch):
    session.run(1)
    assert session.wait_idle(WAIT_S)
    belief1 = session.snapshot().beliefs["table"]
    real = trial_mod.Trial._run_compiled

    def diverging(self):  # the state goes non-finite from 0.3 s (the step's joint check sees it)
        if self.t >= 0.3:
            self.sim.data.qvel[:] = np.nan
        return real(self)
    monkeypatch.setattr(trial_mod.Trial, "_run_compiled", diverging)
    session.run(3)
    assert session.wait_idle(WAIT_S)
    s = session.snapshot()
    assert s.rows[-1].status == "aborted: simulation diverged (non-finite joint state)"
    assert len(s.rows) == 2   # the run stopped there
    assert any(n.level == "error" and "aborted" in n.title for n in session.notices_since(0))
    np.testing.assert_array_equal(s.beliefs["table"].mean, belief1.mean)  # widened (missed), not moved
    assert session.experiment.sim.time == 0.0                               # robot reset
    monkeypatch.setattr(trial_mod.Trial, "_run_compiled", real)
    session.run(1)                                                          # still serving
    assert session.wait_idle(WAIT_S)
    assert session.snapshot().rows[-1].status == "ok"


def test_an_exception_in_a_trial_is_reported_and_the_session_keeps_serving(session, monkeypatch):
    real = trial_mod.Trial.advance  # what the session calls to step a trial

    def broken(self, n):
        if self.t > 0.2:
            raise RuntimeError("forced failure")
        return real(self, n)

    monkeypatch.setattr(trial_mod.Trial, "advance", broken)
    session.run(2)
    assert session.wait_idle(WAIT_S)
    s = session.snapshot()
    assert len(s.rows) == 1 and s.rows[0].status == "error: RuntimeError: forced failure"
    errors = [n for n in session.notices_since(0) if n.level == "error"]
    assert errors and "forced failure" in errors[-1].body and "trial 1" in errors[-1].title
    np.testing.assert_array_equal(s.beliefs["table"].mean, load_task("approach").contact("table").guess_m)
    monkeypatch.setattr(trial_mod.Trial, "advance", real)
    session.run(1)
    assert session.wait_idle(WAIT_S)
    assert session.snapshot().rows[-1].status == "ok" and session.snapshot().rows[-1].index == 2


def test_reset_robot_aborts_the_running_trial(session):
    session.pause(True)
    session.run(3)
    session.pause(True)
    session.step()
    assert session.wait_until(lambda s: s.trial is not None and s.trial.k >= STEP_STEPS, WAIT_S)
    session.reset_robot()
    assert session.wait_idle(WAIT_S)
    s = session.snapshot()
    assert s.trial is None and s.rows == () and session.experiment.records == []
    assert session.experiment.sim.time == 0.0 and s.run_total == 0


def test_selecting_another_task_builds_a_new_experiment(session):
    session.run(1)
    assert session.wait_idle(WAIT_S)
    gen = session.snapshot().task_gen
    session.select_task("three_contacts")
    assert session.wait_idle(WAIT_S)
    s = session.snapshot()
    assert s.task_gen == gen + 1 and s.task_label == "three_contacts" and s.rows == ()
    assert s.task.contact_names == ("table", "wall", "obstacle") and set(s.beliefs) == set(s.task.contact_names)
    assert s.scene is session.experiment.scene and "wall" in s.scene.env_geoms


def test_trials_wait_while_the_control_kernels_load_and_the_status_says_so(monkeypatch):
    from cc_viz.app import loop as session_loop
    from cc_viz.viz.status_text import status_markdown

    loading, release = threading.Event(), threading.Event()
    calls = []

    def slow_warm_up(sim):  # as after an install, when the kernels compile (~20 s)
        calls.append(sim)
        loading.set()
        release.wait(WAIT_S)
    monkeypatch.setattr(session_loop, "warm_up", slow_warm_up)
    s = Session("approach", speed=math.inf).start()
    try:
        assert loading.wait(WAIT_S) and s.wait_until(lambda snap: snap.preparing, WAIT_S)
        s.run(1)
        time.sleep(0.3)  # a negative check: time for a wrong loop to start the trial anyway
        snap = s.snapshot()
        assert snap.preparing and snap.trial is None and not snap.rows  # the run waits
        assert "**preparing the controller**: loading its compiled kernels" in status_markdown(snap)
        release.set()
        assert s.wait_idle(WAIT_S)
        snap = s.snapshot()
        assert not snap.preparing and [r.status for r in snap.rows] == ["ok"]
        assert "preparing" not in status_markdown(snap) and calls == [s.experiment.sim]
    finally:
        release.set()
        s.stop()


def test_a_compile_after_an_install_runs_in_a_child_and_the_page_says_so(monkeypatch):
    from cc_viz.batch import warmup
    from cc_viz.viz.status_text import status_markdown

    started, release = threading.Event(), threading.Event()

    def child(tick, timeout_s=600.0):  # the compile in its child process, held until released
        started.set()
        while not release.wait(0.05):
            tick(1.0)
        return True, ""
    monkeypatch.setattr(warmup, "is_cached", lambda: False)
    monkeypatch.setattr(warmup, "compile_in_child", child)
    s = Session("approach", speed=math.inf).start()
    try:
        assert started.wait(WAIT_S) and s.wait_until(lambda snap: snap.compiling, WAIT_S)
        s.run(1)
        time.sleep(0.3)  # a negative check: time for a wrong loop to start the trial anyway
        snap = s.snapshot()
        assert snap.preparing and snap.compiling and snap.trial is None and not snap.rows
        assert "**compiling the control kernels, first start only, ~20 s**: trials start when it is ready" in \
            status_markdown(snap)
        release.set()
        assert s.wait_idle(WAIT_S)
        snap = s.snapshot()
        assert not snap.compiling and not snap.preparing and [r.status for r in snap.rows] == ["ok"]
        assert "compiling" not in status_markdown(snap)
    finally:
        release.set()
        s.stop()


_WARM_CHECK = """
from numba.core.registry import CPUDispatcher
from cc_viz.control import kernels
from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task
from cc_viz.trial.compiled_step import warm_up
ex = Experiment(load_task("approach"))
warm_up(ex.sim)
dispatchers = {n: f for n, f in vars(kernels).items() if isinstance(f, CPUDispatcher)}
before = {n: len(f.signatures) for n, f in dispatchers.items()}
ex.run_trial()
print(before["run_steps"], {n: len(f.signatures) - before[n] for n, f in dispatchers.items()
                            if len(f.signatures) != before[n]})
"""


def test_warm_up_loads_every_kernel_a_trial_calls_with_its_types():
    # In a fresh process (here every kernel has run already): after warm_up, a trial adds no
    # signature, so nothing is left to compile at its first step.
    out = subprocess.run([sys.executable, "-c", _WARM_CHECK], capture_output=True, text=True, timeout=300,
                         cwd=pathlib.Path(__file__).resolve().parents[2])
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[0] == "1 {}"  # the compiled step loaded; no kernel added by the trial
