"""The first start (cc_viz.batch.warmup): a compile is announced with progress and runs in a child
process; a cached step is loaded without a word; ``--warmup`` compiles and exits."""

import io
import os
import pathlib
import subprocess
import sys

from cc_viz.batch import warmup

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_a_compile_is_announced_with_progress_in_a_log_and_then_loaded(monkeypatch):
    calls = []
    monkeypatch.setattr(warmup, "is_cached", lambda: False)

    def child(tick, timeout_s=600.0):
        for s in (0.5, 9.0, 10.5, 21.0):  # seconds since the compile started
            tick(s)
        calls.append("child")
        return True, ""
    monkeypatch.setattr(warmup, "compile_in_child", child)
    out = io.StringIO()
    warmup.load_compiled_step("sim", file=out, on_compile=lambda: calls.append("on_compile"),
                              load=lambda sim: calls.append(("load", sim)))
    assert calls == ["on_compile", "child", ("load", "sim")]  # compiled elsewhere, then loaded here
    lines = out.getvalue().splitlines()
    assert lines[0] == "cc-viz: compiling the control kernels, first start only, ~20 s ..."
    assert lines[1:3] == ["cc-viz: ... still compiling (10 s)", "cc-viz: ... still compiling (21 s)"]
    assert lines[3].startswith("cc-viz: control kernels compiled in ") and len(lines) == 4


def test_a_cached_step_is_loaded_here_without_a_word(monkeypatch):
    monkeypatch.setattr(warmup, "is_cached", lambda: True)
    monkeypatch.setattr(warmup, "compile_in_child", lambda *a, **k: (_ for _ in ()).throw(AssertionError("child")))
    out, loaded = io.StringIO(), []
    warmup.load_compiled_step(1, file=out, on_compile=lambda: loaded.append("no"), load=lambda s: loaded.append(1))
    assert loaded == [1] and out.getvalue() == ""


def test_a_failed_child_is_one_warning_and_the_step_compiles_here(monkeypatch):
    monkeypatch.setattr(warmup, "is_cached", lambda: False)
    monkeypatch.setattr(warmup, "compile_in_child", lambda tick: (False, "Traceback ...\nOSError: read-only\n"))
    out, loaded = io.StringIO(), []
    warmup.load_compiled_step(1, file=out, load=lambda s: loaded.append(1))
    assert loaded == [1]
    assert "cc-viz: warning: compiling in a child process failed (OSError: read-only); compiling here" in out.getvalue()


def test_on_a_terminal_the_compile_is_a_bar_with_elapsed_time_and_eta(monkeypatch):
    class Tty(io.StringIO):
        def isatty(self):
            return True
    monkeypatch.setattr(warmup, "is_cached", lambda: False)
    monkeypatch.setattr(warmup, "compile_in_child", lambda tick: (tick(5.2), tick(30.0), (True, ""))[-1])
    out = Tty()
    warmup.load_compiled_step(1, file=out, load=lambda s: None)
    text = out.getvalue()
    assert "cc-viz: compiling the control kernels, first start only, ~20 s" in text
    assert "19/20" not in text and "[00:" in text and "<" in text  # tqdm's elapsed<remaining
    assert "still compiling" not in text  # no log lines on a terminal


def test_is_cached_reads_numbas_index_of_the_step():
    # After this process has loaded the step (by any test before, or now), its cache holds it.
    from cc_viz.learning.experiment import Experiment
    from cc_viz.task.load import load_task
    from cc_viz.trial.compiled_step import warm_up

    ex = Experiment(load_task("approach"))
    warm_up(ex.sim)
    assert warmup.is_cached() is True


