"""Sweeps: a task over many seeds and a grid of task-file parameters (a paper experiment over seeds:
``sweep_experiments``).

    python app.py --headless --task three_contacts --trials 3 --seeds 0-19 \\
        --sweep controller.confidence=0.8,0.9,0.95 --out runs/sweep1
    python app.py --experiment h3 --seeds 20

One run (task, seed, grid point: all its trials) is one unit of work for ``cc_viz.batch.runner`` (local
worker processes, or Ray). Each run's files go to ``<out>/<run name>/`` as it finishes, summary.json
last, so a run whose summary.json says ``run.complete`` with the same trials, controller and grid
point is finished and a re-run of the same command skips it (resume). At the end ``sweep.json``
and ``sweep.csv`` hold mean, std and the 95 % confidence interval (Student t, n - 1 dof) of every
metric per grid point, and ``sweep_<key>.png`` plots the main metrics against each swept key.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import pathlib
import sys
from dataclasses import dataclass

import numpy as np

from cc_viz.batch.progress import Progress
from cc_viz.task.overrides import apply_overrides
from cc_viz.task.schema import ControllerSettings, Noise, Task, TaskError
from cc_viz.util.atomic import write_atomic

SEEDS_HELP = "N (seeds 0..N-1), A-B (A..B inclusive) or a comma list of those, e.g. 0-9,20"
CONTACT_KEYS = ("target_force_n", "approach_velocity_mps", "beta", "measurement_std_m", "process_std_m",
                "max_impact_force_n", "std_m")
CONTROLLER_KEYS = tuple(f for f in ControllerSettings.__dataclass_fields__
                        if not isinstance(getattr(ControllerSettings, f, None), (tuple, str, bool)))
NOISE_KEYS = tuple(Noise.__dataclass_fields__)
PLOT_METRICS = ("last.completion_time_s", "last.paper.task_time_s", "last.tracking_error_m",
                "last.force_error_abs_mean_n", "last.prediction_error_max_m")


class SweepError(ValueError):
    """Bad sweep input: the message names the option and what is allowed."""


# ----------------------------------------------------------------------------- parsing
def parse_seeds(text: str) -> list[int]:
    """``"20"`` -> 0..19, ``"3-5"`` -> 3, 4, 5, ``"0-2,7"`` -> 0, 1, 2, 7 (sorted, no repeats)."""
    text = text.strip()
    try:
        if text.isdigit():
            n = int(text)
            if n < 1:
                raise ValueError
            return list(range(n))
        seeds: set[int] = set()
        for item in text.split(","):
            a, sep, b = item.strip().partition("-")
            lo, hi = int(a), int(b) if sep else int(a)
            if lo < 0 or hi < lo:
                raise ValueError
            seeds.update(range(lo, hi + 1))
    except ValueError:
        raise SweepError(f"--seeds {text!r}: expected {SEEDS_HELP} (seeds >= 0, ranges low-high)") from None
    return sorted(seeds)


def allowed_keys(task: Task) -> list[str]:
    return ([f"controller.{k}" for k in CONTROLLER_KEYS] + [f"noise.{k}" for k in NOISE_KEYS]
            + [f"contact.{n}.{k}" for n in ("*", *task.contact_names) for k in CONTACT_KEYS])


def parse_sweep(spec: str, task: Task) -> tuple[str, list[float]]:
    """``"controller.confidence=0.8,0.9"`` -> ("controller.confidence", [0.8, 0.9])."""
    key, sep, values = spec.partition("=")
    key = key.strip()
    if not sep or not values.strip():
        raise SweepError(f"--sweep {spec!r}: expected KEY=V1,V2,... (e.g. controller.confidence=0.8,0.9)")
    if key not in allowed_keys(task):
        raise SweepError(f"--sweep {spec!r}: unknown key {key!r}; allowed: controller.<{'|'.join(CONTROLLER_KEYS)}>, "
                         f"noise.<{'|'.join(NOISE_KEYS)}>, contact.<{'|'.join(('*', *task.contact_names))}>."
                         f"<{'|'.join(CONTACT_KEYS)}>")
    out = []
    for v in values.split(","):
        try:
            x = float(v)
        except ValueError:
            x = float("nan")
        if not math.isfinite(x):
            raise SweepError(f"--sweep {spec!r}: {v.strip()!r} is not a finite number")
        out.append(x)
    if len(set(out)) != len(out):
        raise SweepError(f"--sweep {spec!r}: a value is repeated")
    return key, out


# ----------------------------------------------------------------------------- the grid and its runs
@dataclass(frozen=True)
class Plan:
    """What a sweep runs: the task (source), grid points, seeds, trials."""

    task: Task
    source: str
    controller: str
    trials: int
    seeds: list[int]
    keys: list[str]
    points: list[dict[str, float]]

    def runs(self):
        from cc_viz.batch.runner import Run

        for point in self.points:
            for seed in self.seeds:
                yield run_name(point, seed), point, Run(task=self.source, controller=self.controller,
                                                        trials=self.trials, seed=seed, overrides=point, files=True)


def make_plan(source: str, task: Task, controller: str, trials: int, seeds: list[int],
              sweeps: list[str]) -> Plan:
    """Parse and validate every --sweep (each grid point's task too) before anything runs."""
    parsed = [parse_sweep(s, task) for s in sweeps]
    keys = [k for k, _ in parsed]
    if len(set(keys)) != len(keys):
        raise SweepError(f"--sweep: key {next(k for k in keys if keys.count(k) > 1)!r} given twice")
    points = [dict(zip(keys, combo)) for combo in itertools.product(*(v for _, v in parsed))] or [{}]
    for p in points:
        try:
            apply_overrides(task, p)
        except TaskError as exc:
            bad = "; ".join(m for _, m in exc.problems)
            raise SweepError(f"--sweep {', '.join(f'{k}={v:g}' for k, v in p.items())}: {bad}") from None
    return Plan(task, source, controller, trials, seeds, keys, points)


def run_name(point: dict[str, float], seed: int) -> str:
    """The run's directory: ``controller.confidence=0.9,seed=3`` (``*`` written ``all``)."""
    return ",".join([f"{k.replace('*', 'all')}={v:g}" for k, v in point.items()] + [f"seed={seed}"])


def finished(run_dir: pathlib.Path, identity: dict) -> bool:
    """A complete summary.json of this very run (same task, controller, trials, point, seed)."""
    try:
        s = json.loads((run_dir / "summary.json").read_text())
        return bool(s["run"]["complete"]) and s.get("sweep") == identity
    except (OSError, ValueError, KeyError, TypeError):
        return False


def run_sweep(plan: Plan, out: pathlib.Path, jobs: int | None = None, ray_address: str | None = None,
              log=print, formats: tuple[str, ...] = ("png",)) -> dict:
    """Run what is not finished yet, write each run as it ends, then sweep.json/.csv and plots (in ``formats``)."""
    from cc_viz.batch.runner import run_many

    out.mkdir(parents=True, exist_ok=True)
    todo, identities = [], {}
    for name, point, run in plan.runs():
        identities[name] = {"task": plan.task.name, "controller": plan.controller, "trials": plan.trials,
                            "seed": run.seed, "point": point}
        if not finished(out / name, identities[name]):
            todo.append((name, run))
    log(f"cc-viz: sweep of {plan.task.name!r}: {len(plan.points)} grid point(s) x {len(plan.seeds)} seed(s) = "
        f"{len(identities)} runs, {len(identities) - len(todo)} already finished -> {out}", file=sys.stderr)

    def save(done, total, summary):
        info = summary.get("runner", {})
        name = run_name(info["run"]["overrides"], info["run"]["seed"])
        files = info.pop("files", None)
        if files is None:  # the run failed: keep its error where the run would be
            (out / name).mkdir(exist_ok=True)
            write_atomic(out / name / "error.txt", info.get("traceback", info.get("error", "?")))
            bar.done(f"{name}: FAILED {info.get('error')}")
            return
        summary["sweep"] = identities[name]
        write_run_files(out / name, files, json.dumps(summary, indent=1))
        bar.done(f"{name}: {info['wall_s']:.1f} s")

    if todo:
        with Progress(len(todo), "runs") as bar:  # shown at once: the workers take a while to start
            run_many([r for _, r in todo], jobs=jobs, progress=save, ray_address=ray_address)
    result = aggregate(plan, out)
    write_atomic(out / "sweep.json", json.dumps(result, indent=1))
    write_atomic(out / "sweep.csv", sweep_csv(result))
    from cc_viz.batch.sweep_plot import plot

    for key in plan.keys:
        plot(result, key, out / f"sweep_{key.replace('*', 'all')}.png", PLOT_METRICS, formats)
    return result


def write_run_files(run_dir: pathlib.Path, files: dict[str, bytes], summary: str) -> None:
    """A finished run's files (a runner result's ``files``) into run_dir, its summary.json last:
    summary.json marks the run finished, so a run cut short is run again."""
    run_dir.mkdir(exist_ok=True)
    for fname, data in files.items():
        if fname != "summary.json":
            write_atomic(run_dir / fname, data)
    write_atomic(run_dir / "summary.json", summary)


# ----------------------------------------------------------------------------- statistics
def ci95(values) -> dict:
    """n, mean, std (ddof 1) and the 95 % CI of the mean, mean +- t_{0.975, n-1} std / sqrt(n).

    Non-finite values are dropped; with n = 1 the std and CI are None."""
    from scipy import stats

    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    n = len(x)
    if n == 0:
        return {"n": 0, "mean": None, "std": None, "ci95": None, "half_width": None}
    mean = float(x.mean())
    if n == 1:
        return {"n": 1, "mean": mean, "std": None, "ci95": None, "half_width": None}
    std = float(x.std(ddof=1))
    h = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n))
    return {"n": n, "mean": mean, "std": std, "ci95": [mean - h, mean + h], "half_width": h}


