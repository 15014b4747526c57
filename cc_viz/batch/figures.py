"""Figures of headless runs, like the paper's: one trial over time, and learning across trials.

Matplotlib with the Agg backend (no display needed). Every line is labelled; each contact keeps
one colour, marker and line style in every figure, so contacts stay apart where their lines
coincide; each figure is stamped with what made it (task, seed, controller). Every function
writes one figure in each of ``formats`` (png, pdf, svg) and returns the paths.
"""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from cc_viz.control.phases import PHASE_NAMES, PHASE_RGB  # noqa: E402
from cc_viz.trial.records import TrialRecord  # noqa: E402

FORMATS = ("png", "pdf", "svg")
# Per contact, in task order (colours clear of the force axes' C0-C2 and the speed lines').
CONTACT_STYLES = (("tab:purple", "o", "-"), ("tab:brown", "s", "--"), ("tab:olive", "^", "-."),
                  ("tab:cyan", "D", ":"), ("tab:pink", "v", "-"))


def contact_style(j: int) -> dict:
    """Matplotlib keywords of the j-th contact: colour, marker, line style, and a marker that
    shrinks with j, hollow, so a later contact's point sits visibly inside an earlier one's."""
    color, marker, ls = CONTACT_STYLES[j % len(CONTACT_STYLES)]
    return dict(color=color, marker=marker, ls=ls, markersize=max(9 - 2 * j, 4), markerfacecolor="none",
                markeredgewidth=1.4)


def stamp_of(summary: dict) -> str:
    """'task three_contacts, seed 0, framework controller' from a summary's header."""
    return f"task {summary.get('task', '?')}, seed {summary.get('seed', '?')}, {summary.get('controller', '?')} controller"


def target_lines(ax, target_forces_n: dict[str, float]) -> None:
    """A dotted, labelled line per target force F_d [N] (contact name -> F_d, in task order): in
    the contact's colour, or black with every name when contacts share it (lines that coincide)."""
    names = list(target_forces_n)
    by_force: dict[float, list[str]] = {}
    for name, f in target_forces_n.items():
        by_force.setdefault(f, []).append(name)
    for f, shared in by_force.items():
        color = contact_style(names.index(shared[0]))["color"] if len(shared) == 1 else "k"
        ax.axhline(f, color=color, ls=":", lw=1, label=f"F_d {', '.join(shared)} ({f:g} N)")


def parse_formats(text: str) -> tuple[str, ...]:
    """'png,pdf' -> ('png', 'pdf'). Raises ValueError naming the allowed formats."""
    out = tuple(dict.fromkeys(f.strip().lower().lstrip(".") for f in text.split(",") if f.strip()))
    bad = [f for f in out if f not in FORMATS]
    if bad or not out:
        raise ValueError(f"--format: {', '.join(bad) or 'nothing given'}: choose from {', '.join(FORMATS)} "
                         "(comma-separated, e.g. png,pdf)")
    return out


def save(fig, path, formats=("png",), stamp: str = "") -> list[pathlib.Path]:
    """Write ``fig`` as ``path`` with each format's suffix (a file-like ``path``: one PNG); closes it."""
    if stamp:
        fig.text(0.995, 0.003, stamp, ha="right", va="bottom", fontsize=7, color="0.35")
    paths = []
    # Text stays text (editable, searchable) in SVG, and TrueType in PDF, as journals ask.
    with plt.rc_context({"svg.fonttype": "none", "pdf.fonttype": 42}):
        if hasattr(path, "write"):
            fig.savefig(path, format="png", dpi=110)
        else:
            for fmt in formats:
                p = pathlib.Path(path).with_suffix("." + fmt)
                fig.savefig(p, dpi=110)
                paths.append(p)
    plt.close(fig)
    return paths


def trial_figure(record: TrialRecord, target_forces_n: dict[str, float], title: str, path,
                 formats=("png",), stamp: str = "") -> list[pathlib.Path]:
    """The paper's Fig. 7 for one trial: path speed, acceleration, force and activation alpha.

    Args:
        target_forces_n: contact name -> F_d [N], in the task's contact order.
        path: file to write (its suffix replaced per format), or a binary buffer (one PNG).
    """
    s = record.series
    t = s["t"]
    order = list(target_forces_n)  # contact order: their styles
    fig, ax = plt.subplots(4, 1, figsize=(10, 9.4), sharex=True)
    ax[0].plot(t, s["v_nominal"], color="0.6", lw=1, label="original P")
    ax[0].plot(t, s["v_plan"], color="C0", lw=1.2, label="retimed plan")
    ax[0].plot(t, s["v"], color="C3", lw=0.8, label="actual")
    ax[0].set_ylabel("speed [m/s]")
    ax[1].plot(t, s["a"], color="C2", lw=0.8, label="|acceleration| (5 ms smoothing)")
    ax[1].set_ylabel("acceleration [m/s²]")
    for i, name in enumerate("xyz"):
        ax[2].plot(t, s["force"][:, i], lw=0.8, label=f"F{name}")
    ax[2].plot(t, np.linalg.norm(s["force"], axis=1), color="k", lw=0.8, label="|F|")
    target_lines(ax[2], target_forces_n)
    ax[2].set_ylabel("force on env. [N]")
    ax[3].plot(t, s["alpha"], color="k", lw=1, label="alpha")
    phase = s["phase"].astype(int)
    for k, rgb in enumerate(PHASE_RGB):
        ax[3].fill_between(t, 0, 1, where=phase == k, color=np.divide(rgb, 255.0), alpha=0.25, step="mid",
                           label=PHASE_NAMES[k])
    ax[3].set_ylabel("activation alpha")
    ax[3].set_xlabel("time [s]")
    labelled = set()
    for e_name, e_t in record.region_entries:  # one colour and style per contact, in the top legend once
        st = contact_style(order.index(e_name) if e_name in order else len(order))
        for a in ax:
            a.axvline(e_t, color=st["color"], ls=st["ls"], lw=0.9,
                      label=None if a is not ax[0] or e_name in labelled else f"region of {e_name} entered")
        labelled.add(e_name)
    for a in ax:  # legends beside the plots, so no line hides under them
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
        a.grid(alpha=0.25)
    fig.suptitle(f"{title}: {record.status}, {record.completion_time_s:.2f} s")
    fig.tight_layout(rect=(0, 0.015, 1, 1))
    return save(fig, path, formats, stamp)


