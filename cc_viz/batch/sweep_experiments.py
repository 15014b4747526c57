"""The paper's experiments over seeds: ``python app.py --experiment h3 --seeds 20``.

One run per seed (``cc_viz.batch.runner``), its files in ``<out>/seed=<s>/`` (summary.json last, so a
re-run skips the seeds already finished; ``run.json`` says what each was run as); then every
scalar result as mean +- 95 % CI over the seeds (``sweep.ci95``) in ``table.txt`` and ``sweep.json``.
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np

from cc_viz.batch.progress import Progress
from cc_viz.batch.sweep import SweepError, ci95, write_run_files
from cc_viz.util.atomic import write_atomic


def _h1_rows(data: dict) -> dict[str, float | None]:
    r: dict[str, float | None] = {}
    t = data["summary"]["trials"]
    first, last = t[0], t[-1]
    r["first-valley transition, trial 1 (1 = yes)"] = float(data["entered_region_in_first_valley"][0])
    r[f"first-valley transition, trial {len(t)} (1 = yes)"] = float(data["entered_region_in_first_valley"][-1])
    for i, tr in enumerate(t):  # the paper's "covariance 0.175 -> 0.07": the std along the table's normal
        r[f"belief std along the normal (z) [m], trial {i + 1}"] = tr["contacts"][0]["belief_std_m"][2]
    r["time in transition [s], trial 1"], r[f"time in transition [s], trial {len(t)}"] = (
        first["transition_time_s"], last["transition_time_s"])
    for label, k, scale in (("tracking error vs P's timeline [cm]", "timeline_error_m", 100),
                            ("tracking error vs retimed plan [cm]", "tracking_error_m", 100),
                            ("completion time [s]", "completion_time_s", 1)):
        r[f"{label}, trial 1"], r[f"{label}, trial {len(t)}"] = first[k] * scale, last[k] * scale
    for label, k, scale in (("paper way: tracking vs P's timeline, reachable [cm]",
                             "tracking_error_original_reachable_m", 100),
                            ("paper way: task time incl. contact segments [s]", "task_time_s", 1)):
        for tag, tr in (("1", first), (str(len(t)), last)):
            v = (tr.get("paper") or {}).get(k)
            r[f"{label}, trial {tag}"] = None if v is None else v * scale
    return r


def _h2_rows(data: dict) -> dict[str, float | None]:
    r: dict[str, float | None] = {}
    r["fit slope [N/(m/s)]"], r["fit intercept [N]"], r["fit R^2"] = (
        data["fit"]["slope"], data["fit"]["intercept"], data["fit"]["r2"])
    r["Table 1 mean |error|, 1 trial per target [N]"] = _nanmean(x["error_n"] for x in data["table1"])
    if data.get("table1_paper"):
        r["Table 1 mean |error|, paper way: 4 trials per target [N]"] = _nanmean(
            x["error_n"] for x in data["table1_paper"])
    f = data["convergence"]["impact_force_n"]
    r["update rule: force error trial 1 [N]"] = None if f[0] is None else abs(f[0] - 10.0)
    r["update rule: force error last trial [N]"] = None if f[-1] is None else abs(f[-1] - 10.0)
    r["update rule: final velocity [m/s]"] = data["convergence"]["velocity_mps"][-1]
    far = data.get("convergence_far")
    if far:  # Eq. 4 alone from ~8.5 N off (the paper's regime)
        f = far["impact_force_n"]
        err = [None if x is None else abs(x - far["target_force_n"]) for x in f]
        r["Eq. 4 from 8.5 N off: force error trial 1 [N]"] = err[0]
        r[f"Eq. 4 from 8.5 N off: force error trial {len(f)} [N]"] = err[-1]
        r["Eq. 4 from 8.5 N off: first trial within 0.5 N"] = next(
            (float(i + 1) for i, e in enumerate(err) if e is not None and e < 0.5), None)
        r[f"Eq. 4 from 8.5 N off: final velocity [m/s]"] = far["velocity_mps"][-1]
    return r


def _h3_rows(data: dict) -> dict[str, float | None]:
    r: dict[str, float | None] = {}
    t = data["framework"]["trials"]
    first, last = t[0], t[-1]
    n = len(t)
    for c1, cl, p1, pl in zip(first["contacts"], last["contacts"], first["paper"]["contacts"],
                              last["paper"]["contacts"]):
        r[f"prediction error {c1['name']} [m], trial 1"] = c1["prediction_error_m"]
        r[f"prediction error {c1['name']} [m], trial {n}"] = cl["prediction_error_m"]
        r[f"paper way (along {pl['axis']}): {c1['name']} [m], trial {n}"] = pl["prediction_error_axis_m"]
        r[f"paper way (along {pl['axis']}): {c1['name']} belief std [m], trial {n}"] = pl.get("belief_std_axis_m")
    r["completion time [s], trial 1"], r[f"completion time [s], trial {n}"] = (
        first["completion_time_s"], last["completion_time_s"])
    r["paper way: task time [s], trial 1"] = first["paper"]["task_time_s"]
    r[f"paper way: task time [s], trial {n}"] = last["paper"]["task_time_s"]
    for c in last["contacts"]:
        r[f"impact force {c['name']} [N], trial {n}"] = c["impact_force_n"]
    peak = lambda tr: max((c["impact_force_n"] or 0.0) for c in tr["contacts"])  # noqa: E731
    r[f"peak impact framework trial {n} [N]"] = peak(last)
    r["peak impact reactive [N]"] = peak(data["baselines"]["reactive"])
    r["completion time cautious [s]"] = data["baselines"]["cautious"]["completion_time_s"]
    r[f"peak jerk framework trial {n} [m/s^3]"] = last["peak_jerk_mps3"]
    r["peak jerk reactive [m/s^3]"] = data["baselines"]["reactive"]["peak_jerk_mps3"]
    r[f"peak acceleration framework trial {n} [m/s^2]"] = last["peak_acceleration_mps2"]
    r["peak acceleration reactive [m/s^2]"] = data["baselines"]["reactive"]["peak_acceleration_mps2"]
    r[f"time in transition framework trial {n} [s]"] = last["transition_time_s"]
    return r


_ROWS = {"h1": _h1_rows, "h2": _h2_rows, "h3": _h3_rows}


def experiment_rows(name: str, data: dict) -> dict[str, float | None]:
    """One seed's scalar results of experiment ``name`` (its report data), in print order."""
    rows = _ROWS.get(name)
    return {} if rows is None else rows(data)