TRIAL_KEYS = ("completion_time_s", "transition_time_s", "tracking_error_m", "timeline_error_m",
              "peak_jerk_mps3", "peak_force_n")
PAPER_KEYS = ("task_time_s", "tracking_error_retimed_reachable_m", "tracking_error_original_reachable_m",
              "tracking_error_original_unreachable_m")


def run_metrics(summary: dict) -> dict[str, float]:
    """A run's scalar metrics: its first and last trial's, per contact, and the share of ok trials."""
    trials = summary.get("trials") or []
    if not trials:
        return {}
    m: dict[str, float] = {"ok_fraction": float(np.mean([t["status"] == "ok" for t in trials]))}
    for label, t in (("first", trials[0]), ("last", trials[-1])):
        for k in TRIAL_KEYS:
            m[f"{label}.{k}"] = t[k]
        for k in PAPER_KEYS:
            m[f"{label}.paper.{k}"] = (t.get("paper") or {}).get(k)
        forces = [abs(c["force_error_n"]) for c in t["contacts"] if c["force_error_n"] is not None]
        errs = [c["prediction_error_m"] for c in t["contacts"] if c["prediction_error_m"] is not None]
        m[f"{label}.force_error_abs_mean_n"] = float(np.mean(forces)) if forces else None
        m[f"{label}.prediction_error_max_m"] = float(np.max(errs)) if errs else None
        for c in t["contacts"]:
            m[f"{label}.contact.{c['name']}.impact_force_n"] = c["impact_force_n"]
            m[f"{label}.contact.{c['name']}.prediction_error_m"] = c["prediction_error_m"]
    return {k: (None if v is None else float(v)) for k, v in m.items()}


