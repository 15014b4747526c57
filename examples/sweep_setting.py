"""Sweep one controller setting of a task and compare the outcome: here the transition time T
(the blend into the low gains, Eq. 6) against the completion time and the impact force.

    python examples/sweep_setting.py [--task approach] [--values 0.2,0.4] [--trials 2] [--seed 0]

The command line does the same over many seeds, in parallel, with confidence intervals:
``python app.py --headless --task approach --seeds 0-9 --sweep controller.transition_time_s=0.2,0.4``.
"""

from __future__ import annotations

import argparse

from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task
from cc_viz.task.load import with_seed
from cc_viz.task.overrides import apply_overrides


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="approach")
    ap.add_argument("--key", default="controller.transition_time_s", help="a task-file field (as --sweep takes)")
    ap.add_argument("--values", default="0.2,0.4")
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)

    base = with_seed(load_task(a.task), a.seed)
    rows = []
    for value in (float(v) for v in a.values.split(",")):
        task = apply_overrides(base, {a.key: value})  # validated like a task file (TaskError if not)
        ex = Experiment(task)
        ex.run(a.trials)
        last = ex.summary()["trials"][-1]
        forces = [c["impact_force_n"] for c in last["contacts"]]
        rows.append({"value": value, "completion_time_s": last["completion_time_s"], "impact_force_n": forces})
    print(f"{a.key:>30}  {'time s':>7}  impact forces of trial {a.trials} [N]")
    for r in rows:
        print(f"{r['value']:>30g}  {r['completion_time_s']:>7.2f}  "
              + ", ".join("-" if f is None else f"{f:.1f}" for f in r["impact_force_n"]))
    return rows


if __name__ == "__main__":
    main()
