"""Parallel runs: one run = (task source, seed, controller, trials, options) -> its summary dict.

A run is the unit of work (never a step or a trial): it builds its own Experiment in a worker
process, runs its trials and returns ``Experiment.summary()`` (what summary.json holds) plus a
``"runner"`` entry (the run, its wall and CPU seconds, or the error that stopped it). Workers are
forked from a fork server that has imported :mod:`cc_viz.batch.worker` (the framework and its compiled
kernels), so they start warm: a spawned worker spent ~1.1 s on that before its first run, which on 2 cores and
8 runs of ~1 s was most of what kept 2 workers from being twice as fast as one. The server is
started once per process (its first pool, or :func:`start_pool`) and serves every later pool.
BLAS/OpenMP threads are set to 1 in it and so in every worker: each run is one Python control
loop, so more threads per process only fight over the cores. (Where the platform has no fork
server, workers are spawned.)

    runs = [Run(generated=s, controller=c, trials=6) for s in range(50) for c in CONTROLLERS]
    summaries = run_many(runs, jobs=2)                      # in the order given
    summaries = run_many(runs, ray_address="local")         # the same through Ray (extra [ray])

A run may also override task-file fields (``overrides``, dotted keys as ``cc_viz.batch.sweep`` parses
them), be one of the paper's experiments (``experiment``), and return its output files
(``files``: summary.json, trials.csv, state.json, figures) as bytes, so that the process that
collects them writes them, which also works on a cluster without a shared file system.

Used by benchmarks/bench_tasks.py, benchmarks/bench_sim.py and sweeps (cc_viz/batch/sweep.py).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import json
import multiprocessing
import os
import pathlib
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

__all__ = ["Run", "run_many", "run_one", "start_pool", "start_ray"]

WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass(frozen=True)
class Run:
    """One run.

    Attributes:
        task: a built-in task name or a task file path (exactly one of task / generated).
        generated: the seed of a generated task (:func:`cc_viz.task.families.generate`).
        family: the generated task's family ("axis" or "changing").
        controller: "framework" | "reactive" | "cautious".
        trials: number of trials (>= 1).
        seed: the sensor-noise seed (None: the task's own).
        options: keyword arguments of :class:`cc_viz.learning.experiment.Experiment` (e.g. velocity_rule),
            or with ``experiment`` of its function in :mod:`cc_viz.batch.paper` (e.g. repeats).
        overrides: task-file fields to change, ``{"controller.confidence": 0.9,
            "contact.*.beta": 0.002}`` (:func:`cc_viz.task.overrides.apply_overrides`).
        experiment: "h1" | "h2" | "h3": run that paper experiment (task/generated unused).
        files: also return the run's output files (``summary["runner"]["files"]``: name -> bytes).
        figures: with ``files``, include the PNG figures (about 1 s per run).
    """

    task: str | None = None
    generated: int | None = None
    family: str = "axis"
    controller: str = "framework"
    trials: int = 6
    seed: int | None = None
    options: dict[str, Any] = field(default_factory=dict)
    overrides: dict[str, Any] = field(default_factory=dict)
    experiment: str | None = None
    files: bool = False
    figures: bool = False

    def label(self) -> str:
        if self.experiment is not None:
            return f"{self.experiment}" + (f"/seed{self.seed}" if self.seed is not None else "")
        src = self.task if self.task is not None else (f"generated_{self.generated}" if self.family == "axis"
                                                       else f"{self.family}_{self.generated}")
        extra = "".join(f"/{k}={v}" for k, v in self.overrides.items())
        return f"{src}/{self.controller}{extra}" + (f"/seed{self.seed}" if self.seed is not None else "")


def run_one(run: Run) -> dict:
    """Run it here, in this process; an exception becomes ``summary["runner"]["error"]``."""
    t0, c0 = time.perf_counter(), time.process_time()
    info: dict[str, Any] = {"run": dataclasses.asdict(run), "label": run.label(), "pid": os.getpid()}
    try:
        if run.experiment is not None:
            summary = _run_experiment(run, info)
        else:
            summary = _run_task(run, info)
    except Exception as exc:  # noqa: BLE001 - one broken run must not stop a sweep
        summary = {}
        info["error"] = f"{type(exc).__name__}: {exc}"
        info["traceback"] = traceback.format_exc()
    info["wall_s"] = time.perf_counter() - t0
    info["cpu_s"] = time.process_time() - c0  # below wall_s: the run waited for a core
    summary["runner"] = info
    return summary


def _run_task(run: Run, info: dict) -> dict:
    if (run.task is None) == (run.generated is None):
        raise ValueError("give exactly one of task and generated")
    from cc_viz.learning.experiment import Experiment  # imported in the worker (spawned processes start bare)
    from cc_viz.task.load import load_task, with_seed  # not cc_viz.batch.paper: it imports matplotlib (~0.3 s)

    if run.generated is not None:
        from cc_viz.task.families import generate

        task = generate(run.generated, run.family).task
    else:
        task = load_task(run.task)
    if run.overrides:
        from cc_viz.task.overrides import apply_overrides

        task = apply_overrides(task, run.overrides)
    ex = Experiment(with_seed(task, run.seed), run.controller, **run.options)
    ex.run(run.trials)
    if not run.files:
        return ex.summary()
    from cc_viz.batch.figures import run_figures
    from cc_viz.learning.rundir import write_run

    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp)
        write_run(ex, out, run.trials)
        if run.figures:
            run_figures(ex.summary(), ex.records, out)
        info["files"] = {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file()}
    return json.loads(info["files"]["summary.json"])  # with its "run" entry (complete, trials done)


def _run_experiment(run: Run, info: dict) -> dict:
    """One of the paper's experiments for one seed: its report's data, text under "report"."""
    from cc_viz.batch import paper

    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp)
        report = paper.EXPERIMENTS[run.experiment](out, seed=run.seed, **run.options)
        if run.files:
            files = {"report.txt": report.text.encode(), "summary.json": json.dumps(report.data, indent=1).encode()}
            if run.figures:
                files.update({p.name: p.read_bytes() for p in report.figures if p.is_file()})
            info["files"] = files
    return {"experiment": run.experiment, "seed": run.seed, "data": report.data, "text": report.text}


def run_many(runs: list[Run], jobs: int | None = None,
             progress: Callable[[int, int, dict], None] | None = None,
             ray_address: str | None = None, pool: bool = False) -> list[dict]:
    """Every run's summary, in the order of ``runs``.

    Args:
        jobs: worker processes (None: every core; 1: in this process, no pool, unless ``pool``).
            With Ray: the CPUs of a local instance it starts (None: every core); a cluster has its own.
        pool: run in worker processes even for one job or one run (a benchmark comparing pools).
        progress: called as progress(done, total, summary) as each run finishes (any order).
        ray_address: run through Ray: "local" starts a local instance, else the address of a
            cluster to join (``ray.init(address=...)``, e.g. "auto" or "10.0.0.1:6379").
    """
    if ray_address is not None:
        return _run_ray(runs, jobs, progress, ray_address)
    jobs = os.cpu_count() or 1 if jobs is None else max(1, int(jobs))
    out: list[dict | None] = [None] * len(runs)
    if not pool and (jobs == 1 or len(runs) <= 1):
        for i, r in enumerate(runs):
            out[i] = run_one(r)
            if progress:
                progress(i + 1, len(runs), out[i])
        return out  # type: ignore[return-value]
    with _worker_env(), cf.ProcessPoolExecutor(max_workers=min(jobs, len(runs)), mp_context=_context()) as pool:
        futures = {pool.submit(run_one, r): i for i, r in enumerate(runs)}
        try:
            for done, fut in enumerate(cf.as_completed(futures), 1):
                i = futures[fut]
                out[i] = fut.result()
                if progress:
                    progress(done, len(runs), out[i])
        except BaseException:  # Ctrl-C / SIGTERM: do not wait for the queued runs
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return out  # type: ignore[return-value]


def start_pool() -> float:
    """Start the local pool's fork server (if not running) and wait until it has loaded the
    framework; the seconds that took (~1.2 s the first time, ~0 after). Pools start it themselves:
    call this to pay that before a timed sweep, as a Ray instance is started before its sweep."""
    t0 = time.perf_counter()
    with _worker_env(), cf.ProcessPoolExecutor(max_workers=1, mp_context=_context()) as pool:
        pool.submit(os.getpid).result()  # the server forks a worker only after its preload
    return time.perf_counter() - t0


def _context() -> multiprocessing.context.BaseContext:
    """The fork server's context, with cc_viz.batch.worker preloaded (set before the server's first
    start; later calls do nothing). Forking from it is safe where forking this process is not:
    the server is a fresh single-threaded process (threads do not survive a fork)."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["cc_viz.batch.worker"])
    return ctx