def aggregate(plan: Plan, out: pathlib.Path) -> dict:
    """sweep.json's content: per grid point, every metric's statistics over its seeds."""
    points = []
    for point in plan.points:
        per_run, failed = [], []
        for seed in plan.seeds:
            name = run_name(point, seed)
            try:
                per_run.append(run_metrics(json.loads((out / name / "summary.json").read_text())))
            except (OSError, ValueError):
                failed.append(name)
        keys = list(dict.fromkeys(k for r in per_run for k in r))
        points.append({"point": point, "runs": len(per_run), "failed": failed,
                       "metrics": {k: ci95([r.get(k) for r in per_run]) for k in keys}})
    return {"task": plan.task.name, "controller": plan.controller, "trials": plan.trials, "seeds": plan.seeds,
            "parameters": plan.keys, "confidence_level": 0.95, "points": points}


def sweep_csv(result: dict) -> str:
    """One row per grid point and metric."""
    f = io.StringIO()
    w = csv.writer(f)
    w.writerow([*result["parameters"], "metric", "n", "mean", "std", "ci95_low", "ci95_high"])
    for p in result["points"]:
        for metric, s in p["metrics"].items():
            lo, hi = s["ci95"] or ("", "")
            w.writerow([*(p["point"][k] for k in result["parameters"]), metric, s["n"],
                        "" if s["mean"] is None else s["mean"], "" if s["std"] is None else s["std"], lo, hi])
    return f.getvalue()


def summary_text(result: dict) -> str:
    """The main metrics per grid point, mean +- 95 % CI half width, aligned (``sweep_plot.table``)."""
    from cc_viz.batch.sweep_plot import table

    return table(result, PLOT_METRICS)
