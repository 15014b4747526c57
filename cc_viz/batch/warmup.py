"""The first start: the compiled control step is compiled once (numba), announced with progress.

After an install (or an edit of ``cc_viz/control/kernels.py``) the control kernels are compiled on
first use, ~20 s, and cached on disk (``cc_viz/control/__pycache__``, else
``~/.cache/cc_viz/numba``); later processes load them in ~1 s. :func:`load_compiled_step` is what
every run calls before its first trial: when numba's cache does not hold the step
(:func:`is_cached`), it compiles the kernels **in a child process** (:func:`compile_in_child`)
and then loads them from the cache. The compile holds the GIL for seconds at a time, so done in
the app's own process it would stall the page (its GUI took ~30 s to appear); in a child, the
app's page is served and says that it is compiling, and a headless run shows a progress line with
elapsed time. ``cc-viz --warmup`` (``python app.py --warmup``) does the same and exits: run it
once after installing.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import time
from typing import Callable, TextIO

from tqdm import tqdm

#: The compile takes about this long on a 2-core machine [s] (measured 17-31 s; more when the
#: machine is busy): what the announcement says to expect.
COMPILE_ESTIMATE_S = 20.0
#: What the announcement says (headless runs, the app's log and page).
COMPILING = f"compiling the control kernels, first start only, ~{COMPILE_ESTIMATE_S:.0f} s"
#: In a log (no terminal), a line this often while the compile runs [s].
LOG_EVERY_S = 10.0
_CHILD = ("import sys; from cc_viz.batch import warmup; sys.exit(warmup.compile_here())")


def is_cached() -> bool | None:
    """Whether numba's disk cache holds the compiled step for this source of ``kernels`` (True),
    does not (False: the next load compiles), or None when numba's cache cannot be read (a numba
    whose internals differ: then the caller just loads, which compiles if need be)."""
    from cc_viz.control.fast import kernels

    try:
        return bool(kernels.run_steps._cache._cache_file._load_index())  # {} when missing or stale
    except Exception:  # noqa: BLE001 - numba's private API: any change of it only costs the announcement
        return None


def compile_here() -> int:
    """Compile (or load) the control kernels in this process with a trial's argument types; 0 when done."""
    from cc_viz.learning.experiment import Experiment
    from cc_viz.task.load import DEFAULT_TASK, load_task
    from cc_viz.trial.trial import warm_up

    ex = Experiment(load_task(DEFAULT_TASK))
    warm_up(ex.sim, ex.dyn)
    return 0


def compile_in_child(tick: Callable[[float], None] | None = None, timeout_s: float = 600.0) -> tuple[bool, str]:
    """Compile the kernels in a child Python (so this process's threads keep running), calling
    ``tick(elapsed_s)`` about 4 times a second meanwhile. Returns (succeeded, the child's stderr)."""
    root = str(pathlib.Path(__file__).resolve().parents[2])  # the directory holding this cc_viz
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
    t0 = time.monotonic()
    child = subprocess.Popen([sys.executable, "-c", _CHILD], env=env, stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        while True:
            try:
                _, err = child.communicate(timeout=0.25)
                return child.returncode == 0, err or ""
            except subprocess.TimeoutExpired:
                elapsed = time.monotonic() - t0
                if elapsed > timeout_s:
                    return False, f"the compile took longer than {timeout_s:.0f} s"
                if tick is not None:
                    tick(elapsed)
    finally:
        if child.poll() is None:  # interrupted (Ctrl-C) or timed out: no orphan compiling on
            child.kill()
            child.wait()


class _Announcer:
    """The compile's progress on ``file``: on a terminal a tqdm bar of elapsed time against the
    estimate (with its ETA), in a log one line every :data:`LOG_EVERY_S`."""

    def __init__(self, file: TextIO):
        self.file = file
        self.tty = bool(getattr(file, "isatty", lambda: False)())
        self.bar = None
        self.logged = 0.0
        if self.tty:
            self.bar = tqdm(total=int(COMPILE_ESTIMATE_S), file=file, desc="cc-viz: " + COMPILING, unit="s",
                            bar_format="{desc} {bar} [{elapsed}<{remaining}]", dynamic_ncols=True)
        else:
            print(f"cc-viz: {COMPILING} ...", file=file, flush=True)

    def tick(self, elapsed: float) -> None:
        if self.bar is not None:  # held short of the end: the estimate is not a promise
            self.bar.update(max(0, min(int(elapsed), self.bar.total - 1) - self.bar.n))
        elif elapsed - self.logged >= LOG_EVERY_S:
            self.logged = elapsed
            print(f"cc-viz: ... still compiling ({elapsed:.0f} s)", file=self.file, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def load_compiled_step(sim, dyn, *, file: TextIO | None = sys.stderr, on_compile: Callable[[], None] | None = None,
                       load: Callable | None = None) -> float:
    """Load the compiled control step before a first trial; compile it first (in a child process,
    announced on ``file`` with progress, ``on_compile()`` called as it starts) when the cache does
    not hold it. ``load(sim, dyn)`` (default ``trial.warm_up``) then loads it here. Returns the
    seconds it all took. A compile that fails in the child is a warning; the load then compiles
    here (and raises what a trial would)."""
    if load is None:
        from cc_viz.trial.trial import warm_up as load
    t0 = time.monotonic()
    if is_cached() is False:
        if on_compile is not None:
            on_compile()
        shown = _Announcer(file) if file is not None else None
        try:
            ok, err = compile_in_child(shown.tick if shown else None)
        finally:
            if shown is not None:
                shown.close()
        if not ok and file is not None:
            last = (err.strip().splitlines() or ["(no message)"])[-1]
            print(f"cc-viz: warning: compiling in a child process failed ({last}); compiling here", file=file,
                  flush=True)
        load(sim, dyn)
        if file is not None:
            print(f"cc-viz: control kernels compiled in {time.monotonic() - t0:.1f} s (cached: later starts load "
                  "them in ~1 s)", file=file, flush=True)
    else:
        load(sim, dyn)
    return time.monotonic() - t0


def main(file: TextIO = sys.stderr) -> int:
    """``cc-viz --warmup``: compile the control kernels now (or say they are ready) and exit 0."""
    from cc_viz.learning.experiment import Experiment
    from cc_viz.task.load import DEFAULT_TASK, load_task

    t0 = time.monotonic()
    cached = is_cached()
    ex = Experiment(load_task(DEFAULT_TASK))
    load_compiled_step(ex.sim, ex.dyn, file=file)
    if cached:
        print(f"cc-viz: the control kernels were compiled already; loaded in {time.monotonic() - t0:.1f} s",
              file=file, flush=True)
    print("cc-viz: ready: the app and headless runs start without compiling", file=file, flush=True)
    return 0
