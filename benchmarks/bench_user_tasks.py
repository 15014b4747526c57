"""Hand-written tasks of shapes the generators do not make (benchmarks/tasks/*.toml: walls met
sideways with a tilted tool, a 35 degree ramp met 64 degrees off its normal, a diagonal descent
with no normal given, a slide off a soft platform's edge, rough walls and ramps with stops met
while sliding, steel at friction 1.0), each over sensor-noise seeds, framework against reactive:
one row per task (``bench_seeds.judge``'s criteria).

    python benchmarks/bench_user_tasks.py [--seeds 10] [--trials 6] [--jobs 2] [--json F]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # this checkout's cc_viz

from benchmarks.bench_seeds import add_run_args, finish, judge  # noqa: E402
from cc_viz.batch.runner import Run, run_many  # noqa: E402
from cc_viz.task.load import load_task  # noqa: E402

TASKS = pathlib.Path(__file__).resolve().parent / "tasks"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_run_args(ap)
    a = ap.parse_args(argv)
    files = sorted(TASKS.glob("*.toml"))
    runs = [Run(task=str(f), controller=c, trials=a.trials, seed=s) for f in files for c in ("framework", "reactive")
            for s in range(a.seeds)]
    t0 = time.monotonic()
    summaries = run_many(runs, a.jobs)
    out = {"seeds": a.seeds, "trials": a.trials, "wall_s": time.monotonic() - t0, "tasks": {}}
    print(f"{'task':<18} {'ok':>5} {'own':>5} {'max |F-Fd| last [N]':>20} {'time trial 1 -> last [s]':>25}"
          f" {'jerk <= reactive':>17}")
    for f in files:
        surfaces = {c.name: c.surface for c in load_task(f).contacts}
        rows = {c: [judge(s, surfaces) for r, s in zip(runs, summaries) if r.task == str(f) and r.controller == c]
                for c in ("framework", "reactive")}
        fw = rows["framework"]
        errs = [abs(v) if v is not None else float("inf") for r in fw for v in r["force_error_last_n"].values()]
        t1 = [r["completion_times_s"][0] for r in fw]
        tn = [r["completion_times_s"][-1] for r in fw]
        smooth = sum(x["peak_jerk_last_mps3"] <= y["peak_jerk_last_mps3"] for x, y in zip(fw, rows["reactive"]))
        out["tasks"][f.stem] = {"framework": fw, "reactive": rows["reactive"]}
        print(f"{f.stem:<18} {sum(r['all_ok'] for r in fw):>2}/{len(fw):<2} {sum(r['own_surfaces'] for r in fw):>2}/{len(fw):<2}"
              f" {max(errs):>20.2f} {min(t1):>11.2f} -> {min(tn):.2f}-{max(tn):.2f} {smooth:>14}/{len(fw)}")
    return finish(out, len(runs), a)


if __name__ == "__main__":
    sys.exit(main())
