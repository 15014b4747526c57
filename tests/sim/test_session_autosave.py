"""The app's session saves after every trial, per task, never over another run; --resume continues it."""

import json
import math

import numpy as np
import pytest

import app
from cc_viz.app.commands import Refused
from cc_viz.app.session import Session
from cc_viz.trial.series import load_trial

WAIT_S = 120.0


def _run(session, n):
    session.run(n)
    assert session.wait_idle(WAIT_S)


def _trials(path):
    return json.loads((path / "summary.json").read_text())["trials"]


def _same_series(a, b):
    """Two trial_NNN.npz files hold the same columns to the bit."""
    sa, sb = load_trial(a), load_trial(b)
    assert (sa.task, sa.trial, sa.seed) == (sb.task, sb.trial, sb.seed) and sa.columns.keys() == sb.columns.keys()
    for k in sa.columns:
        np.testing.assert_array_equal(sa[k], sb[k], err_msg=k)


@pytest.fixture(scope="module")
def headless3(tmp_path_factory):
    out = tmp_path_factory.mktemp("headless")
    assert app.main(["--headless", "--task", "approach", "--trials", "3", "--out", str(out)]) == 0
    return out


def test_every_trial_is_saved_in_its_tasks_directory_and_resume_continues_exactly(tmp_path, headless3):
    s = Session("approach", speed=math.inf, out=tmp_path).start()
    try:
        _run(s, 2)
        d = tmp_path / "approach"
        assert s.snapshot().save_dir == d
        state = json.loads((d / "state.json").read_text())
        assert len(state["trials"]) == 2 and state["run"]["complete"] and state["app"] == {"learn_from": 0}
        assert _trials(d) == _trials(headless3)[:2]          # the app's trials are the headless ones
        assert (d / "trials.csv").read_text().count("\n") == 3
        for name in ("trial_001.npz", "trial_002.npz"):            # the app saves each trial's series too
            _same_series(d / name, headless3 / name)
        assert not list(d.glob("*.tmp"))
        s.select_task("zigzag")
        assert s.wait_idle(WAIT_S)
        assert s.snapshot().save_dir == tmp_path / "zigzag"  # another task: its own directory
    finally:
        s.stop()
    assert Session("approach", out=tmp_path).snapshot().save_dir == tmp_path / "approach-2"  # never overwritten

    r = Session(None, speed=math.inf, out=tmp_path, resume=d).start()
    try:
        snap = r.snapshot()
        assert snap.task_label == "approach" and snap.save_dir == d
        assert [row.index for row in snap.rows] == [1, 2] and all(row.status == "ok" for row in snap.rows)
        np.testing.assert_array_equal(snap.beliefs["table"].mean, state["learned"]["filters"]["table"]["mean"])
        assert len(snap.true_points["table"]) == 2
        _run(r, 1)
        assert r.snapshot().rows[-1].index == 3
    finally:
        r.stop()
    assert _trials(d) == _trials(headless3)  # trial 3 after resuming == trial 3 of one run, to the bit
    _same_series(d / "trial_003.npz", headless3 / "trial_003.npz")


def test_stopping_mid_run_keeps_the_last_finished_trial_and_marks_the_run_interrupted(tmp_path):
    s = Session("approach", speed=math.inf, out=tmp_path).start()
    s.run(3)
    assert s.wait_until(lambda snap: len(snap.rows) == 1 and snap.trial is not None and snap.trial.k > 100, WAIT_S)
    s.pause(True)
    assert s.wait_until(lambda snap: snap.paused, WAIT_S)
    s.stop()
    state = json.loads((tmp_path / "approach" / "state.json").read_text())
    assert len(state["trials"]) == 1
    assert state["run"] == {"complete": False, "partial": True, "interrupted": True, "trials_requested": 3,
                            "trials_done": 1}


def test_a_failed_save_is_reported_and_the_session_keeps_serving(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    s = Session("approach", speed=math.inf, out=blocker).start()
    try:
        _run(s, 1)
        errors = [n for n in s.notices_since(0) if n.level == "error"]
        assert len(errors) == 1 and errors[0].title == "Could not save" and str(blocker) in errors[0].body
        _run(s, 1)
        assert [r.status for r in s.snapshot().rows] == ["ok", "ok"]   # learning went on in memory
        assert len(s.experiment.trials) == 2
    finally:
        s.stop()


def test_a_bad_resume_directory_is_refused(tmp_path):
    with pytest.raises(Refused, match="no such directory"):
        Session(resume=tmp_path / "nope")
    (tmp_path / "state.json").write_text('{"version": 1, "task"')
    with pytest.raises(Refused, match="cannot be read as JSON"):
        Session(resume=tmp_path)


def test_two_apps_on_one_out_never_lose_a_trial_and_a_held_directory_is_not_resumed(tmp_path):
    a = Session("approach", speed=math.inf, out=tmp_path).start()
    b = Session("approach", speed=math.inf, out=tmp_path).start()   # started before a saved anything
    try:
        assert (a.snapshot().save_dir, b.snapshot().save_dir) == (tmp_path / "approach", tmp_path / "approach-2")
        a.run(3)
        b.run(2)
        assert a.wait_idle(WAIT_S) and b.wait_idle(WAIT_S)
        assert [len(_trials(tmp_path / d)) for d in ("approach", "approach-2")] == [3, 2]  # each its own, all kept
        with pytest.raises(Refused, match="another cc-viz run"):
            Session(None, out=tmp_path, resume=tmp_path / "approach")   # a is still writing there
    finally:
        a.stop()
        b.stop()
    r = Session(None, out=tmp_path, resume=tmp_path / "approach")     # a has stopped: free again
    assert len(r.experiment.trials) == 3
    r.stop()
