"""Closed-loop speed and memory on the three_contacts task, beside bare MuJoCo physics, in one run.

    python benchmarks/bench_sim.py [--trials 5] [--trials-for-growth 100] [--json FILE]

1. Closed loop, headless: ``Experiment(load_task("three_contacts")).run(trials)``; real-time
   factor = simulated seconds / wall seconds (per-trial planning and record building included).
2. Bare physics: ``mj_step`` alone on the same model for the same number of steps, replaying the
   states (qpos, qvel, ctrl, warm start) one instrumented trial went through, so it meets the same
   contacts; only the ``mj_step`` calls are timed.
3. Their ratio, and the controller step (``ArmDynamics.update`` plus every
   ``TaskSpaceController.compute`` of one control step) median and p99 from the instrumented trial.
4. Peak RSS after the first run, and RSS growth over ``--trials-for-growth`` more trials (0 skips).
   The Experiment keeps every TrialRecord with its time series, so part of the growth is by design;
   the size of those series is printed beside it.
5. The browser app's start-up time, CPU use and update rate: the app is not built yet (null).

The machine is shared: run it a few times and compare medians.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import mujoco
import numpy as np

from cc_viz import controller as controller_mod
from cc_viz.experiment import Experiment
from cc_viz.task import load_task

TASK = "three_contacts"


def rss_mb() -> float:
    """Current resident set size [MB] (VmRSS)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def closed_loop(ex: Experiment, n_trials: int) -> tuple[float, float]:
    """(simulated seconds, wall seconds) of n_trials more trials."""
    n0 = len(ex.records)
    t0 = time.perf_counter()
    ex.run(n_trials)
    wall = time.perf_counter() - t0
    return sum(r.completion_time_s for r in ex.records[n0:]), wall


def instrumented_trial(ex: Experiment) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """One trial with the controller step timed and the physics states recorded.

    Returns:
        (controller step durations [us] per control step, recorded states per step).
    """
    steps_us: list[float] = []
    states: dict[str, list] = {"qpos": [], "qvel": [], "ctrl": [], "warm": []}
    dyn, sim, data = ex.dyn, ex.sim, ex.sim.data
    update, compute, step = dyn.update, controller_mod.TaskSpaceController.compute, sim.step

    def timed_update(q, qd):
        t0 = time.perf_counter()
        terms = update(q, qd)
        steps_us.append((time.perf_counter() - t0) * 1e6)  # a new control step starts here
        return terms

    def timed_compute(self, *args, **kwargs):
        t0 = time.perf_counter()
        u = compute(self, *args, **kwargs)
        steps_us[-1] += (time.perf_counter() - t0) * 1e6
        return u

    def recording_step(torque):
        for key, arr in (("qpos", data.qpos), ("qvel", data.qvel), ("warm", data.qacc_warmstart)):
            states[key].append(arr.copy())
        step(torque)
        states["ctrl"].append(data.ctrl.copy())

    dyn.update, sim.step = timed_update, recording_step
    controller_mod.TaskSpaceController.compute = timed_compute
    try:
        ex.new_trial().run()
    finally:
        del dyn.update, sim.step  # back to the class methods
        controller_mod.TaskSpaceController.compute = compute
    return np.array(steps_us), {k: np.array(v) for k, v in states.items()}


def bare_physics(model: mujoco.MjModel, states: dict[str, np.ndarray], n_steps: int) -> float:
    """Wall seconds of n_steps mj_step calls, each from a recorded state (cycled)."""
    data = mujoco.MjData(model)
    n = len(states["qpos"])
    total = 0.0
    for i in range(n_steps):
        j = i % n
        data.qpos[:], data.qvel[:] = states["qpos"][j], states["qvel"][j]
        data.ctrl[:], data.qacc_warmstart[:] = states["ctrl"][j], states["warm"][j]
        t0 = time.perf_counter()
        mujoco.mj_step(model, data)
        total += time.perf_counter() - t0
    return total


def series_mb(records) -> float:
    return sum(a.nbytes for r in records for a in r.series.values()) / 2**20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=5, help="trials of the timed closed-loop run")
    ap.add_argument("--trials-for-growth", type=int, default=100, help="trials for the RSS growth (0: skip)")
    ap.add_argument("--json", metavar="FILE", help="write the results as JSON")
    args = ap.parse_args()

    ex = Experiment(load_task(TASK), controller="framework")
    sim_s, wall_s = closed_loop(ex, args.trials)
    statuses = [r.status for r in ex.records]
    rss_peak = peak_rss_mb()
    dt = ex.sim.dt
    n_steps = int(round(sim_s / dt))

    ctrl_us, states = instrumented_trial(ex)
    bare_s = bare_physics(ex.scene.model, states, n_steps)

    growth = None
    if args.trials_for_growth > 0:
        before, kept_before = rss_mb(), series_mb(ex.records)
        closed_loop(ex, args.trials_for_growth)
        growth = rss_mb() - before
        kept = series_mb(ex.records) - kept_before

    closed_rtf, bare_rtf = sim_s / wall_s, n_steps * dt / bare_s
    res = {
        "bare_physics_rtf": bare_rtf,
        "closed_loop_rtf": closed_rtf,
        "closed_loop_vs_bare": bare_rtf / closed_rtf,
        "controller_us_median": float(np.median(ctrl_us)),
        "controller_us_p99": float(np.percentile(ctrl_us, 99)),
        "rss_peak_mb": rss_peak,
        "rss_growth_100_trials_mb": growth,
        "app_startup_s": None,
        "app_cpu_percent": None,
        "app_updates_per_s": None,
        # context for the numbers above
        "task": TASK, "trials": args.trials, "steps": n_steps, "trials_for_growth": args.trials_for_growth,
        "closed_loop_step_us": wall_s / n_steps * 1e6, "mj_step_us": bare_s / n_steps * 1e6,
    }

    print(f"{TASK}: {args.trials} trials, {n_steps} steps ({sim_s:.1f} s simulated), statuses {sorted(set(statuses))}")
    print(f"  bare physics (mj_step only)   RTF {bare_rtf:8.1f}   {res['mj_step_us']:7.1f} us/step")
    print(f"  closed loop, headless         RTF {closed_rtf:8.1f}   {res['closed_loop_step_us']:7.1f} us/step")
    print(f"  closed loop is {res['closed_loop_vs_bare']:.1f}x slower than bare physics")
    print(f"  controller step (dynamics + control law): median {res['controller_us_median']:.1f} us, "
          f"p99 {res['controller_us_p99']:.1f} us ({len(ctrl_us)} steps)")
    print(f"  peak RSS after {args.trials} trials: {rss_peak:.1f} MB")
    if growth is None:
        print("  RSS growth: skipped (--trials-for-growth 0)")
    else:
        print(f"  RSS growth over {args.trials_for_growth} more trials: {growth:.1f} MB "
              f"(the kept TrialRecords' time series: {kept:.1f} MB)")
    print("  app start-up, CPU use, updates/s: n/a (app not built)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
