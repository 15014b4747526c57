"""Generated tasks in closed loop (small and fast): contacts met where the generator says, scheduled
moves applied to the MuJoCo model between the right trials, the parallel runner, the CLI."""

from __future__ import annotations

import json
import os
import sys

import mujoco
import numpy as np
import pytest

from cc_viz.batch.runner import Run, run_many, run_one
from cc_viz.learning.experiment import Experiment
from cc_viz.task import generate as gen_mod, generated
from cc_viz.task.load import load_task, task_from_dict

ONE_CONTACT, TWO_CONTACTS = 2, 1  # seeds chosen for speed (2.7 s and 5.9 s nominal)


def geom_pos(ex: Experiment, name: str) -> np.ndarray:
    return ex.sim.model.geom_pos[mujoco.mj_name2id(ex.sim.model, mujoco.mjtObj.mjOBJ_GEOM, name)].copy()


@pytest.mark.parametrize("seed", [ONE_CONTACT, TWO_CONTACTS])
def test_first_trial_meets_every_contact_where_the_generator_says(seed):
    g = gen_mod.generate(seed)
    ex = Experiment(g.task)
    rec = ex.run_trial()
    assert rec.status == "ok"
    for res, t in zip(rec.contacts, g.truth):
        assert res.detected and res.surface == t.surface
        assert abs(res.measured_position_m[t.axis] - t.coordinate_m) < 0.01
        assert abs(res.true_position_m[t.axis] - t.coordinate_m) < 0.005  # the truth is the geometry's


def test_move_is_applied_between_the_right_trials():
    g = gen_mod.generate(ONE_CONTACT)
    d = g.task.to_dict()
    d["move"] = [{"after_trial": 1, "geom": "table", "shift_m": [0.0, 0.0, 0.03]}]  # up: met early
    task = task_from_dict(d, "moved")
    ex = Experiment(task, "reactive")
    z0 = geom_pos(ex, "table")[2]
    r1 = ex.run_trial()
    assert geom_pos(ex, "table")[2] == z0  # still in place during trial 1
    r2 = ex.run_trial()
    assert geom_pos(ex, "table")[2] == pytest.approx(z0 + 0.03, abs=1e-12)
    truth = g.truth[0].coordinate_m
    assert abs(r1.contacts[0].measured_position_m[2] - truth) < 0.01
    assert abs(r2.contacts[0].measured_position_m[2] - (truth + 0.03)) < 0.01
    assert r2.contacts[0].surface == "table"
    # The learning is not told: the saved task is the file's, and a resumed run rebuilds the world
    # from the number of trials done.
    again = Experiment.from_state(ex.state())
    again.apply_moves()
    assert geom_pos(again, "table")[2] == pytest.approx(z0 + 0.03, abs=1e-12)
    again.trials = []
    again.apply_moves()  # back to the start (the app's "reset learning")
    assert geom_pos(again, "table")[2] == z0


def test_generated_move_matches_truth_at():
    seed = next(s for s in range(50) if gen_mod.generate(s).moved)
    g = gen_mod.generate(seed)
    ex = Experiment(g.task)
    ex.trials = [{}] * generated.MOVE_AFTER_TRIAL  # as if three trials were done
    before = {m.geom: geom_pos(ex, m.geom) for m in g.task.moves}
    ex.apply_moves()
    for m in g.task.moves:
        np.testing.assert_allclose(geom_pos(ex, m.geom) - before[m.geom], m.shift_m, atol=1e-12)
    after = g.truth_at(generated.MOVE_AFTER_TRIAL + 1)
    for t0, t1 in zip(g.truth, after):
        moved = any(m.geom == t0.surface for m in g.task.moves)
        assert (t1.coordinate_m != t0.coordinate_m) == (moved and any(m.shift_m[t0.axis] for m in g.task.moves))


def test_runner_in_two_processes_gives_the_in_process_summaries():
    runs = [Run(generated=ONE_CONTACT, trials=1), Run(generated=ONE_CONTACT, controller="reactive", trials=1, seed=3)]
    here = [run_one(r) for r in runs]
    there = run_many(runs, jobs=2)
    for a, b in zip(here, there):
        assert "error" not in b["runner"], b["runner"].get("traceback")
        assert a["runner"]["label"] == b["runner"]["label"]
        assert 0.0 < b["runner"]["cpu_s"] <= b["runner"]["wall_s"] + 0.01  # one thread: never above its wall
        a, b = dict(a), dict(b)
        a.pop("runner"), b.pop("runner")
        assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert here[1]["controller"] == "reactive" and here[1]["seed"] == 3


def test_runner_reports_a_broken_run_instead_of_raising():
    out = run_one(Run(task="no_such_task", trials=1))
    assert "no built-in task" in out["runner"]["error"] and "trials" not in out


def test_one_job_runs_here_unless_a_pool_is_asked_for():
    broken = [Run(task="no_such_task", trials=1)]
    assert run_many(broken, jobs=1)[0]["runner"]["pid"] == os.getpid()
    (there,) = run_many(broken, jobs=1, pool=True)  # a benchmark's pool of one worker
    assert there["runner"]["pid"] != os.getpid() and "no built-in task" in there["runner"]["error"]


def test_cli_writes_and_runs_a_generated_task(tmp_path, monkeypatch, capsys):
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
    import app

    assert app.main(["--write-generated", "5", "--out", str(tmp_path / "g")]) == 0
    written = load_task(tmp_path / "g" / "generated_5.toml")
    a, b = written.to_dict(), gen_mod.generate(5).task.to_dict()
    a.pop("environment"), b.pop("environment")
    assert a == b and written.moves  # seed 5 has a scheduled move, kept in the file
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "run"
    assert app.main(["--headless", "--generated", str(ONE_CONTACT), "--trials", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["task"] == f"generated_{ONE_CONTACT}" and len(summary["trials"]) == 1
    assert (tmp_path / "runs" / "generated" / f"generated_{ONE_CONTACT}.toml").is_file()
    assert app.main(["--headless", "--generated", "1", "--task", "zigzag"]) == 2
    assert "--generated replaces --task" in capsys.readouterr().err
