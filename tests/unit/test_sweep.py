"""Sweep statistics and parsing (no physics): the CI against a hand computation, seeds, grid, errors."""

import math

import pytest

import app
from cc_viz.batch import sweep
from cc_viz.task import overrides
from cc_viz.task.load import load_task


def test_ci95_matches_a_hand_computation():
    # x = 1, 2, 3, 4: mean 2.5, s^2 = (2.25 + 0.25 + 0.25 + 2.25) / 3 = 5/3, t_{0.975, 3} = 3.182446305
    s = sweep.ci95([1.0, 2.0, 3.0, 4.0])
    half = 3.182446305 * math.sqrt(5 / 3) / 2
    assert s["n"] == 4 and s["mean"] == 2.5
    assert s["std"] == pytest.approx(math.sqrt(5 / 3), rel=1e-12)
    assert s["half_width"] == pytest.approx(half, rel=1e-8)
    assert s["ci95"] == pytest.approx([2.5 - half, 2.5 + half], rel=1e-8)


def test_ci95_of_one_value_and_with_missing_values():
    assert sweep.ci95([3.0])["half_width"] is None and sweep.ci95([3.0])["mean"] == 3.0
    s = sweep.ci95([1.0, None, float("nan"), 3.0])  # missing values are dropped: n = 2
    assert s["n"] == 2 and s["half_width"] == pytest.approx(12.7062047, rel=1e-6)  # t_{0.975,1} sqrt(2) / sqrt(2)
    assert sweep.ci95([])["mean"] is None


@pytest.mark.parametrize("text, seeds", [("3", [0, 1, 2]), ("2-4", [2, 3, 4]), ("0-1,5", [0, 1, 5]),
                                         ("7-7", [7]), ("1,1,0", [0, 1])])
def test_parse_seeds(text, seeds):
    assert sweep.parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["0", "5-2", "a", "-1", "1-", "1,,2", "1.5"])
def test_bad_seeds_name_the_option_and_the_forms(text):
    with pytest.raises(sweep.SweepError, match=r"--seeds .*N \(seeds 0..N-1\), A-B"):
        sweep.parse_seeds(text)


def test_grid_of_two_sweeps_and_run_names():
    task = load_task("three_contacts")
    plan = sweep.make_plan("three_contacts", task, "framework", 2, [0, 1],
                           ["controller.confidence=0.8,0.9", "contact.*.beta=0.002,0.003,0.004"])
    assert len(plan.points) == 6 and plan.keys == ["controller.confidence", "contact.*.beta"]
    names = [n for n, _, _ in plan.runs()]
    assert len(names) == len(set(names)) == 12
    assert names[0] == "controller.confidence=0.8,contact.all.beta=0.002,seed=0"


def test_overrides_change_the_fields_they_name_only():
    task = load_task("three_contacts")
    t = overrides.apply_overrides(task, {"contact.*.beta": 0.002, "contact.wall.target_force_n": 6.0,
                                     "contact.table.std_m": 0.03, "noise.ft_force_n": 0.1})
    assert [c.beta for c in t.contacts] == [0.002] * 3
    assert [c.target_force_n for c in t.contacts] == [8.0, 6.0, 8.0]
    assert t.contact("table").std_m == (0.03, 0.03, 0.03) and t.noise.ft_force_n == 0.1
    assert t.controller == task.controller


@pytest.mark.parametrize("spec, message", [
    ("controller.confidense=0.9", r"unknown key 'controller.confidense'; allowed: controller.<.*confidence"),
    ("contact.door.beta=0.1", r"unknown key 'contact.door.beta'.*contact.<\*\|table\|wall\|obstacle>"),
    ("controller.confidence=0.9,high", r"'high' is not a finite number"),
    ("controller.confidence", r"expected KEY=V1,V2"),
    ("controller.confidence=1.5", r"--sweep controller.confidence=1.5: .*between 0 and 1, got 1.5"),
    ("controller.stiffness=100", r"unknown key"),  # 6 gains of two units: not one number
])
def test_bad_sweeps_name_the_option_and_what_is_allowed(spec, message):
    with pytest.raises(sweep.SweepError, match=message):
        sweep.make_plan("three_contacts", load_task("three_contacts"), "framework", 1, [0], [spec])


@pytest.mark.parametrize("argv, message", [
    (["--sweep", "controller.nope=1"], "--sweep 'controller.nope=1': unknown key"),
    (["--seeds", "3-1"], "--seeds '3-1'"),
    (["--seeds", "2", "--jobs", "0"], "--jobs must be at least 1"),
    (["--experiment", "h2", "--seeds", "2", "--sweep", "controller.confidence=0.9"], "--experiment takes only"),
    (["--seeds", "2", "--ray", "local", "--ray-address", "auto"], "exclude each other"),
])
def test_bad_sweep_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, argv, message):
    out = tmp_path / "sweep"
    assert app.main(["--headless", "--task", "approach", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cc-viz: error: ") and message in err[0]
    assert not out.exists()


def test_the_command_runs_with_one_blas_thread_unless_the_user_chose(monkeypatch):
    """cc_viz.cli sets the thread limits before numpy loads (OpenBLAS reads them once, at load)."""
    import subprocess
    import sys

    from cc_viz.batch.runner import WORKER_ENV
    check = ("import sys, os, cc_viz.cli; print('numpy' in sys.modules or os.environ['OPENBLAS_NUM_THREADS'])")
    for key in WORKER_ENV:
        monkeypatch.delenv(key, raising=False)
    out = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "1", out.stderr
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    out = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "2", out.stderr
