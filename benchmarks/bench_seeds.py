"""A built-in task over many sensor-noise seeds (issue 14's second bar): per seed, every trial's
status, whether each contact was met on its own surface, the last trial's force errors, and its
peak jerk and acceleration against the reactive baseline's (issue 28: smooth transitions).

    python benchmarks/bench_seeds.py [--task three_contacts] [--seeds 10] [--trials 6] [--jobs 2] [--json F]

Runs the framework and the reactive baseline through cc_viz/batch/runner.py (one run per seed and
controller, in worker processes) and prints one row per seed.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # this checkout's cc_viz

from cc_viz.batch.runner import Run, run_many  # noqa: E402
from cc_viz.task.load import load_task  # noqa: E402


def judge(summary: dict, surfaces: dict[str, str]) -> dict:
    trials = summary["trials"]
    ok = all(t["status"] == "ok" for t in trials)
    own = all(c["detected"] and c["surface"] == surfaces[c["name"]] for t in trials for c in t["contacts"])
    last = {c["name"]: c["force_error_n"] for c in trials[-1]["contacts"]}
    times = [t["completion_time_s"] for t in trials]
    return {"seed": summary["seed"], "all_ok": ok, "own_surfaces": own, "force_error_last_n": last,
            "statuses": [t["status"] for t in trials], "completion_times_s": times,
            "time_drop": 1.0 - times[-1] / times[0],
            "peak_jerk_last_mps3": trials[-1]["peak_jerk_mps3"],
            "peak_acceleration_last_mps2": trials[-1]["peak_acceleration_mps2"],
            "last_within_1_5_n": all(v is not None and abs(v) <= 1.5 for v in last.values())}


def smooth(framework: list[dict], reactive: list[dict]) -> None:
    """Per seed, the last trial's peak jerk [m/s^3] and acceleration [m/s^2], framework against
    reactive, and in how many seeds the framework's are at or below the baseline's."""
    print("last trial's peaks, framework / reactive:  seed  jerk [m/s^3]  acceleration [m/s^2]")
    below = 0
    for f, r in zip(framework, reactive):
        ok = (f["peak_jerk_last_mps3"] <= r["peak_jerk_last_mps3"]
              and f["peak_acceleration_last_mps2"] <= r["peak_acceleration_last_mps2"])
        below += ok
        print(f"  {f['seed']:>4}  {f['peak_jerk_last_mps3']:>6.0f} / {r['peak_jerk_last_mps3']:<6.0f}"
              f"  {f['peak_acceleration_last_mps2']:>5.2f} / {r['peak_acceleration_last_mps2']:<5.2f}  {'' if ok else 'ABOVE'}")
    print(f"framework's last trial at or below reactive's in jerk and acceleration: {below} of {len(framework)} seeds")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="three_contacts")
    add_run_args(ap)
    a = ap.parse_args(argv)
    surfaces = {c.name: c.surface for c in load_task(a.task).contacts}
    runs = [Run(task=a.task, controller=ctl, trials=a.trials, seed=s) for ctl in ("framework", "reactive")
            for s in range(a.seeds)]
    t0 = time.monotonic()
    summaries = run_many(runs, a.jobs)
    out = {"task": a.task, "trials": a.trials, "wall_s": time.monotonic() - t0, "controllers": {}}
    for ctl in ("framework", "reactive"):
        rows = [judge(s, surfaces) for r, s in zip(runs, summaries) if r.controller == ctl]
        out["controllers"][ctl] = {"seeds": rows, "all_ok": sum(r["all_ok"] for r in rows),
                                   "own_surfaces": sum(r["own_surfaces"] for r in rows),
                                   "last_within_1_5_n": sum(r["last_within_1_5_n"] for r in rows)}
        print(f"{ctl}: {len(rows)} seeds; every trial ok in {out['controllers'][ctl]['all_ok']}, every contact "
              f"on its own surface in {out['controllers'][ctl]['own_surfaces']}, last-trial |F - F_d| <= 1.5 N "
              f"for every contact in {out['controllers'][ctl]['last_within_1_5_n']}")
        for r in rows:
            errs = " ".join(f"{k} {v:+.2f}" if v is not None else f"{k} -" for k, v in r["force_error_last_n"].items())
            print(f"  seed {r['seed']}: ok {r['all_ok']}, own surfaces {r['own_surfaces']}, time {r['completion_times_s'][0]:.2f}"
                  f" -> {r['completion_times_s'][-1]:.2f} s ({r['time_drop'] * 100:.0f} % faster), last-trial F - F_d [N]: {errs}")
    smooth(out["controllers"]["framework"]["seeds"], out["controllers"]["reactive"]["seeds"])
    return finish(out, len(runs), a)


def add_run_args(ap: argparse.ArgumentParser) -> None:
    """--seeds, --trials, --jobs, --json (shared with bench_user_tasks.py)."""
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    ap.add_argument("--trials", type=int, default=6)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", type=pathlib.Path, default=None)


def finish(out: dict, n_runs: int, a: argparse.Namespace) -> int:
    """The closing line, and the JSON if asked for; the exit status."""
    print(f"{n_runs} runs, {a.trials} trials each, {a.jobs} jobs: {out['wall_s']:.0f} s wall")
    if a.json:
        a.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
