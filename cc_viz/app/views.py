"""What readers of a Session see: immutable values built by the simulation thread (never mutated
afterwards), so any thread may read them without locks."""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from cc_viz.belief import region
from cc_viz.control.phases import PHASE_NAMES
from cc_viz.learning.history import TrialEntry
from cc_viz.model import scene as scene_mod
from cc_viz.task.schema import Task
from cc_viz.trial.records import TrialRecord
from cc_viz.trial.trial import Trial


@dataclass(frozen=True)
class Notice:
    """A message for every client (and the log). level: "info" | "warning" | "error"."""

    seq: int
    level: str
    title: str
    body: str


class ContactForce(NamedTuple):
    """One contact between the robot and the environment now, as MuJoCo reports it (ground truth)."""

    geom: str                     # the environment geom touched
    position_m: np.ndarray        # (3,) contact point, world frame [m]
    force_n: np.ndarray           # (3,) force on the robot, world frame [N]


@dataclass(frozen=True)
class TrialView:
    """The trial being run, as readers may see it.

    ``series`` are the trial's own preallocated arrays; entries ``[:k]`` are final (the thread
    only writes at index >= k), so reading them from another thread is safe.
    """

    index: int                    # 1-based trial number in this experiment
    t: float                      # simulated time into the trial [s]
    k: int                        # number of recorded steps
    series: dict[str, np.ndarray]
    phase: str
    alpha: float
    detected: dict[str, np.ndarray]   # contact name -> true end-effector position at contact [m]
    target_forces: dict[str, float]   # contact name -> the target force this trial ran with [N]
    detected_at_s: dict[str, float]   # contact name -> when it was detected [s]
    region_entries: tuple             # (contact, time [s]) each region was entered, so far
    # Per contact made so far: MuJoCo's contact point on the surface [m] and the unit normal force
    # control used after it (world frame); when a segment broke it [s] (absent: not broken).
    contact_points: dict[str, np.ndarray] = field(default_factory=dict)
    normals: dict[str, np.ndarray] = field(default_factory=dict)
    released_at_s: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Snapshot:
    """Everything a viewer draws, copied by the simulation thread (never mutated afterwards)."""

    seq: int
    task_gen: int                 # changes when another task is loaded (rebuild the 3-D scene)
    params_gen: int               # changes when the task's parameters or the beliefs change
    task_label: str
    task: Task                    # the accepted task (pending edits included)
    lam: float                    # lambda of the accepted confidence
    beliefs: dict[str, region.Belief]   # the beliefs the next (or current) trial plans with
    true_points: dict[str, np.ndarray]      # contact -> (K, 3) true contact positions so far [m]
    approach_velocity: dict[str, float]     # contact -> approach velocity of the next trial [m/s]
    xpos: np.ndarray              # (nbody, 3) body positions, world frame [m]
    xquat: np.ndarray             # (nbody, 4) body orientations, wxyz
    ee_position_m: np.ndarray     # (3,) the tool tip's centre, world frame [m]
    wrist_force_n: np.ndarray     # (3,) F/T sensor: external force on the tool, world frame, noise-free [N]
    contacts: tuple[ContactForce, ...]   # robot-environment contacts of this step
    trial: TrialView | None       # the trial being run
    last_trial: TrialView | None  # the last finished trial (its recorded series, complete)
    scene: scene_mod.Scene        # the compiled scene of the loaded task (read-only; a new one after a move)
    geom_positions: dict[str, np.ndarray]   # environment geom -> its position now, world frame [m]
    rows: tuple[TrialEntry, ...]   # the finished trials (the results table, the across-trials plots)
    controller: str
    paused: bool
    speed: float
    run_done: int                 # trials finished in the current run
    run_total: int                # trials in the current run (0: no run)
    pending: tuple[str, ...]      # what will apply when the current trial ends
    sim_rate: float               # simulated s per wall s of stepping (how fast the CPU could go)
    applied: int                  # commands applied so far (compare with Session.posted)
    sim_time_s: float             # simulated time stepped since the session started, all trials [s]
    save_dir: pathlib.Path | None  # where finished trials are saved (None: not saved)
    choices: tuple[str, ...] = ()  # the task labels a client may choose (uploads add to them)
    preparing: bool = False        # the control kernels are being loaded (compiled after an install)
    compiling: bool = False        # ... and compiled first (the first start after an install)


def _targets(task: Task) -> dict[str, float]:
    return {c.name: float(c.target_force_n) for c in task.contacts}


def view_of_record(index: int, r: TrialRecord, task: Task) -> TrialView:
    """A finished trial; ``task`` is the one it ran with (edits wait for its end)."""
    s = r.series
    k = len(s["t"])
    return TrialView(index=index, t=r.completion_time_s, k=k, series=s,
                     phase=PHASE_NAMES[int(s["phase"][-1])] if k else PHASE_NAMES[0],
                     alpha=float(s["alpha"][-1]) if k else 0.0,
                     detected={c.name: c.true_position_m for c in r.contacts if c.detected},
                     target_forces=_targets(task),
                     detected_at_s={c.name: float(c.time_s) for c in r.contacts if c.detected},
                     region_entries=tuple(r.region_entries), **_made_and_broken(r.contacts))


def view_of_trial(index: int, trial: Trial, task: Task) -> TrialView:
    """The running trial as readers may see it (its arrays up to k are final)."""
    k = trial.rec.k
    return TrialView(index=index, t=float(trial.t), k=k, series=trial.rec.data,
                     phase=PHASE_NAMES[int(trial.rec.data["phase"][k - 1])] if k else PHASE_NAMES[0],
                     alpha=float(trial.alpha.value(trial.t)),
                     detected={n: r.true_position_m.copy() for n, r in trial.results.items()
                               if r.detected and r.true_position_m is not None},
                     target_forces=_targets(task),
                     detected_at_s={n: float(r.time_s) for n, r in trial.results.items() if r.detected},
                     region_entries=tuple(trial.region_entries), **_made_and_broken(trial.results.values()))


def _made_and_broken(results) -> dict:
    """TrialView's contact_points, normals and released_at_s from ``records.ContactResult``s (copies:
    a running trial's results change)."""
    made = [r for r in results if r.detected]
    return {"contact_points": {r.name: np.array(r.contact_point_m, float) for r in made if r.contact_point_m is not None},
            "normals": {r.name: np.array(r.normal, float) for r in made if r.normal is not None},
            "released_at_s": {r.name: float(r.released_s) for r in made if np.isfinite(r.released_s)}}


def true_points(trials: list[TrialEntry], names, live: TrialView | None) -> dict[str, np.ndarray]:
    """Contact name -> (K, 3) true contact positions so far [m]: the finished trials' and the live one's."""
    out = {}
    for name in names:
        pts = [res.true_position_m for t in trials for res in t.contacts
               if res.name == name and res.detected and res.true_position_m is not None]
        if live is not None and name in live.detected:
            pts.append(live.detected[name])
        out[name] = np.array(pts).reshape(-1, 3)
    return out
