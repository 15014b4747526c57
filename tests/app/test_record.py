"""Recording a finished trial (issue 16 item 3): frames vs duration, joint angles round-trip to the
tool positions the trial recorded, file names, the standalone page, and ``--headless --record``."""

import base64
import collections
import json
import re

import numpy as np
import pytest

from cc_viz import cli
from cc_viz.batch import replay
from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task
from cc_viz.trial.records import Recorder
from cc_viz.viz import record, replay_charts


@pytest.fixture(scope="module")
def trial():
    """One approach trial, with what it planned with."""
    ex = Experiment(load_task("approach"))
    beliefs, velocity = replay.beliefs_of(ex)
    rec = ex.run_trial()
    return ex, rec, replay.tape_of(ex, rec, 1, beliefs, velocity)


@pytest.fixture(scope="module")
def recording(trial):
    ex, _rec, tape = trial
    return record.record(tape, ex.scene, fps=25.0)


def test_frame_steps_one_per_frame_period_and_the_last_step():
    t = np.arange(1, 2911) * 0.001             # a 2.91 s trial at 1 kHz
    idx = replay.frame_steps(t, fps=25.0)
    assert idx[0] == 0 and idx[-1] == len(t) - 1
    assert len(idx) == int(np.floor(2.909 * 25)) + 2   # 73 frame times, then the last step
    np.testing.assert_allclose(np.diff(t[idx[:-1]]), 0.04, atol=1.5e-3)
    assert len(replay.frame_steps(t, fps=10.0)) == 31
    with pytest.raises(ValueError, match="fps"):
        replay.frame_steps(t, fps=0.0)


def test_joint_angles_are_recorded_and_round_trip_to_the_recorded_tool_positions(trial):
    ex, rec, _tape = trial
    s = rec.series
    assert Recorder.FIELDS["q"][:2] == (7, "rad")
    assert s["q"].shape == (len(s["t"]), 7)
    kin = replay.Kinematics(ex.scene)
    for k in np.linspace(0, len(s["t"]) - 1, 40).astype(int):
        np.testing.assert_allclose(kin.pose(s["q"][k]).ee, s["p"][k], atol=1e-9)
    assert np.linalg.norm(s["p"][-1] - s["p"][0]) > 0.1   # the arm moved: the check is not of a still pose


def test_the_recording_has_one_frame_per_step_picked_and_spans_the_trial(trial, recording):
    _ex, rec, tape = trial
    steps = replay.frame_steps(rec.series["t"], 25.0)
    assert recording.frames == len(steps)
    meta = record.read_viser(recording.viser)
    t = rec.series["t"]
    assert meta["durationSeconds"] == pytest.approx(t[-1] - t[0], abs=1e-9)
    times = [m[0] for m in meta["messages"]]
    assert times == sorted(times)
    # The wrist link is posed once per frame (it moves every frame of a trial that moves).
    hand = [m for m in meta["messages"] if m[1].get("type") == "SetPositionMessage"
            and m[1]["name"] == "/robot/panda_link7"]
    assert len(hand) >= recording.frames - 2
    kinds = collections.Counter(m[1].get("type") for m in meta["messages"])
    assert kinds["LineSegmentsMessage"] >= recording.frames - 1   # path, regions and a trace piece per frame
    assert kinds["IcosphereMessage"] >= 2                        # the belief region and its mean
    assert recording.stem == "approach-trial-001"


def test_the_page_is_standalone_and_carries_the_scene_and_the_charts(recording):
    page = recording.html
    embedded = re.search(r'window.__VISER_EMBED_DATA__="([A-Za-z0-9+/=]+)"', page).group(1)
    assert base64.b64decode(embedded) == recording.viser
    assert 'id="cc-viz-chart"' in page       # the charts: the trial's series, drawn by the page itself
    data = json.loads(re.search(r'<script type="application/json" id="cc-viz-chart-data">(.*?)</script>', page).group(1))
    assert [c["title"] for c in data["charts"]] == ["Path speed", "Acceleration", "End-effector force",
                                                     "Controller activation α"]
    assert len(data["t"]) == len(data["charts"][0]["series"][0]["y"]) <= replay_charts.MAX_POINTS
    assert data["t"][-1] == pytest.approx(recording.duration_s, abs=1e-3)
    assert data["duration"] == pytest.approx(recording.duration_s)
    assert not re.search(r'<(script|link|img)[^>]+(src|href)="(https?:)?//', page)  # nothing fetched
    assert len(page) < 3_000_000


def test_file_names_per_trial():
    assert replay.file_stem("approach", 7) == "approach-trial-007"
    assert replay.file_stem("my task/v2", 12) == "my_task_v2-trial-012"
    assert replay.file_stem("...", 1) == "task-trial-001"


