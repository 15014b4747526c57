"""The app's autosave: after every finished trial, the loaded task's run directory
``<out>/<task label>/`` is rewritten (state.json, summary.json, trials.csv, atomically).

A directory that already holds a state.json is never reused (``<label>-2``, ``-3``, ... instead),
except a resumed one, which the session continues and keeps saving to.
"""

from __future__ import annotations

import pathlib
import re

from cc_viz import rundir
from cc_viz.experiment import Experiment


def free_dir(out: pathlib.Path | None, label: str) -> pathlib.Path | None:
    """The first of out/<label>, out/<label>-2, ... without a state.json (None: nothing is saved).

    Raises:
        ValueError: every candidate is taken.
    """
    if out is None:
        return None
    name = re.sub(r"[^\w.-]", "_", label)
    for i in range(1, 10_000):
        d = out / (name if i == 1 else f"{name}-{i}")
        try:
            if not (d / rundir.STATE_FILE).exists():
                return d
        except OSError:  # unreadable: saving there will fail and say so
            return d
    raise ValueError(f"{out}: no free directory for task {label!r}")


def save(ex: Experiment, save_dir: pathlib.Path, requested: int, interrupted: bool = False) -> None:
    """Rewrite ``save_dir`` from ``ex`` (raises OSError and the like: the caller reports it)."""
    save_dir.mkdir(parents=True, exist_ok=True)
    rundir.write_run(ex, save_dir, requested, interrupted=interrupted, extra={"app": {"learn_from": ex.learn_from}})
