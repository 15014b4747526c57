"""What a recording of one finished trial is made of (no viser here; ``cc_viz.viz.record`` draws it).

A :class:`Tape` is a finished trial as a replay needs it: its time series (with the joint angles
``q``, ``records.Recorder.FIELDS``), the beliefs, lambda and approach velocities it planned with,
the contacts it detected, and the task (for P and its regions). :func:`frame_steps` picks the
steps a recording draws (``fps`` frames per simulated second, the last step always included),
:func:`Kinematics` turns joint angles into link poses (MuJoCo ``mj_kinematics`` on the task's
compiled model: the bodies the simulator simulated), and :func:`file_stem` names a trial's files.
:class:`Shelf` holds the finished trials the app can replay (older ones thinned like
``Experiment.records``); :func:`trace_steps` works on full (1 kHz) and thinned series alike.
"""

from __future__ import annotations

import dataclasses
import io
import re
from dataclasses import dataclass, field
from types import SimpleNamespace

import mujoco
import numpy as np

from cc_viz.belief import region
from cc_viz.model.scene import Scene

#: Frames per simulated second of a recording: smooth enough to follow the arm, and a few seconds
#: of trial stay well under a megabyte of scene messages.
DEFAULT_FPS = 25.0
#: The trace gets one point every this much simulated time (every 10th 1 kHz step, as in the app).
TRACE_PERIOD_S = 0.01
#: Finished trials a :class:`Shelf` holds (the oldest after the first go first): ~11 kB per
#: simulated second of a thinned trial, so a few tens of MB at most.
MAX_SHELVED = 200


@dataclass(frozen=True)
class Tape:
    """One finished trial, as a recording or the in-app replay draws it.

    Attributes:
        task: the task the trial ran (its P and contacts).
        index: 1-based trial number.
        status: the trial's status ("ok", "aborted: ...").
        series: its time series (``t`` [s], ``p`` (K, 3) [m], ``phase``, ``q`` (K, 7) [rad], ...).
        beliefs: contact -> the belief the trial planned with.
        lam: the regions' chi-square threshold.
        approach_velocity: contact -> the approach velocity it ran with [m/s].
        detected: contact -> (time [s], true tool position there (3,) [m]) of each detected contact.
        target_forces: contact -> F_d it ran with [N].
        region_entries: (contact, time [s]) where it entered each region (for the charts).
    """

    task: object
    index: int
    status: str
    series: dict[str, np.ndarray]
    beliefs: dict[str, region.Belief]
    lam: float
    approach_velocity: dict[str, float]
    detected: dict[str, tuple[float, np.ndarray]] = field(default_factory=dict)
    target_forces: dict[str, float] = field(default_factory=dict)
    region_entries: tuple = ()

    @property
    def duration_s(self) -> float:
        t = self.series["t"]
        return float(t[-1]) if len(t) else 0.0

    def check(self) -> None:
        """Raise ValueError (naming what is missing) unless this trial can be replayed."""
        s = self.series
        if "q" not in s:
            raise ValueError(f"trial {self.index}: no joint angles recorded (series 'q'); it was recorded by an "
                             "older cc-viz and cannot be replayed")
        if len(s["t"]) < 1:
            raise ValueError(f"trial {self.index}: no steps recorded")
        if s["q"].shape != (len(s["t"]), 7) or not np.all(np.isfinite(s["q"])):
            raise ValueError(f"trial {self.index}: joint angles 'q' have shape {s['q'].shape} or are not finite; "
                             f"expected ({len(s['t'])}, 7) finite values")


def tape_of(ex, record, index: int, beliefs: dict, approach_velocity: dict, lam: float | None = None) -> Tape:
    """The tape of an experiment's trial ``record`` (``beliefs`` and ``approach_velocity``: what it
    planned with, taken before it ran; the learning after it changed the experiment's)."""
    task = ex.task
    return Tape(task=task, index=index, status=record.status, series=record.series, beliefs=dict(beliefs),
                lam=task.lam if lam is None else lam, approach_velocity=dict(approach_velocity),
                detected={c.name: (float(c.time_s), np.asarray(c.true_position_m, float))
                          for c in record.contacts if c.detected and c.true_position_m is not None},
                target_forces={c.name: float(c.target_force_n) for c in task.contacts},
                region_entries=tuple(record.region_entries))


@dataclass(frozen=True)
class Finished:
    """A finished trial the app keeps for replay.

    Attributes:
        index: 1-based trial number; status: its results-table status; duration_s: its length [s].
        series: its time series (every ``stride``-th step once it is no longer among the latest).
        detected, target_forces, detected_at_s, region_entries: as :class:`cc_viz.app.views.TrialView`'s.
        planned: (task, beliefs, approach velocities, lam) it planned with, None if not seen while it ran.
        scene: the compiled scene it ran on (the environment before any later move), None if not seen.
    """

    index: int
    status: str
    duration_s: float
    series: dict[str, np.ndarray]
    detected: dict[str, np.ndarray]
    target_forces: dict[str, float]
    detected_at_s: dict[str, float]
    region_entries: tuple
    planned: tuple | None = None
    scene: Scene | None = None
    stride: int = 1