def across_trials_figure(summary: dict, key: str, ylabel: str, path: pathlib.Path, log: bool = False,
                         target_key: str | None = None, formats=("png",)) -> list[pathlib.Path]:
    """One contact metric per trial, one line per contact (e.g. belief std, approach velocity),
    each contact in its own colour, marker and line style (``contact_style``); a target per contact
    (``target_key``) is a labelled line in the contact's colour."""
    trials = summary["trials"]
    fig, ax = plt.subplots(figsize=(7, 3.8))
    names = [c["name"] for c in trials[0]["contacts"]] if trials else []
    targets = {}
    for j, name in enumerate(names):
        x, y, target = [], [], None
        for t in trials:
            c = t["contacts"][j]
            v = c[key]
            if isinstance(v, list):
                v = max(v)
            if v is not None:
                x.append(t["index"])
                y.append(v)
            target = c.get(target_key) if target_key else None
        ax.plot(x, y, lw=1.2, label=name, **contact_style(j))
        if target is not None:
            targets[name] = target
    target_lines(ax, targets)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel(ylabel)
    index = [t["index"] for t in trials]
    if len(index) <= 12:
        ax.set_xticks(index)  # whole trials only, also for one trial
    else:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    ax.grid(alpha=0.3)
    fig.suptitle(ylabel.split(" [")[0] + " across trials", fontsize=10)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return save(fig, path, formats, stamp_of(summary))


def run_figures(summary: dict, records: list[TrialRecord], out: pathlib.Path,
                formats=("png",)) -> list[pathlib.Path]:
    """The figures of a headless run: first and last trial over time, learning across trials."""
    targets = {c["name"]: c["target_force_n"] for c in summary["trials"][0]["contacts"]} if records else {}
    stamp = stamp_of(summary)
    paths = []
    if records:
        first = summary["trials"][-len(records)]["index"]  # a resumed run's records start after its first trials
        paths += trial_figure(records[0], targets, f"trial {first}", out / "trial_first.png", formats, stamp)
        if len(records) > 1:
            paths += trial_figure(records[-1], targets, f"trial {summary['trials'][-1]['index']}",
                                  out / "trial_last.png", formats, stamp)
        paths += across_trials_figure(summary, "belief_std_m", "largest belief std [m]",
                                      out / "belief_std.png", log=True, formats=formats)
        paths += across_trials_figure(summary, "approach_velocity_mps", "approach velocity [m/s]",
                                      out / "approach_velocity.png", formats=formats)
        paths += across_trials_figure(summary, "impact_force_n", "impact force [N]", out / "impact_force.png",
                                      target_key="target_force_n", formats=formats)
    return paths


def impact_fit_figure(velocities: np.ndarray, forces: np.ndarray, slope: float, intercept: float,
                      path: pathlib.Path, formats=("png",), stamp: str = "") -> list[pathlib.Path]:
    """H2: approach velocity vs impact force with the fitted line (the paper's Fig. 5)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(velocities, forces, "o", color="C0", label="trials")
    v = np.linspace(0.0, max(velocities.max(), 0.01) * 1.05, 50)
    ax.plot(v, slope * v + intercept, color="C1", label=f"fit F = {slope:.0f} v {intercept:+.1f}")
    ax.set_xlabel("approach velocity [m/s]")
    ax.set_ylabel("impact force [N]")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return save(fig, path, formats, stamp)


def convergence_figure(velocities: list[float], forces: list[float], target_n: float,
                       path: pathlib.Path, formats=("png",), stamp: str = "") -> list[pathlib.Path]:
    """H2: approach velocity and impact force per trial under the update rule (the paper's Fig. 6)."""
    fig, ax = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    k = np.arange(1, len(velocities) + 1)
    ax[0].plot(k, velocities, "o-", label="approach velocity")
    ax[0].set_ylabel("approach velocity [m/s]")
    ax[1].plot(k, forces, "o-", color="C3", label="impact force")
    ax[1].axhline(target_n, color="k", ls=":", label=f"F_d ({target_n:g} N)")
    ax[1].set_ylabel("impact force [N]")
    ax[1].set_xlabel("trial")
    ax[1].xaxis.set_major_locator(MaxNLocator(integer=True))
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return save(fig, path, formats, stamp)
