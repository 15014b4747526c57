"""The examples/ of library use run as a user runs them (a subprocess, small: one trial)."""

import os
import pathlib
import subprocess
import sys

import numpy as np

from cc_viz.trial.series import load_trial

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _run(args, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    r = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def test_run_and_plot_saves_the_series_and_plots_it(tmp_path):
    out = _run([str(ROOT / "examples" / "run_and_plot.py"), "--trials", "1", "--seed", "1", "--out", "ex"], tmp_path)
    assert "trial 1: ok" in out
    s = load_trial(tmp_path / "ex" / "trial_001.npz")
    assert (s.task, s.seed, s.trial) == ("approach", 1, 1)
    assert (-s["force"][:, 2]).max() > 5.0  # it pressed down on the table (the tool's force on it, -z)
    png = (tmp_path / "ex" / "trial_001.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_sweep_setting_runs_each_value_and_a_longer_blend_is_slower(tmp_path):
    out = _run([str(ROOT / "examples" / "sweep_setting.py"), "--values", "0.1,0.6", "--trials", "1"], tmp_path)
    rows = [line.split() for line in out.splitlines()[1:]]
    assert [float(r[0]) for r in rows] == [0.1, 0.6]
    times = np.array([float(r[1]) for r in rows])
    assert times[1] > times[0]  # a 0.6 s blend before the region costs time over a 0.1 s one


def test_press_table_prints_a_faster_approachs_harder_impact(tmp_path):
    forces = []
    for v in ("0.04", "0.10"):
        out = _run([str(ROOT / "examples" / "press_table.py"), "--speed", v], tmp_path)
        forces.append(float(out.split("impact force")[1].split("N")[0]))
    assert 2.0 < forces[0] < forces[1] < 20.0, forces  # monotonic in the speed (the paper's Fig. 5)
