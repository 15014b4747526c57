"""Parallel runs: one run = (task source, seed, controller, trials, options) -> its summary dict.

A run is the unit of work (never a step or a trial): it builds its own Experiment in a worker
process, runs its trials and returns ``Experiment.summary()`` (what summary.json holds) plus a
``"runner"`` entry (the run, its wall time, or the error that stopped it). Workers are spawned
processes with BLAS/OpenMP threads set to 1: each run is one Python control loop, so more
threads per process only fight over the cores.

    runs = [Run(generated=s, controller=c, trials=6) for s in range(50) for c in CONTROLLERS]
    summaries = run_many(runs, jobs=2)   # in the order given

Used by benchmarks/bench_tasks.py; general enough for sweeps (``options`` go to Experiment).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import multiprocessing
import os
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

__all__ = ["Run", "run_many", "run_one"]

WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass(frozen=True)
class Run:
    """One run.

    Attributes:
        task: a built-in task name or a task file path (exactly one of task / generated).
        generated: the seed of a generated task (:func:`cc_viz.generate.generate`).
        controller: "framework" | "reactive" | "cautious".
        trials: number of trials (>= 1).
        seed: the sensor-noise seed (None: the task's own).
        options: keyword arguments of :class:`cc_viz.experiment.Experiment` (e.g. velocity_rule).
    """

    task: str | None = None
    generated: int | None = None
    controller: str = "framework"
    trials: int = 6
    seed: int | None = None
    options: dict[str, Any] = field(default_factory=dict)

    def label(self) -> str:
        src = self.task if self.task is not None else f"generated_{self.generated}"
        return f"{src}/{self.controller}" + (f"/seed{self.seed}" if self.seed is not None else "")


def run_one(run: Run) -> dict:
    """Run it here, in this process; an exception becomes ``summary["runner"]["error"]``."""
    t0 = time.perf_counter()
    info: dict[str, Any] = {"run": dataclasses.asdict(run), "label": run.label()}
    try:
        if (run.task is None) == (run.generated is None):
            raise ValueError("give exactly one of task and generated")
        from cc_viz.experiment import Experiment  # imported in the worker (spawned processes start bare)
        from cc_viz.paper import with_seed
        from cc_viz.task import load_task

        if run.generated is not None:
            from cc_viz.generate import generate

            task = generate(run.generated).task
        else:
            task = load_task(run.task)
        ex = Experiment(with_seed(task, run.seed), run.controller, **run.options)
        ex.run(run.trials)
        summary = ex.summary()
    except Exception as exc:  # noqa: BLE001 - one broken run must not stop a sweep
        summary = {}
        info["error"] = f"{type(exc).__name__}: {exc}"
        info["traceback"] = traceback.format_exc()
    info["wall_s"] = time.perf_counter() - t0
    summary["runner"] = info
    return summary


def run_many(runs: list[Run], jobs: int | None = None,
             progress: Callable[[int, int, dict], None] | None = None) -> list[dict]:
    """Every run's summary, in the order of ``runs``.

    Args:
        jobs: worker processes (None: every core; 1: in this process, no pool).
        progress: called as progress(done, total, summary) as each run finishes (any order).
    """
    jobs = os.cpu_count() or 1 if jobs is None else max(1, int(jobs))
    out: list[dict | None] = [None] * len(runs)
    if jobs == 1 or len(runs) <= 1:
        for i, r in enumerate(runs):
            out[i] = run_one(r)
            if progress:
                progress(i + 1, len(runs), out[i])
        return out  # type: ignore[return-value]
    with _worker_env(), cf.ProcessPoolExecutor(max_workers=min(jobs, len(runs)),
                                               mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(run_one, r): i for i, r in enumerate(runs)}
        for done, fut in enumerate(cf.as_completed(futures), 1):
            i = futures[fut]
            out[i] = fut.result()
            if progress:
                progress(done, len(runs), out[i])
    return out  # type: ignore[return-value]


@contextlib.contextmanager
def _worker_env() -> Iterator[None]:
    """Spawned workers inherit os.environ: set the thread limits before they start, then restore."""
    old = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update(WORKER_ENV)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
