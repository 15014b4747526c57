"""Sweeps end to end: local workers and Ray give the in-process summaries, resume, experiment tables."""

import functools
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

import app
from cc_viz.batch import paper, sweep
from cc_viz.batch.runner import run_one
from cc_viz.task.load import load_task

ROOT = pathlib.Path(__file__).resolve().parents[2]
GRID = ["controller.confidence=0.9,0.95", "contact.*.beta=0.002,0.003"]


def _plan(seeds=(0,)):
    return sweep.make_plan("approach", load_task("approach"), "framework", 1, list(seeds), GRID)


def _strip(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("runner", "sweep")}


@pytest.fixture(scope="module")
def in_process():
    """The 2x2 grid's summaries run here, one after the other."""
    return {name: _strip(run_one(r)) for name, _, r in _plan().runs()}


def _check_same(out: pathlib.Path, expected: dict):
    for name, s in expected.items():
        got = json.loads((out / name / "summary.json").read_text())
        assert _strip(got) == s, name
        assert (out / name / "trials.csv").is_file() and (out / name / "state.json").is_file()
    result = json.loads((out / "sweep.json").read_text())
    assert len(result["points"]) == 4 and all(p["runs"] == 1 for p in result["points"])
    assert (out / "sweep.csv").is_file()
    assert (out / "sweep_controller.confidence.png").is_file() and (out / "sweep_contact.all.beta.png").is_file()


def test_2x2_sweep_in_local_workers_is_the_in_process_result(tmp_path, in_process):
    sweep.run_sweep(_plan(), tmp_path, jobs=2)
    _check_same(tmp_path, in_process)


def test_2x2_sweep_through_local_ray_is_the_in_process_result(tmp_path, in_process):
    import ray  # the test command installs the ray extra: a missing Ray fails here, never skips

    # The runner starts the local instance itself (its workers' environment: one BLAS thread,
    # this checkout first on the path), as `--ray local` does, and shuts it down again.
    sweep.run_sweep(_plan(), tmp_path, jobs=2, ray_address="local")
    assert not ray.is_initialized()
    _check_same(tmp_path, in_process)


def _worker_state():
    """What a worker has before its first run: the thread limits, the framework, loaded kernels."""
    import sys

    from cc_viz.batch import runner
    from cc_viz.control import kernels

    loaded = [k for k in ("run_steps",) if getattr(kernels, k).signatures]  # the step (its callees inside)
    return ({k: os.environ.get(k) for k in runner.WORKER_ENV}, "pinocchio" in sys.modules, loaded, os.getpid())


def test_local_workers_start_warm_with_one_blas_thread(monkeypatch):
    """Forked from the fork server that imported cc_viz.batch.worker: a worker's first run pays no
    imports and no kernel loading (a spawned worker paid ~1.1 s)."""
    import concurrent.futures as cf

    from cc_viz.batch import runner

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    runner.start_pool()
    with runner._worker_env(), cf.ProcessPoolExecutor(max_workers=2, mp_context=runner._context()) as pool:
        states = [f.result() for f in [pool.submit(_worker_state) for _ in range(2)]]
    for env, framework, loaded, pid in states:
        assert env == runner.WORKER_ENV and framework and pid != os.getpid()
        assert loaded == ["run_steps"]
    assert "OPENBLAS_NUM_THREADS" not in os.environ  # this process's own environment is restored


def test_a_failed_warm_up_does_not_stop_the_workers_or_hide_the_error():
    """The fork server would die of any exception its preload raises but an ImportError, and every
    pool with it: cc_viz.batch.worker's warm-up failing leaves the import working, and the run reports it."""
    code = ("import cc_viz.task.load as t\n"
            "def broken(*a, **k): raise RuntimeError('no task today')\n"
            "t.load_task = broken\n"
            "import cc_viz.batch.worker\n"
            "from cc_viz.batch.runner import Run, run_one\n"
            "print(run_one(Run(task='approach', trials=1))['runner']['error'])")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "RuntimeError: no task today"