def thinned(series: dict[str, np.ndarray], every: int) -> dict[str, np.ndarray]:
    """Every ``every``-th step of ``series`` and its last one (so the trial's end and duration stay), as copies."""
    n = len(series["t"])
    idx = np.unique(np.append(np.arange(0, n, every), n - 1)) if n else np.zeros(0, dtype=int)
    return {k: np.asarray(v)[idx].copy() for k, v in series.items()}


class Shelf:
    """The finished trials held for replay, oldest first; like ``Experiment.records`` the first and
    the latest ``keep_full`` keep every step, the others every ``thin``-th (bounded memory)."""

    def __init__(self, keep_full: int | None = None, thin: int | None = None, cap: int = MAX_SHELVED):
        from cc_viz.learning.experiment import KEEP_FULL_SERIES, THIN_OLD_SERIES

        self.keep_full = KEEP_FULL_SERIES if keep_full is None else keep_full
        self.thin = THIN_OLD_SERIES if thin is None else thin
        self.cap = cap
        self._trials: dict[int, Finished] = {}

    def add(self, f: Finished) -> None:
        """Shelve ``f``; a trial with the same number replaces the one before (numbers restart after
        a reset: that trial was never finished)."""
        self._trials.pop(f.index, None)
        self._trials[f.index] = f
        order = list(self._trials)
        while len(order) > max(self.cap, 2):
            del self._trials[order.pop(1)]
        for i in order[1:len(order) - self.keep_full]:
            old = self._trials[i]
            if old.stride == 1:
                self._trials[i] = dataclasses.replace(old, series=thinned(old.series, self.thin), stride=self.thin)

    def get(self, index: int) -> Finished | None:
        return self._trials.get(index)

    def indices(self) -> list[int]:
        """The trial numbers held, oldest first."""
        return list(self._trials)

    def clear(self) -> None:
        self._trials.clear()


def trace_stride(t: np.ndarray, period_s: float = TRACE_PERIOD_S) -> int:
    """Every how many steps of a series (times ``t`` [s]) the trace takes a point: about one every
    ``period_s`` (every 10th step of a 1 kHz series, each step of a 50 Hz thinned one)."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else period_s
    return max(1, int(round(period_s / dt))) if dt > 0 else 1


def trace_steps(t: np.ndarray, k: int, stride: int | None = None) -> list[int]:
    """The steps up to ``k`` the trace draws (every ``stride``-th, default :func:`trace_stride`), ``k`` last."""
    stride = trace_stride(t) if stride is None else stride
    return list(range(0, k + 1, stride)) + ([k] if k % stride else [])


def beliefs_of(ex) -> tuple[dict[str, region.Belief], dict[str, float]]:
    """The beliefs and approach velocities the experiment's next trial plans with (copies)."""
    return ({k: f.belief for k, f in ex.learned.filters.items()}, dict(ex.learned.approach_velocity))


def frame_steps(t: np.ndarray, fps: float = DEFAULT_FPS) -> np.ndarray:
    """Indices into a trial's steps (times ``t`` [s], increasing) of a recording's frames.

    One frame every 1/fps s of simulated time from the first step, the last step always included:
    ``floor((t[-1] - t[0]) * fps) + 1`` frames, or one more when the last step falls between.
    """
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    t = np.asarray(t, dtype=float)
    if len(t) == 0:
        return np.zeros(0, dtype=int)
    times = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * fps + 1e-9)) + 1) / fps
    idx = np.minimum(np.searchsorted(t, times - 1e-9), len(t) - 1)
    if idx[-1] != len(t) - 1:
        idx = np.append(idx, len(t) - 1)
    return np.unique(idx)


def step_at(t: np.ndarray, time_s: float) -> int:
    """The last step at or before ``time_s`` (the first step before it starts)."""
    return int(max(0, min(len(t) - 1, np.searchsorted(t, time_s, side="right") - 1)))


class Kinematics:
    """Link poses from joint angles on a compiled scene (its own MjData: never the simulator's)."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.data = scene.make_data()

    def pose(self, q: np.ndarray) -> SimpleNamespace:
        """Bodies' world poses (``xpos`` (nbody, 3) [m], ``xquat`` (nbody, 4) wxyz) and the tool tip
        ``ee`` (3,) [m] at joint angles q (7,) [rad], as copies."""
        self.data.qpos[self.scene.qpos_adr] = q
        mujoco.mj_kinematics(self.scene.model, self.data)
        return SimpleNamespace(xpos=self.data.xpos.copy(), xquat=self.data.xquat.copy(),
                               ee=self.data.site_xpos[self.scene.ee_site].copy())


def file_stem(task_name: str, index: int) -> str:
    """A trial's recording files are ``<stem>.viser`` and ``<stem>.html``: ``<task>-trial-007``."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", task_name).strip("._") or "task"
    return f"{safe}-trial-{index:03d}"


def chart_png(tape: Tape) -> bytes:
    """The trial's charts (speed, acceleration, force, alpha over time) as one PNG, the figure a
    headless run draws (``figures.trial_figure``)."""
    from cc_viz.batch import figures  # matplotlib: only when a recording is made

    record = SimpleNamespace(series=tape.series, region_entries=list(tape.region_entries), status=tape.status,
                             completion_time_s=tape.duration_s)
    buf = io.BytesIO()
    figures.trial_figure(record, tape.target_forces, f"{tape.task.name}, trial {tape.index}", buf)
    return buf.getvalue()
