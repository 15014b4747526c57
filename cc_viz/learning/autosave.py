"""The app's autosave: after every finished trial, the loaded task's run directory
``<out>/<task label>/`` is rewritten (state.json, summary.json, trials.csv, atomically).

A directory that already holds a state.json, or that another process is writing (its lock,
``rundir.lock_dir``), is never reused (``<label>-2``, ``-3``, ... instead), except a resumed
one, which the session continues and keeps saving to (and which it must be able to lock).
"""

from __future__ import annotations

import pathlib

from cc_viz.learning import rundir
from cc_viz.learning.experiment import Experiment


def claim_dir(out: pathlib.Path | None, label: str) -> tuple[pathlib.Path | None, rundir.DirLock | None]:
    """The first of out/<label>, out/<label>-2, ... without a state.json that this process could
    lock, and its lock (held until released: one writer per directory). (None, None): no ``out``.

    Raises:
        ValueError: every candidate is taken.
    """
    if out is None:
        return None, None
    name = rundir.dir_name(label)
    for i in range(1, 10_000):
        d = out / (name if i == 1 else f"{name}-{i}")
        if (d / rundir.STATE_FILE).exists():
            continue
        try:
            lock = rundir.lock_dir(d)
        except rundir.Busy:
            continue
        except OSError:  # cannot be written: saving there will fail and say so, every trial
            return d, None
        if (d / rundir.STATE_FILE).exists():  # written by the lock's last holder meanwhile
            lock.release()
            continue
        return d, lock
    raise ValueError(f"{out}: no free directory for task {label!r}")


def save(ex: Experiment, save_dir: pathlib.Path, requested: int, interrupted: bool = False) -> None:
    """Rewrite ``save_dir`` from ``ex`` (raises OSError and the like: the caller reports it)."""
    save_dir.mkdir(parents=True, exist_ok=True)
    rundir.write_run(ex, save_dir, requested, interrupted=interrupted, extra={"app": {"learn_from": ex.learn_from}})