def experiment_table(name: str, per_seed: list[dict]) -> tuple[str, dict]:
    """Every row as mean +- 95 % CI half width over seeds; (text, {row: stats})."""
    rows = list(dict.fromkeys(k for d in per_seed for k in d))
    stats = {k: ci95([d.get(k) for d in per_seed]) for k in rows}
    width = max(len(k) for k in rows) + 2
    lines = [f"{name.upper()} over {len(per_seed)} seed(s): mean +- 95 % CI (t-distribution)"]
    for k in rows:
        s = stats[k]
        if s["mean"] is None:
            val = "n/a"
        else:
            val = f"{s['mean']:.4g} +- {s['half_width']:.2g}" if s["half_width"] is not None else f"{s['mean']:.4g}"
        lines.append(f"  {k:<{width}} {val}  (n={s['n']})")
    return "\n".join(lines) + "\n", stats


def run_experiment_seeds(name: str, seeds: list[int], out: pathlib.Path, jobs: int | None = None,
                         ray_address: str | None = None, options: dict | None = None, log=print) -> str:
    """Experiment ``name`` once per seed (one run each), its table printed and written."""
    from cc_viz.batch.runner import Run, run_many

    out.mkdir(parents=True, exist_ok=True)
    runs = [Run(experiment=name, seed=s, options=dict(options or {}), files=True, figures=True) for s in seeds]
    per_seed: dict[int, dict] = {}
    todo = []
    identity = {r.seed: {"experiment": r.experiment, "seed": r.seed, "options": r.options} for r in runs}
    for r in runs:  # resume: a seed whose run.json is this run and whose summary.json exists is done
        if _done_as(out / f"seed={r.seed}", identity[r.seed]):
            per_seed[r.seed] = json.loads((out / f"seed={r.seed}" / "summary.json").read_text())
        else:
            todo.append(r)
    log(f"cc-viz: experiment {name} over {len(seeds)} seed(s), {len(seeds) - len(todo)} already finished -> {out}",
        file=sys.stderr)

    def save(done, total, result):
        info = result["runner"]
        if "error" in info:
            bar.done(f"seed {info['run']['seed']}: FAILED {info['error']}")
            return
        files = info.pop("files")
        files["run.json"] = json.dumps(identity[result["seed"]]).encode()
        write_run_files(out / f"seed={result['seed']}", files, files["summary.json"].decode())
        per_seed[result["seed"]] = result["data"]
        bar.done(f"seed {result['seed']}: {info['wall_s']:.1f} s")

    if todo:
        with Progress(len(todo), f"experiment {name}, seeds") as bar:
            run_many(todo, jobs=jobs, progress=save, ray_address=ray_address)
    rows = [experiment_rows(name, per_seed[s]) for s in seeds if s in per_seed]
    text, stats = experiment_table(name, rows)
    write_atomic(out / "table.txt", text)
    write_atomic(out / "sweep.json", json.dumps({"experiment": name, "seeds": seeds, "rows": stats}, indent=1))
    return text


def _done_as(run_dir: pathlib.Path, identity: dict) -> bool:
    """True when run_dir holds this very run, finished; SweepError when it holds another
    experiment's (re-running would overwrite results nothing else has)."""
    try:
        had = json.loads((run_dir / "run.json").read_text())
        (run_dir / "summary.json").stat()  # written last: its presence means finished
    except (OSError, ValueError):
        return False
    if had.get("experiment") != identity["experiment"]:
        raise SweepError(f"--out {run_dir.parent}: {run_dir.name} holds a run of experiment "
                         f"{had.get('experiment')!r}, not {identity['experiment']!r}; give another --out")
    return had == identity


def _nanmean(xs) -> float | None:
    a = np.array([np.nan if x is None else x for x in xs], float)
    return float(np.nanmean(a)) if np.isfinite(a).any() else None
