"""Generated-task benchmark: the framework and both baselines on generated tasks 0..N-1, judged
against the generator's geometric truth (issue 14).

    python benchmarks/bench_tasks.py [--family axis|changing] [--tasks 50] [--first 0] [--trials 6]
                                     [--jobs all cores] [--json FILE]

Every (task, controller) is one run in a worker process (cc_viz/batch/runner.py). A run is judged only
from its summary dict (what summary.json holds) and ``generate(seed)``'s truth, so any saved run
can be judged the same way (:func:`evaluate`). A task succeeds for a controller when

1. every trial's status is "ok";
2. in every trial every contact is detected, on the surface it expects, with the measured
   (noisy-encoder) tip position along the contact's true normal within 1 cm of the truth for
   that trial (after a scheduled move: the moved truth; ``ContactTruth.error_m``);
3. the final belief mean (``learned.filters``) along that normal is within 1 cm of the last trial's truth;
4. the last trial's impact force of every contact is within 2 N of its target;
5. completion time drops >= 25 % from trial 1 to the last trial. With a move the world of the
   last trials is not trial 1's (a surface moved away makes every later trial travel farther), so
   the drop is counted over the trials before the move (1 -> MOVE_AFTER_TRIAL), and after the move
   the last trial is no more than 5 % slower than the first trial after it (re-converged: the first
   trial's slow start with wide beliefs does not come back after a move, so a 25 % drop counted
   from the move could not be asked of a framework that follows the move at once). A move towards
   the tool makes that first trial fast instead (met early, at P's speed, without slowing down):
   then the last trial has also re-converged when its time over reactive's is at most 5 % above
   what it was in the last trial before the move (needs reactive; see ``mark_attainable``).

A 25 % drop is not always possible: reactive runs the same plan at nominal speed and never slows,
so its time is what a trial costs with nothing to slow down for. When the framework's trial 1 is
less than 4/3 of reactive's time (e.g. a guess beyond the surface: trial 1 meets it right after
entering the region), no learner following the plan can drop 25 %. The table and JSON say which
tasks those are (``time_drop_attainable``; needs reactive in --controllers) and the success rate
over the others, beside the plain success rate.

Baselines learn nothing, so they mostly fail 3 and 5; they are reported for their forces and faults.
Per trial, a *failure* is a non-ok status, a missed contact, a contact on the wrong surface, a
measured position > 1 cm off, or an impact above 3x the target; a *repeated failure* is the same
failure (same status, or same kind on the same contact) in two consecutive trials.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import pathlib
import re
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))  # this checkout's cc_viz

import numpy as np  # noqa: E402

from cc_viz.batch.progress import Progress  # noqa: E402
from cc_viz.batch.runner import Run, run_many  # noqa: E402
from cc_viz.task.families import FAMILIES, generate  # noqa: E402
from cc_viz.task.generated import MOVE_AFTER_TRIAL, Generated  # noqa: E402
from cc_viz.trial.hold import SHORT as HOLD_SHORT  # noqa: E402

CONTROLLERS = ("framework", "reactive", "cautious")
POSITION_TOL_M = 0.01
FORCE_TOL_N = 2.0
TIME_DROP = 0.25
EXCESSIVE_IMPACT = 3.0  # x target


def _status_kind(status: str) -> str:
    """A status without its numbers: 'aborted: torques saturated for # ms'."""
    return re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", status)[:80]


def _role(name: str) -> str:
    return "support" if name in ("table", "platform") else name


def evaluate(summary: dict, gen: Generated) -> dict:
    """Judge one run (its summary dict) against the generated task's truth; per-task details."""
    if "error" in summary.get("runner", {}) or not summary.get("trials"):
        why = summary.get("runner", {}).get("error", "no trials")
        return {"seed": gen.seed, "success": False, "causes": [f"run error: {why}"[:120]], "trials": [],
                "trial_failures": [], "repeated_failures": 0, "aborted_trials": 0}
    trials = summary["trials"]
    n = len(trials)
    causes: set[str] = set()
    per_trial, trial_failures = [], []
    for t in trials:
        k = t["index"]
        truth = {c.name: c for c in gen.truth_at(k)}
        fails = set()
        if t["status"] != "ok":
            fails.add(("status", _status_kind(t["status"])))
            causes.add(f"trial {_status_kind(t['status'])}")
        contacts = []
        for c in t["contacts"]:
            tr = truth[c["name"]]
            err = None if c["measured_position_m"] is None else tr.error_m(c["measured_position_m"])
            ratio = None if c["impact_force_n"] is None else c["impact_force_n"] / c["target_force_n"]
            role = _role(c["name"])
            if not c["detected"]:
                fails.add(("missed", c["name"]))
                causes.add(f"missed ({role})")
            elif c["surface"] != tr.surface:
                fails.add(("wrong surface", c["name"]))
                causes.add(f"wrong surface ({role})")
            elif abs(err) > POSITION_TOL_M:
                fails.add(("position off", c["name"]))
                causes.add(f"position > 1 cm off ({role})")
            if ratio is not None and ratio > EXCESSIVE_IMPACT:
                fails.add(("impact > 3x target", c["name"]))
            contacts.append({"name": c["name"], "detected": c["detected"], "surface": c["surface"],
                             "position_error_m": err, "impact_force_n": c["impact_force_n"],
                             "target_force_n": c["target_force_n"], "impact_over_target": ratio})
        per_trial.append({"index": k, "status": t["status"], "completion_time_s": t["completion_time_s"],
                          "contacts": contacts})
        trial_failures.append(sorted(" ".join(f) for f in fails))
    last = trials[-1]
    truth_last = {c.name: c for c in gen.truth_at(n)}
    belief_err = {}
    for name, f in summary["learned"]["filters"].items():
        tr = truth_last[name]
        belief_err[name] = tr.error_m(f["mean"])
        if abs(belief_err[name]) > POSITION_TOL_M:
            causes.add(f"final belief > 1 cm off ({_role(name)})")
    force_err = {}
    for c in last["contacts"]:
        force_err[c["name"]] = c["force_error_n"]
        if c["force_error_n"] is None or abs(c["force_error_n"]) > FORCE_TOL_N:
            causes.add(f"last impact force > 2 N off ({_role(c['name'])})")
    # Time (point 5 of the module docstring): >= 25 % faster from trial 1 to the last trial in trial
    # 1's world (with a move: the last before it); after a move, the last trial no slower than the
    # first after it by more than 5 % (mark_attainable may clear that against reactive).
    first = MOVE_AFTER_TRIAL + 1 if gen.moved and n > MOVE_AFTER_TRIAL else 1
    drop_to = MOVE_AFTER_TRIAL if first > 1 else n  # the last trial in trial 1's world
    drop = None
    if drop_to > 1:
        drop = 1.0 - trials[drop_to - 1]["completion_time_s"] / trials[0]["completion_time_s"]
        if drop < TIME_DROP:
            causes.add("completion time drop < 25 %")
    if first > 1 and n > first and last["completion_time_s"] > 1.05 * trials[first - 1]["completion_time_s"]:
        causes.add("slower after the move")
    repeated = sum(len(set(a) & set(b)) for a, b in zip(trial_failures, trial_failures[1:]))
    return {"seed": gen.seed, "contacts": [c.name for c in gen.truth], "moved": gen.moved, "success": not causes,
            "causes": sorted(causes), "time_drop": drop, "time_drop_to_trial": drop_to, "reconverge_from_trial": first,
            "final_belief_error_m": belief_err, "force_error_last_n": force_err,
            "aborted_trials": sum(t["status"].startswith(("aborted", "error")) for t in trials),
            "hold_short_trials": sum(HOLD_SHORT in t["status"] for t in trials),
            "repeated_failures": repeated, "trial_failures": trial_failures, "trials": per_trial}


