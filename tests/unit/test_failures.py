"""No input ends a run with a traceback: learning that raises becomes the trial's error status
(Experiment.learn_or_fail), a headless run whose trial cannot run keeps its files and says so
in one line, and --resume refuses a malformed state.json of any shape (rundir.load_run)."""

import json
import types

import pytest

from cc_viz.batch import headless
from cc_viz.learning import experiment, learned, rundir
from cc_viz.task.load import load_task
from cc_viz.trial.records import TrialRecord


def _record(status="ok"):
    return TrialRecord(status=status, controller="framework", completion_time_s=1.0, transition_time_s=0.0,
                       tracking_error_m=0.0, timeline_error_m=0.0, peak_acceleration_mps2=0.0, peak_jerk_mps3=0.0,
                       peak_force_n=0.0, contacts=[])


def test_learning_that_raises_is_the_trials_error_status_and_learning_so_far_is_kept():
    task = load_task("zigzag")
    calls = []

    def learn(record):  # the real rules changed a belief, then failed (a ValueError in learning)
        calls.append(record.status)
        if record.status == "ok":
            ex.learned.approach_velocity["table"] = 1e300
            raise ValueError("math domain error")
        ex.trials.append(record.status)

    ex = types.SimpleNamespace(task=task, learned=learned.Learned.initial(task), trials=[], learn=learn,
                               _forward_model_before={"before": "the trial"})

    def learn_and_forget(record):  # what learn() does first: an "ok" trial's forward model is kept
        ex._forward_model_before = None if record.status == "ok" else ex._forward_model_before
        forward.append(ex._forward_model_before)
        learn(record)
    forward = []
    ex.learn = learn_and_forget
    before = ex.learned.to_dict()
    record = _record()
    experiment.Experiment.learn_or_fail(ex, record)
    assert record.status == "error: learning: ValueError: math domain error"
    assert calls == ["ok", record.status] and ex.trials == [record.status]   # kept in the history
    assert ex.learned.to_dict() == before                                    # the half-done learning undone
    assert not learned.learns_from(record)
    assert forward == [None, {"before": "the trial"}]  # the error's learn() can undo the trial's online learning


class _Ex:
    """A stand-in experiment whose second trial cannot even be planned."""

    task = types.SimpleNamespace(name="zigzag", source="zigzag.toml", seed=0)
    controller = "framework"
    sim = dyn = None

    def __init__(self):
        self.trials, self.discarded = [], 0

    def run_trial(self):
        if self.trials:
            raise OverflowError("(34, 'Numerical result out of range')")
        self.trials.append(1)
        return _record()

    def discard_trial(self):
        self.discarded += 1


def test_a_headless_trial_that_raises_keeps_the_trials_before_it_and_is_one_line(tmp_path, monkeypatch, capsys):
    saved = []
    monkeypatch.setattr(headless, "write_run", lambda ex, out, requested, interrupted=False: saved.append(
        (len(ex.trials), requested)))
    monkeypatch.setattr(headless, "_load_step", lambda ex: None)  # the stand-in has no simulator
    monkeypatch.setattr(headless.series, "save_latest", lambda ex, out: None)  # nor a trial series
    ex = _Ex()
    assert headless.run_trials(ex, 3, tmp_path / "run") == headless.EXIT_FAILED
    assert saved == [(1, 3), (1, 3)] and ex.discarded == 1   # after trial 1, and again when trial 2 failed
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("cc-viz: error")]
    assert err == [f"cc-viz: error: trial 2: OverflowError: (34, 'Numerical result out of range'); 1 of 3 trials "
                   f"saved in {tmp_path / 'run'} (continue with --resume {tmp_path / 'run'})"]


MALFORMED = {
    "100k-deep array": "[" * 100_000 + "]" * 100_000,
    "100k-deep object": '{"a": ' * 100_000 + "1" + "}" * 100_000,
    "a 5000-digit number": '{"version": ' + "9" * 5000 + "}",
    "run is a list": '{"version": 1, "run": [1, 2]}',
    "trials_requested a string": '{"version": 1, "run": {"trials_requested": "5"}}',
    "learn_from a float": '{"version": 1, "app": {"learn_from": 1.5}}',
    "task is a list": '{"version": 1, "task": [1, 2, 3]}',
    "task deeply nested": '{"version": 1, "task": {"name": ' + "[" * 900 + "]" * 900 + "}}",
    "trials of the wrong type": '{"version": 1, "task": {}, "controller": 3, "learned": 1, "forward_model": 2, '
                                '"trials": "x"}',
    "a string": '"state"',
    "null": "null",
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_resume_refuses_a_malformed_state_of_any_shape_with_one_line(tmp_path, case):
    (tmp_path / rundir.STATE_FILE).write_text(MALFORMED[case])
    with pytest.raises(ValueError) as info:
        rundir.load_run(tmp_path)
    lines = str(info.value).splitlines()
    assert len(lines) == 1 and lines[0].startswith(str(tmp_path / rundir.STATE_FILE)), lines
    # short, apart from the file's path (named twice; pytest's temporary paths grow with their count)
    assert len(lines[0].replace(str(tmp_path), "")) < 400, lines[0]
    json.dumps(str(info.value))  # plain text