def test_a_trial_without_joint_angles_is_refused_naming_the_series(trial):
    ex, rec, tape = trial
    old = replay.Tape(**{**tape.__dict__, "series": {k: v for k, v in rec.series.items() if k != "q"}})
    with pytest.raises(ValueError, match="'q'"):
        record.record(old, ex.scene)


def test_headless_record_writes_both_files_for_every_trial(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["--headless", "--task", "approach", "--trials", "2", "--record", "--out", str(out)]) == 0
    for i in (1, 2):
        viser_file, page = out / f"approach-trial-00{i}.viser", out / f"approach-trial-00{i}.html"
        assert record.read_viser(viser_file.read_bytes())["durationSeconds"] > 1.0
        assert "__VISER_EMBED_DATA__" in page.read_text() and f"trial {i}" in page.read_text()
    assert "viser" not in capsys.readouterr().out.lower()   # viser's banner stays out of the run's output
    assert not list(out.glob("*.tmp"))


def test_a_failing_recording_is_one_warning_and_the_run_goes_on(tmp_path, capsys, monkeypatch):
    def broken(*a, **k):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(record, "record", broken)
    out = tmp_path / "run"
    assert cli.main(["--headless", "--task", "approach", "--trials", "1", "--record", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.count("no recording written") == 1 and "disk on fire" in err
    assert (out / "summary.json").is_file() and not list(out.glob("*.viser"))


@pytest.mark.parametrize("extra", [[], ["--headless", "--experiment", "h1"], ["--headless", "--seeds", "2"]])
def test_record_outside_a_headless_run_of_trials_is_refused(extra, capsys):
    assert cli.main(["--record", *extra]) == 2
    assert "--record" in capsys.readouterr().err


def test_the_committed_example_replay_is_small_and_standalone():
    import pathlib

    page = pathlib.Path(__file__).resolve().parents[2] / "static" / "replay_approach_trial1.html"
    assert page.stat().st_size < 3_000_000
    text = page.read_text()
    data = base64.b64decode(re.search(r'window.__VISER_EMBED_DATA__="([A-Za-z0-9+/=]+)"', text).group(1))
    assert record.read_viser(data)["durationSeconds"] > 1.0
    assert "approach, trial 1" in text and 'id="cc-viz-chart"' in text


def test_a_thinned_trial_records_like_the_full_one(trial):
    """An older trial keeps every 20th step (replay.Shelf, like Experiment.records): its recording
    spans the same time, poses the robot from kept steps and draws its trace from every kept step."""
    ex, _rec, tape = trial
    thin = replay.thinned(tape.series, 20)
    n = len(tape.series["t"])
    assert len(thin["t"]) == -(-n // 20) + ((n - 1) % 20 != 0) and thin["t"][-1] == tape.series["t"][-1]
    assert replay.trace_stride(tape.series["t"]) == 10 and replay.trace_stride(thin["t"]) == 1
    small = replay.Tape(**{**tape.__dict__, "series": thin})
    rec = record.record(small, ex.scene, fps=25.0)
    full = record.record(tape, ex.scene, fps=25.0)
    assert rec.duration_s == full.duration_s and abs(rec.frames - full.frames) <= 1
    meta = record.read_viser(rec.viser)
    assert meta["durationSeconds"] == pytest.approx(record.read_viser(full.viser)["durationSeconds"], abs=0.03)


def test_the_shelf_keeps_the_first_and_latest_in_full_and_thins_the_others():
    t = np.arange(1000) / 1000.0
    series = {"t": t, "q": np.zeros((1000, 7)), "p": np.zeros((1000, 3)), "phase": np.zeros(1000)}
    shelf = replay.Shelf(keep_full=2, thin=20, cap=4)
    for i in range(1, 6):
        shelf.add(replay.Finished(index=i, status="ok", duration_s=0.999, series=series, detected={},
                                  target_forces={}, detected_at_s={}, region_entries=()))
    assert shelf.indices() == [1, 3, 4, 5]                     # the cap drops the oldest after the first
    assert [shelf.get(i).stride for i in shelf.indices()] == [1, 20, 1, 1]
    assert len(shelf.get(3).series["t"]) == 51 and shelf.get(3).series["t"][-1] == t[-1]
    # a number reused after a reset replaces it
    shelf.add(replay.Finished(index=5, status="aborted: x", duration_s=0.5, series=series, detected={},
                              target_forces={}, detected_at_s={}, region_entries=()))
    assert shelf.get(5).status == "aborted: x" and len(shelf.indices()) == 4
    assert shelf.get(2) is None
