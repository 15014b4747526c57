"""Headless runs: ``python app.py --headless`` (trials of a task) and ``--experiment h1|h2|h3``.

A run writes into its output directory, after every trial and atomically (temporary file, then
rename), ``summary.json`` and ``trials.csv``; at the end the figures (PNG) and, for experiments,
``report.txt``. Bad input (task file, arguments) is one message per problem on stderr and exit
status 2, and nothing is written.
"""

from __future__ import annotations

import json
import os
import pathlib
import sys

from cc_viz import paper
from cc_viz.cli import Args
from cc_viz.experiment import Experiment
from cc_viz.figures import run_figures
from cc_viz.scene import SceneError
from cc_viz.task import TaskError, load_task

BAR_WIDTH = 30


def main(args: Args) -> int:
    """Run what the arguments say; returns the process exit status."""
    if args.trials < 1:
        return _fail("--trials must be at least 1, got %d" % args.trials)
    if args.seed is not None and args.seed < 0:
        return _fail("--seed must be >= 0, got %d" % args.seed)
    if args.experiment:
        out = args.out or pathlib.Path("runs") / args.experiment
        return run_experiment(args.experiment, out, args.seed)
    try:
        task = paper.with_seed(load_task(args.task), args.seed)
        ex = Experiment(task, args.controller)
    except (TaskError, SceneError, ValueError) as exc:
        return _fail(str(exc))
    out = args.out or pathlib.Path("runs") / f"{task.name}-{args.controller}"
    return run_trials(ex, args.trials, out)


def run_trials(ex: Experiment, n: int, out: pathlib.Path) -> int:
    """n trials with learning; outputs rewritten after each trial. Returns 0."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _fail(f"--out {out}: cannot create the directory ({exc.strerror})")
    print(f"cc-viz: {n} trial(s) of {ex.task.name!r} ({ex.task.source}) with the {ex.controller} controller, "
          f"seed {ex.task.seed} -> {out}", file=sys.stderr)
    for i in range(n):
        rec = ex.run_trial()
        write_run(ex, out, complete=i + 1 == n, requested=n)
        _progress(i + 1, n, f"trial {i + 1}: {rec.status}, {rec.completion_time_s:.2f} s")
    print(trial_table(ex.summary()))
    for path in run_figures(ex.summary(), ex.records, out):
        print(f"wrote {path}")
    print(f"wrote {out / 'summary.json'} and {out / 'trials.csv'}")
    return 0


def run_experiment(name: str, out: pathlib.Path, seed: int | None) -> int:
    """One of the paper's experiments; prints its report and writes report.txt/summary.json."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _fail(f"--out {out}: cannot create the directory ({exc.strerror})")
    print(f"cc-viz: experiment {name} -> {out}", file=sys.stderr)
    report = paper.EXPERIMENTS[name](out, seed=seed, progress=lambda i, n, rec: _progress(
        i, n, f"trial {i}: {rec.status}, {rec.completion_time_s:.2f} s"))
    print(report.text)
    write_atomic(out / "report.txt", report.text)
    write_atomic(out / "summary.json", json.dumps(report.data, indent=1))
    for path in report.figures:
        print(f"wrote {path}")
    return 0


def write_run(ex: Experiment, out: pathlib.Path, complete: bool, requested: int) -> None:
    """summary.json (with run status) and trials.csv, each replaced atomically."""
    summary = ex.summary()
    summary["run"] = {"complete": complete, "trials_requested": requested, "trials_done": len(ex.records)}
    write_atomic(out / "summary.json", json.dumps(summary, indent=1))
    write_atomic(out / "trials.csv", ex.trials_csv())


def write_atomic(path: pathlib.Path, text: str) -> None:
    """Write via a temporary file and rename, so a reader never sees half a file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def trial_table(summary: dict) -> str:
    """One row per trial: status, times, tracking error, jerk, and per contact force/velocity/error."""
    trials = summary["trials"]
    names = [c["name"] for c in trials[0]["contacts"]] if trials else []
    head = f"{'trial':>5} {'time s':>7} {'trans s':>7} {'track cm':>8} {'jerk':>6}"
    for n in names:
        head += f" | {n[:10]:>10}: {'F N':>5} {'v m/s':>6} {'err cm':>6}"
    rows = [head, "-" * len(head)]
    for t in trials:
        row = (f"{t['index']:>5} {t['completion_time_s']:>7.2f} {t['transition_time_s']:>7.2f} "
               f"{t['timeline_error_m'] * 100:>8.2f} {t['peak_jerk_mps3']:>6.0f}")
        for c in t["contacts"]:
            f = "-" if c["impact_force_n"] is None else f"{c['impact_force_n']:.1f}"
            e = "-" if c["prediction_error_m"] is None else f"{c['prediction_error_m'] * 100:.2f}"
            row += f" | {'detected' if c['detected'] else 'missed':>10}: {f:>5} {c['approach_velocity_mps']:>6.3f} {e:>6}"
        if t["status"] != "ok":
            row += f"  [{t['status']}]"
        rows.append(row)
    return "\n".join(rows)


def _progress(i: int, n: int, text: str) -> None:
    filled = round(BAR_WIDTH * i / n)
    line = f"[{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {i}/{n} {text}"
    if sys.stderr.isatty():
        print("\r" + line.ljust(100), end="" if i < n else "\n", file=sys.stderr, flush=True)
    else:
        print(line, file=sys.stderr, flush=True)


def _fail(message: str) -> int:
    print(f"cc-viz: error: {message}", file=sys.stderr)
    return 2
