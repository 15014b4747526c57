"""The first start: the compiled control step is compiled once (numba), announced with progress.

After an install (or an edit of ``cc_viz/control/kernels.py``) the control kernels are compiled on
first use, ~20 s, and cached on disk (``cc_viz/control/__pycache__``, else
``~/.cache/cc_viz/numba``); later processes load them in ~1 s. :func:`load_compiled_step` is what
every run calls before its first trial: when numba's cache does not hold the step
(:func:`is_cached`), it compiles the kernels **in child processes** (:func:`compile_in_child`: two
groups of the step's functions at once, one per core, then the step that links them) and then
loads them from the cache. The compile holds the GIL for seconds at a time, so done in the app's
own process it would stall the page (its GUI took ~30 s to appear); in children, the app's page
is served and says that it is compiling, and a headless run shows a progress line with elapsed
time. ``cc-viz --warmup`` (``python app.py --warmup``) does the same and exits: run it once after
installing.
"""

from __future__ import annotations

import atexit
import os
import pathlib
import subprocess
import sys
import tempfile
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
#: The step's callees in two groups that share no compiled function (the few-line loops are
#: inlined): the first start compiles one group per process, both at once, and the first process
#: then compiles ``run_steps``, which links both groups from numba's disk cache. Disjoint because
#: two processes writing one function's cache could mix its files (tests/unit/test_warmup.py).
GROUPS = (("control", "detect_step"), ("arm_terms", "_stretched", "_before", "_reference", "_finish", "_weights"))
_CHILD = "import sys; from cc_viz.batch import warmup; sys.exit(warmup.compile_here({group}))"
_SCENE = "table.xml"  # the scene of :func:`light_sim`


def is_cached() -> bool | None:
    """Whether numba's disk cache holds the compiled step for this source of ``kernels`` (True),
    does not (False: the next load compiles), or None when numba's cache cannot be read (a numba
    whose internals differ: then the caller just loads, which compiles if need be)."""
    from cc_viz.control.fast import kernels

    try:
        return bool(kernels.run_steps._cache._cache_file._load_index())  # {} when missing or stale
    except Exception:  # noqa: BLE001 - numba's private API: any change of it only costs the announcement
        return None


def callee_types(args: tuple) -> dict:
    """The argument types ``run_steps`` passes to each function of :data:`GROUPS`, from its own
    arguments ``args`` (``trial.step_arguments``). Written as run_steps calls them; a type that
    drifts from it costs only time (run_steps then compiles that callee itself)."""
    from numba import float64, typeof

    sim, st, law, terms, det, fm, plan, rec = (typeof(a) for a in args)
    S, T = st.dtype, terms.dtype  # st[0], terms[0]: the step's and the terms' records
    return {"control": (S, law, T, fm[0], fm[1]), "detect_step": (det.dtype, S, T), "arm_terms": (sim, st, T),
            "_stretched": (T.typeof("Lambda"), float64), "_before": (S, sim[1], rec[2], rec[0]),
            "_reference": (S, plan), "_finish": (S, T, rec[0], rec[1]), "_weights": (S,)}


def light_sim():
    """A simulator of a built-in scene, built with the few imports the compile needs (any scene:
    the step's argument types do not depend on it)."""
    from cc_viz.model.scene import load_scene, resolve_env_path
    from cc_viz.model.sim import Simulator

    return Simulator(load_scene(resolve_env_path(_SCENE)))


def compile_here(group: int) -> int:
    """Compile group ``group`` of :data:`GROUPS` in this process; for group 0 then, once a line
    arrives on stdin (the other group is compiled), the step itself with a trial's argument types.
    0 when done."""
    from cc_viz.control.fast import kernels
    from cc_viz.trial.compiled_step import step_arguments, warm_up

    sim = light_sim()
    types = callee_types(step_arguments(sim))
    for name in GROUPS[group]:
        getattr(kernels, name).compile(types[name])
    if group == 0:
        sys.stdin.readline()
        warm_up(sim)
    return 0


