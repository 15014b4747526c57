"""The compiled plain steps (``Trial.advance`` -> ``kernels.plain_steps``) against ``Trial.step``.

``run()`` does most steps of a trial in one compiled loop that steps MuJoCo through its C
``mj_step``; ``step()`` does every step in Python. Both must give the same trial to the bit: every
time series, every contact's numbers, the status, and what the experiment learns from it. The
tasks: the built-ins with each controller, generated ones (other scenes, contacts, moving
geoms), other noise and settings, and faults in the middle of a compiled run."""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from cc_viz import generate
from cc_viz.experiment import Experiment
from cc_viz.task import load_task, task_from_dict
from cc_viz.trial import Trial


def _by_step(trial: Trial) -> None:
    while trial.step():
        pass


def _by_run(trial: Trial) -> None:
    trial.run()  # Trial.advance: the plain steps compiled


def _by_advance(chunk: int):
    def run(trial: Trial) -> None:
        while trial.advance(chunk) == chunk:
            pass
    return run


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


def _differences(a, b) -> list:
    """Where two lists of TrialRecords differ (empty: the same to the bit)."""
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


def _learned(ex: Experiment) -> str:
    """What an experiment learned and its trials' entries (its saved state), exactly."""
    return repr(ex.state())


def _count_python_steps(monkeypatch) -> dict:
    calls = {"n": 0}
    real = Trial.step

    def counting(self):
        calls["n"] += 1
        return real(self)
    monkeypatch.setattr(Trial, "step", counting)
    return calls


@pytest.mark.parametrize("name,controller,n", [
    ("three_contacts", "framework", 3), ("zigzag", "framework", 2), ("approach", "framework", 3),
    ("three_contacts", "reactive", 1), ("zigzag", "cautious", 1)])
def test_compiled_steps_give_the_trial_of_python_steps_to_the_bit(name, controller, n, monkeypatch):
    task = load_task(name)
    slow, ex_slow = _trials(task, controller, n, _by_step)
    calls = _count_python_steps(monkeypatch)
    fast, ex_fast = _trials(task, controller, n, _by_run)
    steps = sum(len(r.series["t"]) for r in fast)
    assert [r.status for r in fast] == ["ok"] * n
    assert _differences(slow, fast) == []
    assert _learned(ex_slow) == _learned(ex_fast)
    # The comparison is not vacuous: nearly every step ran compiled.
    assert calls["n"] < 0.1 * steps, (calls["n"], steps)


@pytest.mark.parametrize("chunk", [1, 7, 250])
def test_advance_in_chunks_is_the_same_trial(chunk):
    # A chunk ends a compiled run anywhere (before a window, inside the impact window, ...).
    task = load_task("approach")
    slow, _ = _trials(task, "framework", 2, _by_step)
    fast, _ = _trials(task, "framework", 2, _by_advance(chunk))
    assert _differences(slow, fast) == []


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


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000))
def test_generated_tasks_give_the_same_trials(seed):
    # Other scenes, contact counts, surfaces and moving geoms than the built-ins.
    task = generate.generate(seed).task
    slow, ex_slow = _trials(task, "framework", 2, _by_step)
    fast, ex_fast = _trials(task, "framework", 2, _by_run)
    assert _differences(slow, fast) == []
    assert _learned(ex_slow) == _learned(ex_fast)


def test_a_task_whose_surfaces_move_gives_the_same_trials():
    # Generated task 7 moves its platform and its wall after trial 3: the scene is compiled again
    # (new MjData), and the compiled loop must step the new one.
    task = generate.generate(7).task
    assert {m.after_trial for m in task.moves} == {3}
    slow, ex_slow = _trials(task, "framework", 5, _by_step)
    fast, ex_fast = _trials(task, "framework", 5, _by_run)
    assert _differences(slow, fast) == []
    assert _learned(ex_slow) == _learned(ex_fast)
    moved = ex_fast.scene.model.geom("wall").pos - Experiment(task).scene.model.geom("wall").pos
    assert np.abs(moved).max() > 0.005  # the trials after the move ran on the moved scene


def _approach(edit) -> object:
    """The approach task with its dict edited by edit(d) (validated again)."""
    d = load_task("approach").to_dict()
    edit(d)
    return task_from_dict(d, "test")


def _noise(d):
    d["seed"], d["noise"] = 11, {"ft_force_n": 1.5, "encoder_rad": 2e-4}


def _no_noise(d):
    d["noise"] = {"ft_force_n": 0.0, "encoder_rad": 0.0}


def _late(d):  # P ends 2.5 cm above the table: the late-contact search finds it
    d["segment"][0]["position_m"][2] = 0.04
    d["contact"][0]["guess_m"][2] = 0.045


def _missed(d):  # 18.5 cm above: the search gives up
    d["segment"][0]["position_m"][2] = 0.2
    d["contact"][0]["guess_m"][2] = 0.2


def _early(d):  # believed 8.5 cm above the table, confidently: the touch comes first (the reflex)
    d["contact"][0]["guess_m"][2] = 0.1
    d["contact"][0]["std_m"] = [0.005, 0.005, 0.005]


def _hard(d):  # another target force and transition time
    d["contact"][0]["target_force_n"] = 25.0
    d["contact"][0]["max_impact_force_n"] = 50.0
    d["controller"]["transition_time_s"] = 0.25


@pytest.mark.parametrize("edit", [_noise, _no_noise, _late, _missed, _early, _hard], ids=lambda f: f.__name__[1:])
def test_edited_tasks_give_the_same_trials(edit):
    task = _approach(edit)
    slow, ex_slow = _trials(task, "framework", 2, _by_step)
    fast, ex_fast = _trials(task, "framework", 2, _by_run)
    print([r.status for r in fast], [c.reflex for r in fast for c in r.contacts])
    assert _differences(slow, fast) == []
    assert _learned(ex_slow) == _learned(ex_fast)
    if edit is _missed:
        assert fast[0].status.startswith("missed")
    if edit is _late:
        assert fast[0].status == "ok" and fast[0].contacts[0].detected


@pytest.mark.parametrize("fault,status", [
    ("nan", "aborted: simulation diverged (non-finite joint state)"),
    ("speed", "aborted: simulation diverged (joint speed")])
def test_a_fault_in_a_compiled_run_aborts_as_in_python(fault, status):
    # The fault is put into the state between two chunks: the compiled run that follows must stop
    # before the step and leave it to Trial.step, which aborts as it always did.
    def run(trial):
        done = 0
        while trial.advance(100) == 100:
            done += 100
            if done == 1200:
                trial.sim.data.qvel[trial.sim.scene.dof_adr[1]] = np.nan if fault == "nan" else 60.0

    def run_python(trial):
        done = 0
        while True:
            for _ in range(100):
                if not trial.step():
                    return
            done += 100
            if done == 1200:
                trial.sim.data.qvel[trial.sim.scene.dof_adr[1]] = np.nan if fault == "nan" else 60.0
    task = load_task("approach")
    slow, _ = _trials(task, "framework", 1, run_python)
    fast, _ = _trials(task, "framework", 1, run)
    assert fast[0].status.startswith(status)
    assert abs(fast[0].completion_time_s - 1.2) <= 0.0021
    assert _differences(slow, fast) == []
