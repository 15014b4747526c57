"""``python app.py --headless`` in-process: outputs, their shape, and refusal of bad input."""

import csv
import json

import pytest

import app
from cc_viz import paper
from cc_viz.task import load_task

SUMMARY_TRIAL_KEYS = {"index", "status", "completion_time_s", "transition_time_s", "tracking_error_m",
                      "peak_acceleration_mps2", "peak_jerk_mps3", "contacts"}
SUMMARY_CONTACT_KEYS = {"name", "detected", "true_position_m", "measured_position_m", "prediction_error_m",
                        "belief_mean_m", "belief_std_m", "impact_force_n", "target_force_n", "approach_velocity_mps"}


def test_two_trials_write_summary_csv_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert app.main(["--headless", "--task", "approach", "--trials", "2", "--seed", "3", "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert "[##############################] 2/2" in printed.err  # the progress bar finished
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
    assert fit["n"] == 4 and 60 < fit["slope"] < 300  # N per m/s; the paper's is ~127
    for row in r.data["table1"]:
        assert row["error_n"] < 5.0, row
    v = r.data["convergence"]["velocity_mps"]
    f = r.data["convergence"]["impact_force_n"]
    assert v[0] == 0.1 and f[0] > 10.0    # 0.1 m/s hits harder than 10 N ...
    assert v[-1] < v[0]                    # ... so Eq. 4 slows the approach down
    assert abs(f[-1] - 10.0) < abs(f[0] - 10.0)
    assert "Table 1" in r.text and (tmp_path / "impact_fit.png").exists()