class _Compile:
    """The two child Pythons compiling the kernels (so this process's threads keep running, and
    both cores compile); the first links the step once the second is done."""

    def __init__(self):
        root = str(pathlib.Path(__file__).resolve().parents[2])  # the directory holding this cc_viz
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
        self.t0 = time.monotonic()
        self.errs = [tempfile.TemporaryFile("w+") for _ in GROUPS]  # files: no pipe fills
        self.first, self.second = (subprocess.Popen([sys.executable, "-c", _CHILD.format(group=g)], env=env,
                                                    stdin=subprocess.PIPE if g == 0 else subprocess.DEVNULL,
                                                    stdout=subprocess.DEVNULL, stderr=err, text=True)
                                   for g, err in enumerate(self.errs))
        self.told = False

    def poll(self) -> bool:
        """Whether the first child has ended; tells it to link the step once the second has."""
        if not self.told and self.second.poll() is not None:  # the second group is in the cache
            self.told = True
            try:
                self.first.stdin.write("\n")
                self.first.stdin.close()
            except BrokenPipeError:  # the first child died meanwhile: its return code says so
                pass
        return self.first.poll() is not None

    def result(self) -> tuple[bool, str]:
        text = ""
        for err in reversed(self.errs):
            err.seek(0)
            text += err.read()
            err.close()
        return self.first.returncode == 0, text

    def kill(self) -> None:
        for child in (self.first, self.second):  # interrupted (Ctrl-C), timed out or exiting: no orphan
            if child.poll() is None:
                child.kill()
                child.wait()


_running: _Compile | None = None


def begin() -> None:
    """Start compiling the kernels now, when the cache does not hold them, for a later
    :func:`load_compiled_step` here to wait for: called first thing by the command line, so the
    children compile while this process imports the rest (~2 s of the first start)."""
    global _running
    if _running is None and is_cached() is False:
        _running = _Compile()
        atexit.register(_running.kill)  # a run that ends before its first trial (a bad task file)


def compile_in_child(tick: Callable[[float], None] | None = None, timeout_s: float = 600.0) -> tuple[bool, str]:
    """Compile the kernels in two child Pythons (or wait for those :func:`begin` started), calling
    ``tick(elapsed_s)`` about 4 times a second meanwhile. Returns (succeeded, the children's stderr)."""
    global _running
    job, _running = _running or _Compile(), None
    try:
        while not job.poll():
            elapsed = time.monotonic() - job.t0
            if elapsed > timeout_s:
                return False, f"the compile took longer than {timeout_s:.0f} s"
            if tick is not None:
                tick(elapsed)
            time.sleep(0.25)
        return job.result()
    finally:
        job.kill()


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


def load_compiled_step(sim, *, file: TextIO | None = sys.stderr, on_compile: Callable[[], None] | None = None,
                       load: Callable | None = None) -> float:
    """Load the compiled control step before a first trial; compile it first (in a child process,
    announced on ``file`` with progress, ``on_compile()`` called as it starts) when the cache does
    not hold it. ``load(sim)`` (default ``compiled_step.warm_up``) then loads it here. Returns the
    seconds it all took. A compile that fails in the child is a warning; the load then compiles
    here (and raises what a trial would)."""
    if load is None:
        from cc_viz.trial.compiled_step import warm_up as load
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
        load(sim)
        if file is not None:
            print(f"cc-viz: control kernels compiled in {time.monotonic() - t0:.1f} s (cached: later starts load "
                  "them in ~1 s)", file=file, flush=True)
    else:
        load(sim)
    return time.monotonic() - t0


def main(file: TextIO = sys.stderr) -> int:
    """``cc-viz --warmup``: compile the control kernels now (or say they are ready) and exit 0."""
    t0 = time.monotonic()
    cached = is_cached()
    begin()
    load_compiled_step(light_sim(), file=file)
    if cached:
        print(f"cc-viz: the control kernels were compiled already; loaded in {time.monotonic() - t0:.1f} s",
              file=file, flush=True)
    print("cc-viz: ready: the app and headless runs start without compiling", file=file, flush=True)
    return 0
