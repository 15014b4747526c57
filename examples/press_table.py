"""Move the Panda down onto the table at one approach speed with the transition controller and
print the impact force (the paper's force-velocity relation, one point of it).

    python examples/press_table.py [--speed 0.05]

The "cautious" controller runs the whole path at the approach velocity with the low gains, so
the table is met at that speed; the trial is the library's (the compiled step of cc_viz.trial).
"""

from __future__ import annotations

import argparse

from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--speed", type=float, default=0.05, help="approach speed [m/s]")
    args = ap.parse_args()
    ex = Experiment(load_task("approach"), controller="cautious")
    rec = ex.run_trial({"table": args.speed})
    c = rec.contacts[0]
    if not c.detected:
        print(f"no contact ({rec.status})")
        return
    print(f"contact at t = {c.time_s:.3f} s, z = {c.measured_position_m[2]:.4f} m")
    print(f"approach {args.speed:.3f} m/s -> impact force {c.impact_force_n:.1f} N")


if __name__ == "__main__":
    main()
