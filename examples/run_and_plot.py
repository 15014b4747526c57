"""Run a task for a few trials as a library, save each trial's 1 kHz series, load one back and plot it.

    python examples/run_and_plot.py [--task approach] [--trials 2] [--seed 0] [--out runs/example]
"""

from __future__ import annotations

import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from cc_viz.learning.experiment import Experiment  # noqa: E402
from cc_viz.task.load import load_task  # noqa: E402
from cc_viz.task.load import with_seed  # noqa: E402
from cc_viz.trial import series  # noqa: E402


def main(argv: list[str] | None = None) -> pathlib.Path:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="approach", help="a built-in task name or a task file")
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/example"))
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)

    ex = Experiment(with_seed(load_task(a.task), a.seed))  # the framework controller
    for _ in range(a.trials):
        rec = ex.run_trial()  # runs, then learns: the next trial plans with the new beliefs
        path = series.save_latest(ex, a.out)  # <out>/trial_001.npz, ...
        print(f"trial {ex.trials[-1].index}: {rec.status}, {rec.completion_time_s:.2f} s -> {path}")

    s = series.load_trial(path)  # the last trial, as anyone would read it later
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    top.plot(s["t"], s["v_plan"], label="retimed plan")
    top.plot(s["t"], s["v"], label="actual")
    top.set_ylabel(f"speed [{s.units['v']}]")
    top.legend()
    bottom.plot(s["t"], -s["force"][:, 2], color="C3", label="force on the table, -z")
    for c in ex.task.contacts:
        bottom.axhline(c.target_force_n, color="k", ls=":", label=f"F_d {c.name}")
    bottom.set_ylabel(f"force [{s.units['force']}]")
    bottom.set_xlabel(f"time [{s.units['t']}]")
    bottom.legend()
    fig.suptitle(f"{s.task}, trial {s.trial}, seed {s.seed}, {s.controller}: {s.status}")
    png = a.out / f"trial_{s.trial:03d}.png"
    fig.savefig(png, dpi=100)
    print(f"wrote {png}")
    return png


if __name__ == "__main__":
    main()
