"""The paper's three experiments (Sec. 6), run in simulation and reported beside the paper's numbers.

* H1 (zigzag, 3 trials): the belief shrinks, trial 1 enters the transition phase in the first
  valley and trial 3 does not; tracking error and completion time drop.
* H2 (approach): a velocity sweep 0.02-0.16 m/s (4 repeats each) and its line fit; Table 1 (the
  fit's velocity for targets 10-20 N and the force it gives); the update rule alone from
  0.1 m/s at F_d = 10 N, beta = 0.003 over 10 trials.
* H3 (three_contacts, 5 trials): prediction errors first vs last trial (Table 2), completion
  time, impact force per contact, and the framework against the reactive and cautious baselines.

Each returns a ``Report``: the text printed, a JSON-ready dict, and the figure paths. Our robot is
a simulated Panda with a 15 mm spherical tip, not the paper's wooden block, so numbers are
expected to differ in detail; the report states both.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

import numpy as np

from cc_viz.batch import figures
from cc_viz.learning.experiment import Experiment
from cc_viz.learning.impact import ImpactModel
from cc_viz.task.load import load_task, task_from_dict, with_seed
from cc_viz.task.schema import Task

# The paper's reported numbers (Sec. 6.1-6.3).
PAPER_H1 = {"tracking_error_cm": (1.3, 0.16), "completion_time_s": (7.9, 7.2), "nominal_time_s": 7.0}
PAPER_TABLE1 = {10: (0.047, 7.4), 12: (0.063, 15.1), 15: (0.086, 15.3), 18: (0.11, 16.7)}  # F_d: (v, F_m)
PAPER_H2_CONVERGENCE = {"velocity_mps": 0.045, "force_error_n": (8.5, 0.2)}
PAPER_TABLE2 = {"table": (0.12, 0.016), "wall": (0.09, 0.011), "obstacle": (0.1, 0.018)}  # initial, final [m]
PAPER_H3_TIME_S = (14.4, 9.2)
H2_SWEEP_MPS = tuple(round(0.02 * k, 2) for k in range(1, 9))
H2_TARGETS_N = tuple(range(10, 21))
H2_FAR_V0_MPS = 0.148  # the paper's Eq. 4 run started 8.5 N off its 10 N: here ~18.5 N at 0.148 m/s (H2's fit)


@dataclass
class Report:
    """What one experiment printed, its numbers (JSON-ready) and the figures it wrote."""

    name: str
    lines: list[str] = field(default_factory=list)
    data: dict = field(default_factory=dict)
    figures: list[pathlib.Path] = field(default_factory=list)
    formats: tuple[str, ...] = ("png",)  # what its figures are written as (figures.FORMATS)
    stamp: str = ""                      # on each figure: task, seed, controller

    def add(self, line: str = "") -> None:
        self.lines.append(line)

    @property
    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


def h1(out: pathlib.Path, seed: int | None = None, progress=None, formats=("png",), paper: bool = False) -> Report:
    """H1 on zigzag: contact prediction over 3 trials (``paper``: zigzag_paper, the paper's
    initial std 0.175 m and a measurement noise that shrinks it as the paper's did)."""
    task = with_seed(load_task("zigzag_paper" if paper else "zigzag"), seed)
    ex = Experiment(task)
    ex.run(3, progress)
    s = ex.summary()
    t1, t3 = s["trials"][0], s["trials"][-1]
    valley_end = task.segments[0].duration_s
    in_valley = [any(e["time_s"] <= valley_end + task.controller.transition_time_s for e in t["region_entries"])
                 for t in s["trials"]]
    std = [max(t["contacts"][0]["belief_std_m"]) for t in s["trials"]]
    r = Report("h1", data={"summary": s, "entered_region_in_first_valley": in_valley}, formats=formats)
    r.add(f"H1 contact prediction on {task.name} (seed {task.seed}), 3 trials    ours        paper")
    r.add(f"  belief std (largest axis) trial 1 -> 3 [m]  {std[0]:.4f} -> {std[-1]:.4f}   (covariance 0.175 -> 0.07)")
    r.add("  belief std along the table's normal (z) per trial [m]  " + " ".join(
        f"{t['contacts'][0]['belief_std_m'][2]:.4f}" for t in s["trials"]))
    r.add(f"  transition phase in the first valley          {'yes' if in_valley[0] else 'no'} -> "
          f"{'yes' if in_valley[-1] else 'no'}    yes -> no")
    r.add(f"  tracking error vs P's timeline [cm]           {t1['timeline_error_m'] * 100:.2f} -> "
          f"{t3['timeline_error_m'] * 100:.2f}   {PAPER_H1['tracking_error_cm'][0]} -> {PAPER_H1['tracking_error_cm'][1]}")
    r.add(f"  completion time [s] (nominal {task.duration_s:.1f} / {PAPER_H1['nominal_time_s']:.1f})       "
          f"{t1['completion_time_s']:.2f} -> {t3['completion_time_s']:.2f}   "
          f"{PAPER_H1['completion_time_s'][0]} -> {PAPER_H1['completion_time_s'][1]}")
    r.add(f"  time in transition phase [s]                  {t1['transition_time_s']:.2f} -> {t3['transition_time_s']:.2f}")
    p1, p3 = t1["paper"], t3["paper"]
    r.add(f"  paper way: task time, contact segment run to the plan's end [s]  {_s(p1['task_time_s'])} -> "
          f"{_s(p3['task_time_s'])}")
    r.add(f"  paper way: tracking vs P's timeline, reachable part only [cm]     "
          f"{_cm(p1['tracking_error_original_reachable_m'])} -> {_cm(p3['tracking_error_original_reachable_m'])}"
          f"   (P below the table: {100 * p3['tracking_error_original_unreachable_fraction']:.0f} % of trial 3's steps,"
          f" {_cm(p3['tracking_error_original_unreachable_m'])} cm there)")
    r.figures = figures.run_figures(s, ex.records, out, formats)
    return r


class _Progress:
    """progress(done, total, record) after every trial of an experiment, if given."""

    def __init__(self, total: int, progress=None) -> None:
        self.done, self.total, self.progress = 0, total, progress

    def __call__(self, rec) -> None:
        self.done += 1
        if self.progress:
            self.progress(self.done, self.total, rec)


def h2(out: pathlib.Path, seed: int | None = None, sweep_mps=H2_SWEEP_MPS, repeats: int = 4,
       targets_n=H2_TARGETS_N, convergence_trials: int = 10, progress=None, table1_repeats: int = 4,
       formats=("png",), convergence_far: bool = True) -> Report:
    """H2 on approach: velocity sweep and fit, Table 1, and the update rule's convergence.

    Table 1 is ours (one trial per target) and the paper's way (``table1_repeats`` trials per
    target: the first is ours, the rest run after the whole of ours, so ours is unchanged)."""
    task = with_seed(load_task("approach"), seed)
    r = Report("h2", formats=formats, stamp=f"task approach, seed {task.seed}, framework controller")
    tick = _Progress(len(sweep_mps) * repeats + len(targets_n) * max(table1_repeats, 1)
                     + convergence_trials * (2 if convergence_far else 1), progress)
    sweep = Experiment(task)
    pairs, fit = _h2_sweep(r, sweep, sweep_mps, repeats, tick, out)
    table = _h2_table1(r, sweep, fit, targets_n, tick)
    table_paper = _h2_table1_paper(r, sweep, table, table1_repeats, tick) if table1_repeats > 1 else []
    cv, cf, rules = _h2_convergence(r, task, convergence_trials, tick, out)
    far = {}
    if convergence_far:  # the paper's regime: 8.5 N off the target at the first trial
        fv, ff, frules = _h2_convergence(r, task, convergence_trials, tick, out, v0_mps=H2_FAR_V0_MPS)
        far = {"convergence_far": {"v0_mps": H2_FAR_V0_MPS, "velocity_mps": fv, "impact_force_n": ff,
                                   "target_force_n": 10.0, "rule": frules}}
    r.data = {"task": task.name, "seed": task.seed, "sweep": [{"velocity_mps": v, "impact_force_n": f} for v, f in pairs],
              "fit": fit._asdict(),
              "table1": table, "table1_paper": table_paper,
              "convergence": {"velocity_mps": cv, "impact_force_n": cf, "target_force_n": 10.0, "rule": rules}, **far}
    return r


def _h2_sweep(r: Report, sweep: Experiment, sweep_mps, repeats: int, tick, out: pathlib.Path):
    """1. The sweep: fixed approach velocities, the impact force of each; (pairs, their fit)."""
    task, pairs = sweep.task, []
    name = task.contacts[0].name
    for v in sweep_mps:
        for _ in range(repeats):
            rec = sweep.run_trial({name: v})
            c = rec.contacts[0]
            if c.detected:
                pairs.append((v, c.impact_force_n))
            tick(rec)
    model = ImpactModel()
    for v, f in pairs:
        model.add(v, f)
    fit = model.fit()
    vs, fs = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    r.add(f"H2 approach velocity vs impact force on approach (seed {task.seed})")
    r.add(f"  sweep {sweep_mps[0]}-{sweep_mps[-1]} m/s x {repeats}: {len(pairs)} impacts; "
          f"fit F = {fit.slope:.1f} v {fit.intercept:+.2f} N (R^2 {fit.r2:.3f})")
    r.figures += figures.impact_fit_figure(vs, fs, fit.slope, fit.intercept, out / "impact_fit.png", r.formats, r.stamp)
    return pairs, fit


def _h2_table1(r: Report, sweep: Experiment, fit, targets_n, tick) -> list[dict]:
    """2. Table 1: the fit's velocity for each target force, and the force it gives."""
    table = []
    ctrl, name = sweep.task.controller, sweep.task.contacts[0].name
    for f_d in targets_n:
        v = float(np.clip((f_d - fit.intercept) / fit.slope, ctrl.v_min_mps, ctrl.v_max_mps))
        rec = sweep.run_trial({name: v})
        f_m = rec.contacts[0].impact_force_n if rec.contacts[0].detected else float("nan")
        table.append({"target_force_n": f_d, "velocity_mps": v, "measured_force_n": f_m,
                      "error_n": abs(f_m - f_d)})
        tick(rec)
    r.add("  Table 1   target [N]  velocity [m/s]  measured [N]  error [N]   paper: velocity  measured  error")
    for row in table:
        p = PAPER_TABLE1.get(row["target_force_n"])
        ref = f"{p[0]:>12.3f} {p[1]:>9.1f} {abs(p[1] - row['target_force_n']):>6.1f}" if p else ""
        r.add(f"            {row['target_force_n']:>8d} {row['velocity_mps']:>14.3f} {row['measured_force_n']:>13.1f} "
              f"{row['error_n']:>10.1f}   {ref}")
    errs = [row["error_n"] for row in table]
    r.add(f"  mean |error| over {len(table)} targets: {np.nanmean(errs):.2f} N (paper: ~3 N)")
    return table


def _h2_table1_paper(r: Report, sweep: Experiment, table: list[dict], table1_repeats: int, tick) -> list[dict]:
    """The paper's Table 1: ``table1_repeats`` trials per target, their mean force."""
    name = sweep.task.contacts[0].name
    more = {row["target_force_n"]: [row["measured_force_n"]] for row in table}
    for _ in range(table1_repeats - 1):
        for row in table:
            rec = sweep.run_trial({name: row["velocity_mps"]})
            more[row["target_force_n"]].append(rec.contacts[0].impact_force_n if rec.contacts[0].detected
                                               else float("nan"))
            tick(rec)
    table_paper = []
    for row in table:
        f = np.array(more[row["target_force_n"]], float)
        table_paper.append({"target_force_n": row["target_force_n"], "velocity_mps": row["velocity_mps"],
                            "measured_force_n": [float(x) for x in f], "mean_force_n": float(np.nanmean(f)),
                            "std_force_n": float(np.nanstd(f, ddof=1)) if np.isfinite(f).sum() > 1 else None,
                            "error_n": abs(float(np.nanmean(f)) - row["target_force_n"])})
    r.add(f"  paper way, {table1_repeats} trials per target: mean |mean force - target| "
          f"{np.nanmean([x['error_n'] for x in table_paper]):.2f} N; per target " +
          " ".join(f"{x['target_force_n']}:{x['mean_force_n']:.1f}" for x in table_paper))
    return table_paper


def _h2_convergence(r: Report, task: Task, convergence_trials: int, tick, out: pathlib.Path,
                    v0_mps: float = 0.1):
    """3. The update rule alone (Eq. 4 only) from v0_mps, F_d = 10 N, beta = 0.003; (velocities,
    forces, the rule each trial's learning used)."""
    d = task.to_dict()
    d["contact"][0].update(approach_velocity_mps=v0_mps, target_force_n=10.0, beta=0.003)
    d["controller"]["velocity_rule"] = "eq4"
    conv = Experiment(task_from_dict(d, f"{task.source} (H2 convergence)"))
    cv, cf, rules = [], [], []
    for _ in range(convergence_trials):
        rec = conv.run_trial()
        cv.append(rec.contacts[0].approach_velocity_mps)
        cf.append(rec.contacts[0].impact_force_n)
        learned = conv.trials[-1].contacts[0].learned
        rules.append(learned.velocity_rule if learned is not None else "none")
        tick(rec)
    r.add(f"  update rule (Eq. 4 only) from {v0_mps:g} m/s to F_d = 10 N, {convergence_trials} trials:")
    r.add("    velocity [m/s] " + " ".join(f"{v:.3f}" for v in cv))
    r.add("    force [N]      " + " ".join(f"{f:.1f}" for f in cf))
    r.add("    rule           " + ", ".join(f"{i + 1}: {x}" for i, x in enumerate(rules)))
    suffix = "" if v0_mps == 0.1 else f"_from_{v0_mps:g}"
    r.add(f"    force error first -> last: {abs(cf[0] - 10):.1f} -> {abs(cf[-1] - 10):.1f} N; "
          f"final velocity {cv[-1]:.3f} m/s   (paper: {PAPER_H2_CONVERGENCE['force_error_n'][0]} -> "
          f"{PAPER_H2_CONVERGENCE['force_error_n'][1]} N, ~{PAPER_H2_CONVERGENCE['velocity_mps']} m/s)")
    r.figures += figures.convergence_figure(cv, cf, 10.0, out / f"velocity_convergence{suffix}.png", r.formats,
                                            r.stamp)
    return cv, cf, rules


def h3(out: pathlib.Path, seed: int | None = None, trials: int = 5, progress=None, formats=("png",),
       paper: bool = False) -> Report:
    """H3 on three_contacts: the whole framework over 5 trials, and both baselines (``paper``:
    three_contacts_paper, the paper's initial stds 0.3/0.2/0.2 m and zigzag_paper's R)."""
    task = with_seed(load_task("three_contacts_paper" if paper else "three_contacts"), seed)
    ex = Experiment(task)
    ex.run(trials, progress)
    s = ex.summary()
    base = {}
    for kind in ("reactive", "cautious"):  # they learn nothing: every trial is like the first
        b = Experiment(task, kind)
        b.run(1)
        base[kind] = b.summary()["trials"][0]
    first, last = s["trials"][0], s["trials"][-1]
    r = Report("h3", data={"framework": s, "baselines": base}, formats=formats)
    r.add(f"H3 the whole framework on {task.name} (seed {task.seed}), {trials} trials")
    r.add("  prediction error of the belief mean [m]   trial 1          trial %d          paper: initial  final" % trials)
    for c1, cl in zip(first["contacts"], last["contacts"]):
        p = PAPER_TABLE2.get(c1["name"], ("", ""))
        r.add(f"    {c1['name']:<10s} {_m(c1['prediction_error_m'])} +- {max(c1['belief_std_m']):.3f}   "
              f"{_m(cl['prediction_error_m'])} +- {max(cl['belief_std_m']):.3f}   {p[0]:>10} {p[1]:>8}")
    r.add(f"  completion time [s]   trial 1 {first['completion_time_s']:.2f} -> trial {trials} "
          f"{last['completion_time_s']:.2f} ({100 * (1 - last['completion_time_s'] / first['completion_time_s']):.0f} % "
          f"faster; nominal {task.duration_s:.1f})   paper {PAPER_H3_TIME_S[0]} -> {PAPER_H3_TIME_S[1]}")
    r.add(f"  paper way: task time, contact segments run to the plan's end [s]  trial 1 "
          f"{_s(first['paper']['task_time_s'])} -> trial {trials} {_s(last['paper']['task_time_s'])}")
    r.add("  paper way: error along the main axis, trial %d [m]  " % trials + ", ".join(
        f"{c['name']} ({c['axis']}) {_m(c['prediction_error_axis_m'])}" for c in last["paper"]["contacts"]))
    r.add("  impact force per trial [N] (target %s)" % ", ".join(f"{c.name} {c.target_force_n:g}" for c in task.contacts))
    for j, c in enumerate(task.contacts):
        r.add(f"    {c.name:<10s} " + " ".join(f"{_f(t['contacts'][j]['impact_force_n'])}" for t in s["trials"])
              + "   velocity " + " ".join(f"{t['contacts'][j]['approach_velocity_mps']:.3f}" for t in s["trials"]))
    r.add("  controller     time [s]  transition [s]  peak impact [N]  peak jerk [m/s^3]  tracking [cm]")
    for label, t in (("framework", last), ("reactive", base["reactive"]), ("cautious", base["cautious"])):
        peak = max((c["impact_force_n"] or 0.0) for c in t["contacts"])
        r.add(f"    {label:<12s} {t['completion_time_s']:>8.2f} {t['transition_time_s']:>15.2f} {peak:>16.1f} "
              f"{t['peak_jerk_mps3']:>18.0f} {t['timeline_error_m'] * 100:>14.2f}   {t['status']}")
    r.figures = figures.run_figures(s, ex.records, out, formats)
    return r


EXPERIMENTS = {"h1": h1, "h2": h2, "h3": h3}


def _s(x) -> str:
    return "n/a" if x is None else f"{x:.2f}"


def _cm(x) -> str:
    return "n/a" if x is None else f"{x * 100:.2f}"


def _m(x) -> str:
    return "   n/a" if x is None else f"{x:.4f}"


def _f(x) -> str:
    return " n/a" if x is None else f"{x:4.1f}"
