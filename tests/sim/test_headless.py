"""``python app.py --headless`` in-process: outputs, their shape, and refusal of bad input."""

import csv
import json
import re

import numpy as np
import pytest

import app
from cc_viz.batch import paper
from cc_viz.task.load import load_task
from cc_viz.trial.records import Recorder
from cc_viz.trial.series import load_trial

SUMMARY_TRIAL_KEYS = {"index", "status", "completion_time_s", "transition_time_s", "tracking_error_m",
                      "peak_acceleration_mps2", "peak_jerk_mps3", "contacts"}
SUMMARY_CONTACT_KEYS = {"name", "detected", "true_position_m", "measured_position_m", "prediction_error_m",
                        "belief_mean_m", "belief_std_m", "impact_force_n", "target_force_n", "approach_velocity_mps"}


def test_two_trials_write_summary_csv_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert app.main(["--headless", "--task", "approach", "--trials", "2", "--seed", "3", "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert re.search(r"^\[2/2\] trial 2: ok, [0-9.]+ s \(elapsed \d\d:\d\d, eta 00:00\)$", printed.err, re.M)  # off a tty
    assert printed.out.count("detected") == 2                    # one table row per trial
    s = json.loads((out / "summary.json").read_text())
    assert (s["task"], s["controller"], s["seed"]) == ("approach", "framework", 3)
    assert s["config"]["seed"] == 3 and s["config"]["contact"][0]["name"] == "table"
    assert s["run"] == {"complete": True, "partial": False, "interrupted": False, "trials_requested": 2,
                        "trials_done": 2}
    assert [t["index"] for t in s["trials"]] == [1, 2]
    for t in s["trials"]:
        assert SUMMARY_TRIAL_KEYS <= set(t)
        assert t["status"] == "ok"
        c = t["contacts"][0]
        assert SUMMARY_CONTACT_KEYS <= set(c)
        assert c["detected"] and abs(c["true_position_m"][2] - 0.015) < 0.003
        assert c["target_force_n"] == 10.0
    # Trial 2 planned with the belief trial 1 updated: its prediction error is far smaller.
    assert s["trials"][1]["contacts"][0]["prediction_error_m"] < 0.2 * s["trials"][0]["contacts"][0]["prediction_error_m"]
    rows = list(csv.DictReader((out / "trials.csv").open()))
    assert [r["trial"] for r in rows] == ["1", "2"]
    assert float(rows[0]["completion_time_s"]) == pytest.approx(s["trials"][0]["completion_time_s"], abs=1e-3)
    state = json.loads((out / "state.json").read_text())
    assert state["trials"] == s["trials"] and state["learned"] == s["learned"]
    for name in ("trial_first.png", "trial_last.png", "belief_std.png", "approach_velocity.png", "impact_force.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    assert not list(out.glob("*.tmp"))
    # Each trial's 1 kHz series: every recorded column, its units, and the trial's metrics from them.
    assert sorted(p.name for p in out.glob("trial_*.npz")) == ["trial_001.npz", "trial_002.npz"]
    for t, row in zip(s["trials"], rows):
        ts = load_trial(out / f"trial_{t['index']:03d}.npz")
        assert (ts.task, ts.seed, ts.controller, ts.trial, ts.status) == ("approach", 3, "framework", t["index"], "ok")
        assert ts.dt_s == 0.001 and set(ts.columns) == set(Recorder.FIELDS)
        assert ts.units["force"] == "N" and ts.units["q"] == "rad" and ts["q"].shape == (len(ts), 7)
        np.testing.assert_allclose(np.diff(ts["t"]), ts.dt_s, atol=1e-9)
        # the printed error is the CSV's timeline_error_m, the mean |P(t) - p| over the steps saved
        err = np.linalg.norm(ts["p_nominal"] - ts["p"], axis=1).mean()
        assert float(row["timeline_error_m"]) == pytest.approx(t["timeline_error_m"], abs=1e-5)
        assert err == pytest.approx(t["timeline_error_m"], rel=0.02)
        assert np.linalg.norm(ts["force"], axis=1).max() == pytest.approx(t["peak_force_n"], rel=0.05)
    assert "timeline_error cm" in printed.out and "trials.csv: time = completion_time_s" in printed.out


def test_figures_in_every_format_with_labelled_lines_and_the_run_stamped(tmp_path, capsys):
    out = tmp_path / "run"
    assert app.main(["--headless", "--task", "three_contacts", "--trials", "1", "--seed", "2", "--out", str(out),
                     "--format", "png,pdf,svg"]) == 0
    for stem in ("trial_first", "belief_std", "approach_velocity", "impact_force"):
        assert (out / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / f"{stem}.pdf").read_bytes()[:5] == b"%PDF-"
        svg = (out / f"{stem}.svg").read_text()
        assert "task three_contacts, seed 2, framework controller" in svg, stem  # the stamp, as text
    trial = (out / "trial_first.svg").read_text()
    for label in ("region of table entered", "region of wall entered", "F_d table, wall, obstacle (8 N)",
                  "|F|", "retimed plan", "alpha"):
        assert label in trial, label
    assert "F_d table, wall, obstacle (8 N)" in (out / "impact_force.svg").read_text()
    assert "wrote " + str(out / "trial_first.pdf") in capsys.readouterr().out


def test_an_unknown_figure_format_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "x"
    assert app.main(["--headless", "--task", "approach", "--format", "png,jpg", "--out", str(out)]) == 2
    assert "--format: jpg: choose from png, pdf, svg" in capsys.readouterr().err
    assert not out.exists()


def test_a_malformed_task_file_exits_nonzero_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    text = open(load_task("approach").source).read()
    bad.write_text(text.replace("duration_s = 2.5", "duration_s = -1.0").replace("beta = 0.003", 'beta = "fast"'))
    out = tmp_path / "never"
    assert app.main(["--headless", "--task", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml: segment[0].duration_s: must be a finite number > 0" in err  # file and field
    assert "segment[0].duration_s" in err and "contact[0].beta" in err  # one line per problem
    assert not out.exists()


@pytest.mark.parametrize("argv, message", [
    (["--headless", "--task", "no_such_task"], "no_such_task"),
    (["--headless", "--task", "zigzag", "--trials", "0"], "--trials must be at least 1"),
    (["--headless", "--task", "zigzag", "--seed", "-1"], "--seed must be >= 0"),
])
def test_bad_arguments_exit_2_with_a_message(tmp_path, capsys, argv, message):
    out = tmp_path / "x"
    assert app.main(argv + ["--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_unparseable_arguments_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        app.main(["--headless", "--trials", "five"])
    assert exc.value.code == 2
    assert "--trials" in capsys.readouterr().err


def test_h2_small_sweep_fits_a_line_and_the_update_rule_slows_down(tmp_path):
    r = paper.h2(tmp_path, sweep_mps=(0.03, 0.09), repeats=2, targets_n=(10, 16), convergence_trials=3)
    fit = r.data["fit"]
    print(r.text)
    # The fit is the least-squares line through the sweep's own pairs (an independent polyfit).
    vs = [p["velocity_mps"] for p in r.data["sweep"]]
    fs = [p["impact_force_n"] for p in r.data["sweep"]]
    assert vs == [0.03, 0.03, 0.09, 0.09]
    slope, intercept = np.polyfit(vs, fs, 1)
    assert fit["n"] == 4 and fit["slope"] == pytest.approx(slope, rel=1e-9) and fit["intercept"] == pytest.approx(
        intercept, abs=1e-9)
    assert 60 < fit["slope"] < 300  # N per m/s; the paper's is ~127
    # Table 1: each target's velocity is the fit's inverse at that target, and the force it gives
    # follows the target (a table that ignored the target would give the same force twice).
    rows = r.data["table1"]
    for row in rows:
        assert row["velocity_mps"] == pytest.approx((row["target_force_n"] - intercept) / slope, rel=1e-9), row
        assert row["error_n"] < 4.0, row  # a 4-impact line (the full H2 sweep: 1.3 N mean)
    lo, hi = rows
    assert hi["velocity_mps"] > 1.2 * lo["velocity_mps"]
    assert hi["measured_force_n"] - lo["measured_force_n"] > 0.5 * (hi["target_force_n"] - lo["target_force_n"])
    # Eq. 4 from 0.1 m/s at beta = 0.003 towards 10 N: every step is the rule applied to the last force.
    v = r.data["convergence"]["velocity_mps"]
    f = r.data["convergence"]["impact_force_n"]
    assert v[0] == 0.1 and f[0] > 10.0    # 0.1 m/s hits harder than 10 N ...
    for k in range(len(v) - 1):
        assert v[k + 1] == pytest.approx(v[k] + 0.003 * (10.0 - f[k]), rel=1e-12)
    assert v[-1] < v[0]                    # ... so Eq. 4 slows the approach down
    assert abs(f[-1] - 10.0) < 0.5 * abs(f[0] - 10.0)
    assert "Table 1" in r.text and (tmp_path / "impact_fit.png").exists()


@pytest.fixture(scope="module")
def h1_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("h1")
    assert app.main(["--experiment", "h1", "--out", str(out)]) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_experiment_h1_enters_the_transition_phase_in_the_first_valley_in_trial_1_only(h1_run):
    out, data = h1_run
    assert data["entered_region_in_first_valley"] == [True, False, False]
    s = data["summary"]["trials"]
    assert [t["status"] for t in s] == ["ok"] * 3
    # The paper's claims, with margins (README seed 0: 6.8 -> 0.3 cm, 10.7 -> 6.7 s).
    assert s[2]["timeline_error_m"] <= 0.25 * s[0]["timeline_error_m"]
    assert s[2]["completion_time_s"] <= 0.8 * s[0]["completion_time_s"]
    assert max(s[2]["contacts"][0]["belief_std_m"]) < 0.1 * max(s[0]["contacts"][0]["belief_std_m"])
    report = (out / "report.txt").read_text()
    assert "transition phase in the first valley          yes -> no" in report
    for name in ("trial_first.png", "trial_last.png", "belief_std.png"):
        assert (out / name).stat().st_size > 10_000, name


def test_experiment_h3_beats_both_baselines_and_gets_faster(tmp_path):
    out = tmp_path / "h3"
    assert app.main(["--experiment", "h3", "--out", str(out)]) == 0
    data = json.loads((out / "summary.json").read_text())
    s = data["framework"]["trials"]
    first, last = s[0], s[-1]
    assert len(s) == 5 and all(t["status"] == "ok" for t in s)
    assert last["completion_time_s"] <= 0.75 * first["completion_time_s"]     # README: 16.0 -> 7.6 s
    for c1, c5 in zip(first["contacts"], last["contacts"]):
        assert c1["prediction_error_m"] > 0.08 and c5["prediction_error_m"] < 2.5e-3, c1["name"]
    peak = lambda t: max(c["impact_force_n"] for c in t["contacts"])  # noqa: E731
    reactive, cautious = data["baselines"]["reactive"], data["baselines"]["cautious"]
    assert peak(last) <= 0.7 * peak(reactive)                                 # seed 0: 8.2 vs 13.3 N
    assert last["completion_time_s"] <= 0.75 * cautious["completion_time_s"]  # README: 7.6 vs 16.0 s
    assert reactive["controller"] == "reactive" and cautious["controller"] == "cautious"
    assert "framework" in (out / "report.txt").read_text()


def test_experiment_with_resume_is_refused(tmp_path, capsys):
    out = tmp_path / "x"
    assert app.main(["--experiment", "h1", "--resume", str(tmp_path), "--out", str(out)]) == 2
    assert "--resume continues a run of trials; it does not apply to --experiment" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("argv", [["--headless", "--task", "approach", "--trials", "1"], ["--experiment", "h1"]])
def test_an_out_that_cannot_be_created_exits_2(tmp_path, capsys, argv):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert app.main(argv + ["--out", str(blocker / "run")]) == 2
    err = capsys.readouterr().err
    assert f"cc-viz: error: --out {blocker / 'run'}: cannot create the directory" in err
    assert blocker.read_text() == "not a directory"