def test_local_ray_workers_run_this_checkout_with_one_blas_thread(monkeypatch):
    import ray

    from cc_viz.batch import runner

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    assert runner.start_ray("local", jobs=1)
    try:
        def worker_env():
            import os

            import sys

            import cc_viz
            return cc_viz.__file__, {k: os.environ.get(k) for k in runner.WORKER_ENV}, "cc_viz.batch.worker" in sys.modules
        path, env, warm = ray.get(ray.remote(worker_env).remote())
    finally:
        ray.shutdown()
    assert pathlib.Path(path).resolve() == (ROOT / "cc_viz" / "__init__.py").resolve()
    assert env == runner.WORKER_ENV
    assert warm  # start_ray warmed the instance's one worker, and the task ran in it
    assert "OPENBLAS_NUM_THREADS" not in os.environ  # the driver's own environment is restored


def test_an_interrupted_sweep_resumes_without_redoing_finished_runs(tmp_path):
    cmd = [sys.executable, "app.py", "--headless", "--task", "approach", "--trials", "1", "--seeds", "0-2",
           "--jobs", "1", "--out", str(tmp_path)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list(tmp_path.glob("*/summary.json")) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # as hard as a crash: no handler runs
        proc.wait()
    before = {p.parent.name: p.stat().st_mtime_ns for p in tmp_path.glob("*/summary.json")}
    assert 1 <= len(before) < 3 and not (tmp_path / "sweep.json").exists()
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"3 runs, {len(before)} already finished" in again.stderr
    after = {p.parent.name: p.stat().st_mtime_ns for p in tmp_path.glob("*/summary.json")}
    assert set(after) == {"seed=0", "seed=1", "seed=2"}
    assert all(after[k] == v for k, v in before.items())  # finished runs were not redone
    assert json.loads((tmp_path / "sweep.json").read_text())["points"][0]["runs"] == 3


def test_experiment_h2_over_2_seeds_prints_mean_and_ci_rows(tmp_path, capsys, monkeypatch):
    # The CLI's --experiment h2 --seeds 2 on a reduced H2 (in this process: --jobs 1)
    small = functools.partial(paper.h2, sweep_mps=(0.03, 0.09), repeats=1, targets_n=(10,),
                              convergence_trials=2, table1_repeats=2)
    monkeypatch.setitem(paper.EXPERIMENTS, "h2", small)
    assert app.main(["--experiment", "h2", "--seeds", "2", "--jobs", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "H2 over 2 seed(s): mean +- 95 % CI" in out
    rows = [line for line in out.splitlines() if "(n=2)" in line]
    assert len(rows) >= 7 and all(" +- " in r for r in rows)
    assert any("Table 1 mean |error|, paper way" in r for r in rows)
    assert (tmp_path / "seed=0" / "report.txt").is_file() and (tmp_path / "table.txt").read_text().strip() in out
    before = {p.parent.name: p.stat().st_mtime_ns for p in tmp_path.glob("*/summary.json")}
    assert app.main(["--experiment", "h2", "--seeds", "3", "--jobs", "1", "--out", str(tmp_path)]) == 0
    assert "2 already finished" in capsys.readouterr().err  # resumed: seeds 0 and 1 kept, 2 run
    after = {p.parent.name: p.stat().st_mtime_ns for p in tmp_path.glob("*/summary.json")}
    assert set(after) == {"seed=0", "seed=1", "seed=2"} and all(after[k] == v for k, v in before.items())


def test_an_experiment_does_not_resume_from_another_experiments_runs(tmp_path, capsys):
    seed0 = tmp_path / "seed=0"
    seed0.mkdir()
    (seed0 / "run.json").write_text(json.dumps({"experiment": "h1", "seed": 0, "options": {}}))
    (seed0 / "summary.json").write_text(json.dumps({"not": "h2 data"}))
    assert app.main(["--experiment", "h2", "--seeds", "1", "--jobs", "1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"--out {tmp_path}: seed=0 holds a run of experiment 'h1', not 'h2'; give another --out" in err
    assert json.loads((seed0 / "summary.json").read_text()) == {"not": "h2 data"}  # nothing overwritten
