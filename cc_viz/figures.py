"""PNG figures of headless runs, like the paper's: one trial over time, and learning across trials.

Matplotlib with the Agg backend (no display needed). Every function writes one file and returns
its path.
"""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cc_viz.phases import PHASE_NAMES, PHASE_RGB  # noqa: E402
from cc_viz.records import TrialRecord  # noqa: E402


def trial_figure(record: TrialRecord, target_forces_n: dict[str, float], title: str,
                 path: pathlib.Path) -> pathlib.Path:
    """The paper's Fig. 7 for one trial: path speed, acceleration, force and activation alpha."""
    s = record.series
    t = s["t"]
    fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    ax[0].plot(t, s["v_nominal"], color="0.6", lw=1, label="original P")
    ax[0].plot(t, s["v_plan"], color="C0", lw=1.2, label="retimed plan")
    ax[0].plot(t, s["v"], color="C3", lw=0.8, label="actual")
    ax[0].set_ylabel("speed [m/s]")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, s["a"], color="C2", lw=0.8)
    ax[1].set_ylabel("acceleration [m/s²]")
    for i, name in enumerate("xyz"):
        ax[2].plot(t, s["force"][:, i], lw=0.8, label=f"F{name}")
    for name, f in target_forces_n.items():
        ax[2].axhline(f, color="k", ls=":", lw=0.8)
        ax[2].axhline(-f, color="k", ls=":", lw=0.8)
    ax[2].set_ylabel("force on env. [N]")
    ax[2].legend(loc="upper right", fontsize=8, ncol=3)
    ax[3].plot(t, s["alpha"], color="k", lw=1)
    phase = s["phase"].astype(int)
    for k, rgb in enumerate(PHASE_RGB):
        ax[3].fill_between(t, 0, 1, where=phase == k, color=np.divide(rgb, 255.0), alpha=0.25, step="mid", label=PHASE_NAMES[k])
    ax[3].set_ylabel("alpha")
    ax[3].set_xlabel("time [s]")
    ax[3].legend(loc="upper right", fontsize=8, ncol=4)
    for e_name, e_t in record.region_entries:
        for a in ax:
            a.axvline(e_t, color="C0", ls="--", lw=0.6)
    fig.suptitle(f"{title}: {record.status}, {record.completion_time_s:.2f} s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def across_trials_figure(summary: dict, key: str, ylabel: str, path: pathlib.Path, log: bool = False,
                         target_key: str | None = None) -> pathlib.Path:
    """One contact metric per trial, one line per contact (e.g. belief std, approach velocity)."""
    trials = summary["trials"]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    names = [c["name"] for c in trials[0]["contacts"]] if trials else []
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
        ax.plot(x, y, "o-", color=f"C{j}", label=name)
        if target is not None:
            ax.axhline(target, color=f"C{j}", ls=":", lw=1)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel(ylabel)
    ax.set_xticks([t["index"] for t in trials])
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_figures(summary: dict, records: list[TrialRecord], out: pathlib.Path) -> list[pathlib.Path]:
    """The figures of a headless run: first and last trial over time, learning across trials."""
    targets = {c["name"]: c["target_force_n"] for c in summary["trials"][0]["contacts"]} if records else {}
    paths = []
    if records:
        paths.append(trial_figure(records[0], targets, "trial 1", out / "trial_first.png"))
        if len(records) > 1:
            paths.append(trial_figure(records[-1], targets, f"trial {len(records)}", out / "trial_last.png"))
        paths.append(across_trials_figure(summary, "belief_std_m", "largest belief std [m]",
                                          out / "belief_std.png", log=True))
        paths.append(across_trials_figure(summary, "approach_velocity_mps", "approach velocity [m/s]",
                                          out / "approach_velocity.png"))
        paths.append(across_trials_figure(summary, "impact_force_n", "impact force [N]", out / "impact_force.png",
                                          target_key="target_force_n"))
    return paths


def impact_fit_figure(velocities: np.ndarray, forces: np.ndarray, slope: float, intercept: float,
                      path: pathlib.Path) -> pathlib.Path:
    """H2: approach velocity vs impact force with the fitted line (the paper's Fig. 5)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(velocities, forces, "o", color="C0", label="trials")
    v = np.linspace(0.0, max(velocities.max(), 0.01) * 1.05, 50)
    ax.plot(v, slope * v + intercept, color="C1", label=f"F = {slope:.0f} v {intercept:+.1f}")
    ax.set_xlabel("approach velocity [m/s]")
    ax.set_ylabel("impact force [N]")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def convergence_figure(velocities: list[float], forces: list[float], target_n: float,
                       path: pathlib.Path) -> pathlib.Path:
    """H2: approach velocity and impact force per trial under the update rule (the paper's Fig. 6)."""
    fig, ax = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    k = np.arange(1, len(velocities) + 1)
    ax[0].plot(k, velocities, "o-")
    ax[0].set_ylabel("approach velocity [m/s]")
    ax[1].plot(k, forces, "o-", color="C3")
    ax[1].axhline(target_n, color="k", ls=":")
    ax[1].set_ylabel("impact force [N]")
    ax[1].set_xlabel("trial")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