def mark_attainable(tasks: list[dict], reactive: list[dict]) -> None:
    """Judge time against reactive's, which never slows down: its time in a trial is that trial's
    floor (in place, per task).

    - ``time_drop_attainable``: could any controller that follows the plan drop 25 %?
    - After a move towards the tool, the first trial meets the surface early at P's speed, without
      slowing: fast, and no reference for "re-converged". So a task whose last trial is more than
      5 % slower than that one has still re-converged if its last trial costs over the floor no
      more than the last trial before the move did (+5 %); its "slower after the move" is dropped.
    """
    floor = {t["seed"]: t for t in reactive}
    for t in tasks:
        r = floor.get(t["seed"])
        if not t["trials"] or not r or len(r["trials"]) < len(t["trials"]):
            continue
        rt = [x["completion_time_s"] for x in r["trials"]]
        times = [x["completion_time_s"] for x in t["trials"]]
        t["time_drop_floor"] = 1.0 - rt[t["time_drop_to_trial"] - 1] / times[0]
        t["time_drop_attainable"] = t["time_drop_floor"] >= TIME_DROP
        if "slower after the move" in t["causes"]:
            before, after = times[MOVE_AFTER_TRIAL - 1] / rt[MOVE_AFTER_TRIAL - 1], times[-1] / rt[len(times) - 1]
            t["overhead_before_after_move"] = (before, after)
            if after <= 1.05 * before:
                t["causes"].remove("slower after the move")
                t["success"] = not t["causes"]


