"""Where MuJoCo's default log handler writes its warnings (``MUJOCO_LOG.TXT``): never the working
directory. MuJoCo appends to the ``logfile`` of its process-wide ``mjLogConfig`` (default: the
relative name ``MUJOCO_LOG.TXT``); :func:`route` points it at a run directory, or a private
temporary directory until a run has one."""

from __future__ import annotations

import os
import pathlib
import tempfile

import mujoco

LOG_NAME = "MUJOCO_LOG.TXT"


def default_dir() -> pathlib.Path:
    return pathlib.Path(tempfile.gettempdir()) / f"cc_viz-{os.getuid()}"


def route(directory: str | os.PathLike | None = None) -> pathlib.Path:
    """Send MuJoCo's log to ``directory/MUJOCO_LOG.TXT`` (None: :func:`default_dir`); returns the file."""
    path = None
    for d in ([pathlib.Path(directory)] if directory is not None else []) + [default_dir()]:
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError:  # not writable (saving there will say so): the private directory instead
            continue
        path = (d / LOG_NAME).resolve()
        if len(str(path).encode()) < 1024:  # mjLogConfig.logfile is a char[1024]
            break
    if path is None:
        raise OSError(f"no directory for MuJoCo's log: {default_dir()} cannot be created")
    config = mujoco.MjLogConfig.get()
    config.logfile = str(path)
    config.set()
    return path


def logfile() -> str:
    return mujoco.MjLogConfig.get().logfile


def ensure_routed() -> None:
    """Route the log to :func:`default_dir` unless it already goes to an absolute path (a run's)."""
    if not os.path.isabs(logfile()):
        route()
