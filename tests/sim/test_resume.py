"""Nothing learned is lost: state after every trial, --resume, interruption, bad resume directories."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

import app

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _summary(path):
    s = json.loads((path / "summary.json").read_text())
    s.pop("run")
    return s


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    assert app.main(["--headless", "--task", "approach", "--trials", "5", "--out", str(out)]) == 0
    return out


def test_resume_after_two_of_five_equals_the_uninterrupted_run(tmp_path, uninterrupted):
    out = tmp_path / "run"
    assert app.main(["--headless", "--task", "approach", "--trials", "2", "--out", str(out)]) == 0
    state = json.loads((out / "state.json").read_text())
    state["run"]["trials_requested"] = 5  # as if a run of 5 had stopped after trial 2
    (out / "state.json").write_text(json.dumps(state))
    assert app.main(["--headless", "--resume", str(out)]) == 0
    resumed = json.loads((out / "summary.json").read_text())
    assert resumed["run"]["complete"] and resumed["run"]["trials_done"] == 5
    assert _summary(out) == _summary(uninterrupted)  # every number, to the last bit


def test_sigterm_mid_run_keeps_the_last_completed_trial_and_resume_finishes_it(tmp_path, uninterrupted):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "app.py", "--headless", "--task", "approach", "--trials", "5",
                             "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:  # wait until trial 2 is saved, then stop the run
        try:
            if len(json.loads((out / "state.json").read_text())["trials"]) >= 2:
                break
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            pass
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.fail("the run finished before the signal arrived; nothing was tested")
    assert proc.returncode == 130, err
    assert "interrupted" in err and "--resume" in err
    partial = json.loads((out / "summary.json").read_text())
    assert partial["run"]["partial"] and partial["run"]["interrupted"]
    done = partial["run"]["trials_done"]
    assert 2 <= done < 5
    assert partial["trials"] == _summary(uninterrupted)["trials"][:done]  # completed trials intact
    assert not list(out.glob("*.tmp"))
    assert app.main(["--headless", "--resume", str(out)]) == 0
    assert _summary(out) == _summary(uninterrupted)


def test_resume_with_trials_adds_that_many_more(tmp_path, uninterrupted, capsys):
    out = tmp_path / "run"
    assert app.main(["--headless", "--task", "approach", "--trials", "2", "--out", str(out)]) == 0
    assert app.main(["--headless", "--resume", str(out), "--trials", "3"]) == 0   # 2 + 3 = 5
    resumed = json.loads((out / "summary.json").read_text())
    assert resumed["run"] == {"complete": True, "partial": False, "interrupted": False, "trials_requested": 5,
                              "trials_done": 5}
    assert _summary(out) == _summary(uninterrupted)
    assert "trials 3-5 of 'approach'" in capsys.readouterr().err


def test_resume_refuses_another_controller_and_seed(tmp_path, capsys):
    out = tmp_path / "run"
    assert app.main(["--headless", "--task", "approach", "--trials", "1", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    assert app.main(["--headless", "--resume", str(out), "--controller", "reactive"]) == 2
    assert "the run used the framework controller, not reactive" in capsys.readouterr().err
    assert app.main(["--headless", "--resume", str(out), "--seed", "7"]) == 2
    assert "the run used seed 0, not 7" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


@pytest.mark.parametrize("damage, message", [
    (lambda d: (d / "state.json").unlink(), "no state.json in it"),
    (lambda d: (d / "state.json").write_text('{"version": 1, "task": '), "cannot be read as JSON"),
    (lambda d: (d / "state.json").write_text('[1, 2]'), "not a cc-viz state"),
    (lambda d: _edit(d, lambda s: s["learned"]["approach_velocity_mps"].update(table=float("nan"))),
     "learned.approach_velocity_mps"),
    (lambda d: _edit(d, lambda s: s["learned"]["filters"]["table"].update(cov=[[1, 2, 3], [2, 1, 0], [3, 0, 1]])),
     "cov"),
    (lambda d: _edit(d, lambda s: s.pop("forward_model")), "missing key 'forward_model'"),
    (lambda d: _edit(d, lambda s: s["task"]["segment"][0].update(duration_s=-1)), "segment[0].duration_s"),
])
def test_a_damaged_resume_directory_is_refused_and_left_as_it_was(tmp_path, damage, message, capsys):
    out = tmp_path / "run"
    assert app.main(["--headless", "--task", "approach", "--trials", "1", "--out", str(out)]) == 0
    damage(out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    assert app.main(["--headless", "--resume", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_resume_refuses_a_missing_directory_and_another_task(tmp_path, capsys):
    assert app.main(["--headless", "--resume", str(tmp_path / "nope")]) == 2
    assert "no such directory" in capsys.readouterr().err
    out = tmp_path / "run"
    assert app.main(["--headless", "--task", "approach", "--trials", "1", "--out", str(out)]) == 0
    assert app.main(["--headless", "--resume", str(out), "--task", "zigzag"]) == 2
    assert "the run is of task 'approach', not 'zigzag'" in capsys.readouterr().err


def _edit(d, change):
    s = json.loads((d / "state.json").read_text())
    change(s)
    (d / "state.json").write_text(json.dumps(s))