def aggregate(tasks: list[dict]) -> dict:
    """Per-controller numbers (the JSON's documented keys) from the per-task evaluations."""
    f_last = [abs(v) for t in tasks for v in t.get("force_error_last_n", {}).values() if v is not None]
    ratios = [c["impact_over_target"] for t in tasks for tr in t["trials"][1:] for c in tr["contacts"]
              if c["impact_over_target"] is not None]
    # The first trial after a move meets a surface nobody announced (possibly early, at full
    # speed): reported apart, since no learning can foresee it.
    unforeseen = [c["impact_over_target"] for t in tasks for tr in t["trials"][1:] for c in tr["contacts"]
                  if c["impact_over_target"] is not None
                  and not (t.get("moved") and tr["index"] == MOVE_AFTER_TRIAL + 1)]
    causes = collections.Counter(c for t in tasks if not t["success"] for c in t["causes"])

    def q(p):
        return float(np.percentile(f_last, p)) if f_last else None

    marked = any("time_drop_attainable" in t for t in tasks)  # only when reactive ran too
    judged = [t for t in tasks if t.get("time_drop_attainable") is not False]
    return {"tasks": len(tasks), "success_rate": sum(t["success"] for t in tasks) / max(1, len(tasks)),
            "time_drop_unattainable": sorted(t["seed"] for t in tasks if t.get("time_drop_attainable") is False)
            if marked else None,
            "success_rate_where_attainable": sum(t["success"] for t in judged) / max(1, len(judged)) if marked else None,
            "force_error_last_n": {"median": q(50), "p90": q(90), "max": max(f_last) if f_last else None,
                                   "missing": sum(v is None for t in tasks for v in t.get("force_error_last_n", {}).values())},
            "max_impact_over_target_after_trial_1": max(ratios) if ratios else None,
            "max_impact_over_target_after_trial_1_except_first_after_move": max(unforeseen) if unforeseen else None,
            "aborted_trials": sum(t["aborted_trials"] for t in tasks),
            "hold_short_trials": sum(t.get("hold_short_trials", 0) for t in tasks),
            "repeated_failures": sum(t["repeated_failures"] for t in tasks),
            "failures_by_cause": dict(causes.most_common())}


def table(result: dict) -> str:
    head = (f"{'controller':<10} {'tasks':>5} {'success':>7}  {'|F-Fd| last: med  p90  max N':>28}  "
            f"{'max F/Fd t>1':>12} {'aborted':>7} {'repeated':>8} {'hold short':>10}")
    rows = [head, "-" * len(head)]
    for name, r in result["controllers"].items():
        f = r["force_error_last_n"]
        fs = "-" if f["median"] is None else f"{f['median']:.2f} {f['p90']:.2f} {f['max']:.2f}"
        mr = r["max_impact_over_target_after_trial_1"]
        rows.append(f"{name:<10} {r['tasks']:>5} {r['success_rate'] * 100:>6.0f}%  {fs:>28}  "
                    f"{'-' if mr is None else f'{mr:.2f}':>12} {r['aborted_trials']:>7} {r['repeated_failures']:>8} "
                    f"{r['hold_short_trials']:>10}")
    rows.append("")
    for name, r in result["controllers"].items():
        rows.append(f"{name} failures by cause (tasks): " + (", ".join(f"{c} {k}" for c, k in r["failures_by_cause"].items()) or "none"))
        bad = [t["seed"] for t in r["per_task"] if not t["success"]]
        rows.append(f"  failed seeds: {bad}")
        if name == "framework" and r["success_rate_where_attainable"] is not None:  # the one that learns
            n = r["tasks"] - len(r["time_drop_unattainable"])
            rows.append(f"  a 25 % drop is out of reach (reactive, never slowing, is not 25 % faster than trial 1) "
                        f"on {r['time_drop_unattainable']}; success on the other {n}: "
                        f"{r['success_rate_where_attainable'] * 100:.0f}%")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", type=int, default=50, help="how many generated tasks (default 50)")
    ap.add_argument("--first", type=int, default=0, help="seed of the first task (default 0): tasks first..first+N-1")
    ap.add_argument("--trials", type=int, default=6, help="trials per run (default 6)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: all cores)")
    ap.add_argument("--json", type=pathlib.Path, default=None, help="write the results here")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated (default all three)")
    ap.add_argument("--family", default="axis", choices=sorted(FAMILIES),
                    help="the generated family (default axis; changing: ramps, tilted tools, lift-offs, rough surfaces)")
    a = ap.parse_args(argv)
    controllers = [c for c in a.controllers.split(",") if c]
    gens = {s: generate(s, a.family) for s in range(a.first, a.first + a.tasks)}
    runs = [Run(generated=s, family=a.family, controller=c, trials=a.trials) for s in gens for c in controllers]
    t0 = time.perf_counter()

    def progress(i, n, s):
        r = s["runner"]
        bar.done(f"{r['label']} {r['wall_s']:.0f} s{' ERROR ' + r['error'] if 'error' in r else ''}")

    with Progress(len(runs), "runs") as bar:
        summaries = run_many(runs, jobs=a.jobs, progress=progress)
    wall = time.perf_counter() - t0
    per = collections.defaultdict(list)
    for run, s in zip(runs, summaries):
        per[run.controller].append(evaluate(s, gens[run.generated]))
    if "reactive" in per:
        for c in controllers:
            mark_attainable(per[c], per["reactive"])
    result = {"config": {"family": a.family, "tasks": a.tasks, "first": a.first, "trials": a.trials, "jobs": a.jobs,
                         "controllers": controllers},
              "wall_s": wall, "controllers": {c: {**aggregate(per[c]), "per_task": per[c]} for c in controllers}}
    print(table(result))
    print(f"\n{len(runs)} runs, {a.trials} trials each, {a.jobs} jobs: {wall:.0f} s wall")
    if a.json:
        a.json.write_text(json.dumps(result, indent=1))
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
