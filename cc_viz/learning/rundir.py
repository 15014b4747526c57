"""A run directory: state.json (everything learned), summary.json and trials.csv, written atomically.

Shared by headless runs and the app: both save after every trial and both ``--resume DIR`` through
:func:`load_run`, which refuses a missing, corrupted or mismatched directory with one message.
"""

from __future__ import annotations

import fcntl
import json
import os
import pathlib
import re

from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task
from cc_viz.util.atomic import write_atomic  # the run directory's writes

STATE_FILE = "state.json"
#: Held (flock, exclusive) by the one process writing a run directory, for as long as it writes.
LOCK_FILE = ".cc-viz.lock"
MAX_DIR_NAME = 64


class Busy(ValueError):
    """Another process (an app or a headless run) holds the run directory's lock."""


class DirLock:
    """The exclusive lock on one run directory; released by :meth:`release` (or when collected)."""

    def __init__(self, directory: pathlib.Path, file):
        self.directory, self._file = directory, file

    def release(self) -> None:
        if not self._file.closed:
            self._file.close()  # closing the descriptor drops the flock


def lock_dir(directory: pathlib.Path) -> DirLock:
    """Create ``directory`` if needed and take its lock (never blocks).

    Raises:
        Busy: one line naming the directory: another run is writing there.
    """
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    fd = os.open(directory / LOCK_FILE, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    f = os.fdopen(fd, "r+b")
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        raise Busy(f"{directory}: another cc-viz run (an app or a headless run) is writing there; give another "
                   "--out, or stop that run first") from None
    return DirLock(directory, f)


def dir_name(label: str) -> str:
    """A run directory's name for a task label: one path component of safe characters, never
    '.', '..' or hidden, whatever the label (a task name from a file)."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", label).lstrip(".")[:MAX_DIR_NAME]
    return name or "task"


def write_run(ex: Experiment, out: pathlib.Path, requested: int, interrupted: bool = False,
              extra: dict | None = None) -> None:
    """state.json, summary.json (with the run's status) and trials.csv, each replaced atomically.

    ``extra`` adds top-level keys to state.json (the app's own bookkeeping)."""
    done = len(ex.trials)
    run = {"complete": done >= requested, "partial": done < requested, "interrupted": interrupted,
           "trials_requested": requested, "trials_done": done}
    state = ex.state()
    state["run"] = run
    state.update(extra or {})
    write_atomic(out / STATE_FILE, json.dumps(state))
    summary = ex.summary()
    summary["run"] = run
    write_atomic(out / "summary.json", json.dumps(summary, indent=1))
    write_atomic(out / "trials.csv", ex.trials_csv())


def load_run(run_dir: pathlib.Path, task: str | None = None, controller: str = "framework",
             seed: int | None = None) -> tuple[Experiment, dict]:
    """The experiment saved in ``run_dir`` and its raw state.

    Args:
        task, controller, seed: what the command line asked for; a run of another task, seed or
            (unless "framework", the default) controller is refused.

    Raises:
        ValueError: one message naming the directory and the problem.
        TaskError: ``task`` itself cannot be loaded.
    """
    path = run_dir / STATE_FILE
    if not run_dir.is_dir():
        raise ValueError(f"--resume {run_dir}: no such directory")
    if not path.is_file():
        raise ValueError(f"--resume {run_dir}: no {STATE_FILE} in it (not a cc-viz run directory)")
    try:
        state = json.loads(path.read_text())
    except RecursionError:
        raise ValueError(f"{path}: cannot be read as JSON (nested too deeply); the file is corrupted") from None
    except (OSError, ValueError) as exc:  # JSONDecodeError, UnicodeDecodeError, an int of 5000 digits
        raise ValueError(f"{path}: cannot be read as JSON ({str(exc)[:200]}); the file is corrupted") from None
    if not isinstance(state, dict):
        raise ValueError(f"{path}: not a cc-viz state (expected a JSON object)")
    _check_bookkeeping(state, path)
    try:
        ex = Experiment.from_state(state, str(path))
    except ValueError as exc:  # a task's problems are a line each: --resume says it in one
        raise ValueError("; ".join(str(exc).splitlines())) from None
    if task is not None:
        wanted = load_task(task)
        if wanted.name != ex.task.name:
            raise ValueError(f"--resume {run_dir}: the run is of task {ex.task.name!r}, not {wanted.name!r} "
                             f"(--task {task})")
    if controller != "framework" and controller != ex.controller:
        raise ValueError(f"--resume {run_dir}: the run used the {ex.controller} controller, not {controller}")
    if seed is not None and seed != ex.task.seed:
        raise ValueError(f"--resume {run_dir}: the run used seed {ex.task.seed}, not {seed}")
    return ex, state


def _check_bookkeeping(state: dict, path: pathlib.Path) -> None:
    """The run's and the app's own keys of state.json, which their readers use as they are."""
    for key, field in (("run", "trials_requested"), ("app", "learn_from")):
        value = state.get(key, {})
        if not isinstance(value, dict):
            raise ValueError(f"{path}: {key}: must be a JSON object, got {type(value).__name__}")
        n = value.get(field, 0)
        if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n <= 10**9:
            raise ValueError(f"{path}: {key}.{field}: must be an integer >= 0, got {repr(n)[:50]}")
