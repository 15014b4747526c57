"""A trial's 1 kHz time series on disk: ``trial_001.npz`` in the run directory, and its loader.

One file per trial, written after the trial by headless runs and the app's autosave. It holds
every column of ``TrialRecord.series`` (names, shapes and units as ``records.Recorder.FIELDS``:
``t`` [s], ``p`` (N, 3) [m], ``force`` (N, 3) [N], ``q`` (N, 7) [rad], ...) and one ``meta``
entry (JSON): task, seed, controller, trial index, status, dt [s] and each column's unit and
meaning. Plain ``numpy.load`` reads it too; :func:`load_trial` gives names and metadata::

    from cc_viz.trial.series import load_trial
    s = load_trial("runs/approach-framework/trial_001.npz")
    s["t"], s["force"][:, 2], s.units["force"], s.task, s.seed, s.dt_s
"""

from __future__ import annotations

import io
import json
import pathlib
from dataclasses import dataclass

import numpy as np

from cc_viz.trial.records import Recorder
from cc_viz.util.atomic import write_atomic

FORMAT = "cc-viz trial series 1"


@dataclass(frozen=True)
class TrialSeries:
    """One trial's columns (name -> array, one row per step) and what they were recorded from."""

    columns: dict[str, np.ndarray]
    task: str
    seed: int
    controller: str
    trial: int            # 1-based index in its run
    status: str           # the trial's status ("ok", "aborted: ...")
    dt_s: float           # the simulation step [s]
    units: dict[str, str]     # column -> unit ("m", "N", "rad", "1", "-")
    meanings: dict[str, str]  # column -> one-line description

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        """Number of steps (rows)."""
        return len(self.columns["t"]) if "t" in self.columns else 0


def file_name(index: int) -> str:
    """``trial_001.npz`` for trial 1."""
    return f"trial_{index:03d}.npz"


def save_trial(path: pathlib.Path, series: dict[str, np.ndarray], *, task: str, seed: int, controller: str,
               trial: int, status: str, dt_s: float) -> pathlib.Path:
    """Write one trial's series to ``path`` (atomically, compressed; its folder made if missing); returns the path."""
    fields = {k: Recorder.FIELDS.get(k, (None, "?", "?")) for k in series}
    meta = {"format": FORMAT, "task": task, "seed": int(seed), "controller": controller, "trial": int(trial),
            "status": status, "dt_s": float(dt_s), "units": {k: f[1] for k, f in fields.items()},
            "meanings": {k: f[2] for k, f in fields.items()}}
    pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez_compressed(buf, meta=np.array(json.dumps(meta)), **{k: np.asarray(v) for k, v in series.items()})
    write_atomic(pathlib.Path(path), buf.getvalue())
    return pathlib.Path(path)


def save_latest(ex, out: pathlib.Path) -> pathlib.Path | None:
    """The experiment's latest trial (run in this process) as ``out/trial_NNN.npz``; None if it has none.

    ``ex.records[-1]`` is ``ex.trials[-1]``'s record: ``Experiment.learn`` appends both."""
    if not ex.records:
        return None
    rec, entry = ex.records[-1], ex.trials[-1]
    return save_trial(pathlib.Path(out) / file_name(entry.index), rec.series, task=ex.task.name, seed=ex.task.seed,
                      controller=rec.controller, trial=entry.index, status=rec.status, dt_s=ex.sim.dt)


def load_trial(path: str | pathlib.Path) -> TrialSeries:
    """Read a file :func:`save_trial` wrote.

    Raises:
        ValueError: the file is not a cc-viz trial series.
    """
    with np.load(path, allow_pickle=False) as data:
        if "meta" not in data.files:
            raise ValueError(f"{path}: not a cc-viz trial series (no meta entry)")
        meta = json.loads(str(data["meta"]))
        columns = {k: data[k] for k in data.files if k != "meta"}
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: not a cc-viz trial series (format {meta.get('format')!r})")
    return TrialSeries(columns, meta["task"], meta["seed"], meta["controller"], meta["trial"], meta["status"],
                       meta["dt_s"], meta["units"], meta["meanings"])