def test_is_cached_is_false_for_an_empty_cache_directory(tmp_path):
    # NUMBA_CACHE_DIR takes precedence over the cache beside the module: an empty one holds nothing.
    code = "from cc_viz.batch import warmup; print(warmup.is_cached())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT,
                         env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path)))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_the_warmup_command_says_ready_and_exits_0():
    out = subprocess.run([sys.executable, "app.py", "--warmup"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stderr.strip().splitlines()[-1] == "cc-viz: ready: the app and headless runs start without compiling"
    assert out.stdout == ""


def _callees(tree) -> tuple[dict, set]:
    """kernels' call graph by name, and the names of the inlined functions (never compiled alone)."""
    import ast

    fns = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    calls = {name: {c.func.id for c in ast.walk(fn) if isinstance(c, ast.Call) and isinstance(c.func, ast.Name)
                    and c.func.id in fns} for name, fn in fns.items()}
    inlined = {name for name, fn in fns.items() if any(getattr(d, "id", None) == "_inlined" for d in fn.decorator_list)}
    return calls, inlined


def _closure(calls, roots) -> set:
    seen, todo = set(roots), list(roots)
    while todo:
        for g in calls[todo.pop()] - seen:
            seen.add(g)
            todo.append(g)
    return seen


def test_the_two_compile_groups_share_no_compiled_function_and_cover_the_step():
    # Two processes writing one function's cache files at once could mix them: the groups compiled
    # in parallel must not reach a common function that is compiled on its own (not inlined).
    import ast

    calls, inlined = _callees(ast.parse((ROOT / "cc_viz/control/kernels.py").read_text()))
    first, second = (_closure(calls, g) - inlined for g in warmup.GROUPS)
    assert first and second and not first & second, first & second
    assert {"_mv", "_dot", "_copy"} <= inlined  # used by both groups
    big = {"control", "arm_terms", "detect_step"}  # the step's costly callees are compiled in the groups
    assert big <= first | second and calls["run_steps"] - inlined - first - second <= {"ramp_value", "_past"}


def test_the_step_links_the_groups_from_the_cache_without_compiling_them_again(tmp_path):
    # The types the groups are compiled for are the ones run_steps passes: after group 1 in one
    # process, the process compiling group 0 and the step finds group 1's functions in the cache.
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    done = subprocess.run([sys.executable, "-c", "from cc_viz.batch import warmup; warmup.compile_here(1)"],
                          capture_output=True, text=True, timeout=600, cwd=ROOT, env=env)
    assert done.returncode == 0, done.stderr
    code = ("import sys, io; sys.stdin = io.StringIO('\\n')\n"
            "from cc_viz.batch import warmup; from cc_viz.control import kernels\n"
            "warmup.compile_here(0)\n"
            "print([(len(getattr(kernels, n).stats.cache_hits), len(getattr(kernels, n).stats.cache_misses))"
            " for n in warmup.GROUPS[1]])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=ROOT, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str([(1, 0)] * len(warmup.GROUPS[1]))


def test_the_compiles_light_simulator_gives_a_trials_argument_types():
    # The children build run_steps' arguments from warmup.light_sim (few imports); a trial passes
    # its task's simulator: the same types, or the trial would compile the step again.
    from numba import typeof

    from cc_viz.learning.experiment import Experiment
    from cc_viz.task.load import load_task
    from cc_viz.trial.compiled_step import step_arguments

    light, task = (step_arguments(s) for s in (warmup.light_sim(), Experiment(load_task("ramp")).sim))
    assert [typeof(a) for a in light] == [typeof(a) for a in task]


def test_a_begun_compile_is_waited_for_and_not_started_twice(monkeypatch):
    started = []

    class Job:
        t0 = warmup.time.monotonic()

        def __init__(self):
            started.append(self)
            self.polls = 0

        def poll(self):
            self.polls += 1
            return self.polls > 2

        def result(self):
            return True, ""

        def kill(self):
            started.append("killed")
    monkeypatch.setattr(warmup, "_Compile", Job)
    monkeypatch.setattr(warmup, "is_cached", lambda: False)
    monkeypatch.setattr(warmup, "_running", None)
    monkeypatch.setattr(warmup.atexit, "register", lambda f: None)
    warmup.begin()
    warmup.begin()  # a second call joins the first
    assert len(started) == 1
    ticks = []
    assert warmup.compile_in_child(ticks.append) == (True, "")
    assert len(started) == 2 and started[1] == "killed" and len(ticks) == 2 and warmup._running is None