def _run_ray(runs: list[Run], jobs: int | None, progress, address: str) -> list[dict]:
    """The same through Ray: one Ray task per run (1 CPU each), results as they finish."""
    import ray  # the optional extra [ray]

    started = start_ray(address, jobs)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_one)
        refs = {remote.remote(r): i for i, r in enumerate(runs)}
        out: list[dict | None] = [None] * len(runs)
        pending, done = list(refs), 0
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                i = refs[ref]
                out[i] = ray.get(ref)
                done += 1
                if progress:
                    progress(done, len(runs), out[i])
        return out  # type: ignore[return-value]
    finally:
        if started:
            ray.shutdown()


def start_ray(address: str, jobs: int | None = None) -> bool:
    """Start ("local": a local instance with ``jobs`` CPUs, None: every core) or join (a cluster's
    address) Ray, unless it is running already; True if this call started it.

    A local instance's workers get their environment (one BLAS thread each, this very cc_viz
    first on the path: a checkout run from its root need not be the installed one) by inheriting
    it from the processes ``ray.init`` starts, not from a runtime environment: Ray starts a
    worker for a runtime environment only when its first task arrives (~1 s of a sweep's time),
    while plain workers are started with the instance. A cluster's nodes have their own install;
    they get the thread limits as a runtime environment.

    A local instance's workers are then warmed, one warm-up task each (:mod:`cc_viz.batch.worker`), as
    the local pool's are by its fork server, so that the start-up is paid here and not by the
    first run of each worker. A cluster's workers warm up in their first run."""
    import ray

    if ray.is_initialized():
        return False
    if address == "local":
        here = str(pathlib.Path(__file__).resolve().parents[2])
        path = os.pathsep.join([here, *filter(None, [os.environ.get("PYTHONPATH")])])
        cpus = jobs or os.cpu_count() or 1
        with _worker_env({"PYTHONPATH": path}):
            ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
        # one task per CPU, each ~1 s long: they run at once, so each lands on its own worker
        ray.get([ray.remote(num_cpus=1, max_retries=0)(_warm).remote() for _ in range(cpus)])
    else:
        ray.init(address=address, runtime_env={"env_vars": dict(WORKER_ENV)}, log_to_driver=False)
    return True


def _warm() -> int:
    import cc_viz.batch.worker  # noqa: F401 - importing it is the warm-up

    return os.getpid()


@contextlib.contextmanager
def _worker_env(extra: dict[str, str] | None = None) -> Iterator[None]:
    """Workers (the fork server's, Ray's) inherit os.environ: set the thread limits (and
    ``extra``) before they start, then restore."""
    env = {**WORKER_ENV, **(extra or {})}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
