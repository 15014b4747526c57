"""Closed-loop speed and memory on the three_contacts task, beside bare MuJoCo physics, in one run.

    python benchmarks/bench_sim.py [--trials 5] [--trials-for-growth 100] [--no-app] [--app-low-poly] [--json FILE]

1. Closed loop, headless: ``trials`` trials of ``Experiment(load_task("three_contacts"))``
   (``run(1)`` each); real-time factor = simulated seconds / wall seconds (per-trial planning and
   record building included). Two untimed trials of another Experiment run first: a process's
   first control step loads the compiled kernels from numba's on-disk cache (~0.5 s once per
   process: start-up, not loop), and the second is the instrumented trial of 2 and 3.
2. Bare physics: ``mj_step`` alone on the same model, replaying the states (qpos, qvel, ctrl,
   warm start) the instrumented trial went through, so it meets the same contacts; only the
   ``mj_step`` calls are timed. After each closed-loop trial as many steps as it took: the two
   alternate, so a slow stretch of the shared machine hits both sides of their ratio.
   The closed loop runs as ``run()`` runs it: the compiled step (``kernels.run_steps``), which steps
   MuJoCo itself (mj_step1, the control, mj_step2); the instrumented trial is stepped one step a call.
3. Their ratio, and the step's cost beside the physics (closed-loop time per step minus mj_step's:
   the arm's terms, the forward model, both laws, detection, the record, Python between the compiled
   calls and planning) in units of a bare mj_step (``controller_vs_mj_step``; target <= 1).
   Parts 1-3 run pinned to one CPU (``pinned_cpu``): otherwise the scheduler may move the process
   between cores mid-run, and it loses its caches each time (both sides of the ratio alike; in
   four alternating runs pinned gave 0.266-0.275, unpinned 0.255-0.264).
4. Peak RSS after the first run, and RSS growth over ``--trials-for-growth`` more trials (0 skips).
   The Experiment keeps every TrialRecord with its time series, so part of the growth is by design;
   the size of those series is printed beside it.
5. The browser app (``--no-app`` skips this part), run as a user runs it: ``python app.py --port P``
   (the default high-poly meshes; ``--app-low-poly`` measures everything with ``--low-poly``).

   - ``app_startup_s``: wall time from ``Popen`` of ``python app.py`` until its port accepts a TCP
     connection. One launch warms the file cache first, then the median of
     :data:`STARTUP_LAUNCHES`. The port opens when viser starts, before the scene is built, so
     ``app_startup_ready_s`` (until the app has printed its "open http://..." line, i.e. the scene
     and GUI exist) is given beside it, and ``app_startup_low_poly_s`` for ``--low-poly``.
   - ``app_cpu_percent``: CPU time (utime + stime of all its threads, from ``/proc/<pid>/stat``)
     of the Python app process over :data:`APP_WINDOW_S` wall seconds, in percent of one core,
     while ONE headless Chromium (Playwright, the launch arguments of tests/browser/conftest.py,
     a 1280x720 page) watches a real-time (1x, the app's default) run of trials that the page
     itself started by clicking "Run trials" (5 trials, the GUI's default, so the window never
     runs out of trial). The window starts 1 s after the page shows the trial's clock ("t = ").
   - ``app_updates_per_s``: counted on the client side. Every websocket message the page receives
     (Playwright ``framereceived``) is one viser message window (zstd-compressed msgpack); it is
     decoded after the window and counted as one scene update if it carries a new pose
     (SetPosition/SetOrientation) of the Panda's hand node ``/robot/panda_hand``. The app sets
     every link's pose of one drawn frame inside one ``server.atomic()`` block, viser sends no
     window while such a block is open and keeps only the newest pose of a node, so this is the
     number of distinct robot poses the browser received per second (frames the app drew but
     viser coalesced away because the client lagged are not counted). "Received" is what Chromium's
     network layer got (Playwright reports it through the DevTools protocol), timestamped when this
     process sees the event; whether the page's JS then drew each one is not measured. (The app's
     own ``App.frames`` counter lives in the subprocess, so it is not used.) ``app_ws_messages_per_s``
     (all websocket messages, plots and GUI included) is given beside it, and ``app_sim_speed``:
     simulated seconds per wall second from the trial clock in the status lines the page received
     (below 1: the app did not keep real time, e.g. starved of CPU).
   The app saves every finished trial, as for a user, here into a temporary ``--out``.
   Targets (issue 7): start-up < 3 s; with one watching client at most 40 % of one core and at least
   25 scene updates/s. The machine's own load over the window (all cores, Chromium's software
   rendering included) is printed with it: on 2 cores Chromium competes with the app.

6. Sweeps (``--no-sweep`` skips this part): the wall time of :data:`SWEEP_RUNS` runs of
   three_contacts (:data:`SWEEP_TRIALS` trials each, seeds 0..7) through ``cc_viz.batch.runner`` (the
   sweeps' runner) with 1 and with 2 local worker processes (``sweep_1_worker_s``,
   ``sweep_2_workers_s``) and through a local Ray instance with 2 CPUs (``sweep_ray_s``; the
   instance is started before the clock starts, its start-up is ``ray_start_s``; skipped with a
   note if Ray is not installed). Likewise the local pool's fork server, which loads the framework
   once for every worker forked from it, is started before its clock (``pool_start_s``), and
   Ray's workers are warmed by ``start_ray``: these times are the runs on started workers, what a
   long sweep's runs cost. What a fresh sweep command pays, all start-up included, is
   ``sweep_cold_1_worker_s`` / ``sweep_cold_2_workers_s``: the same runs in a new Python process,
   from its launch to its exit (once each). The warm times are medians of :data:`SWEEP_REPEATS`
   (every one in ``*_runs_s``), 1 and 2 workers alternating, and then Ray alternating with the
   2-worker pool while the instance runs (``sweep_2_workers_beside_ray_s``), each of the two first
   in every other pair: ``ray_vs_pool`` is the median of those pairs' ratios, so a slow stretch of
   the shared machine hits both sides.

``fraction_of_bare`` = closed-loop RTF / bare-physics RTF of the same run (1 = the closed loop
costs nothing beyond the physics); ``closed_loop_vs_bare`` is its inverse.

The machine is shared: run it a few times and compare medians.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import resource
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))  # this checkout's cc_viz

import cc_viz.cli  # noqa: E402,F401 (first: one BLAS thread, as the command runs; see there)
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task

TASK = "three_contacts"
SWEEP_RUNS = 8
SWEEP_TRIALS = 3
SWEEP_REPEATS = 5  # each sweep timing is the median of this many, 1 and 2 workers (and Ray and pool) alternating
ROOT = pathlib.Path(__file__).resolve().parents[1]
#: Launches measured after the warm-up one; their median is app_startup_s.
STARTUP_LAUNCHES = 3
#: Wall seconds of the CPU / update-rate window.
APP_WINDOW_S = 10.0
APP_TIMEOUT_S = 90.0
#: As tests/browser/conftest.py launches Debian's Chromium (never a downloaded browser).
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
#: The node whose pose updates count as scene updates (see the module docstring).
UPDATE_NODE = "/robot/panda_hand"
POSE_MESSAGES = ("SetPositionMessage", "SetOrientationMessage")
#: The trial clock in the app's status line ("trial **3** · t = 4.20 s ...").
STATUS_CLOCK = re.compile(r"trial \*\*(\d+)\*\* · t = (\d+\.\d+) s")


def rss_mb() -> float:
    """Current resident set size [MB] (VmRSS)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def closed_loop(ex: Experiment, n_trials: int) -> tuple[float, float]:
    """(simulated seconds, wall seconds) of n_trials more trials."""
    n0 = len(ex.records)
    t0 = time.perf_counter()
    ex.run(n_trials)
    wall = time.perf_counter() - t0
    return sum(r.completion_time_s for r in ex.records[n0:]), wall


def instrumented_trial(ex: Experiment) -> dict[str, np.ndarray]:
    """One trial stepped one step a call, recording the physics state before each step (qpos, qvel,
    warm start) and the torques it applied (ctrl): what the bare physics replays."""
    states: dict[str, list] = {"qpos": [], "qvel": [], "ctrl": [], "warm": []}
    data = ex.sim.data
    trial = ex.new_trial()
    while True:
        before = [arr.copy() for arr in (data.qpos, data.qvel, data.qacc_warmstart)]
        if not trial.step():
            break
        for key, arr in zip(("qpos", "qvel", "warm"), before):
            states[key].append(arr)
        states["ctrl"].append(data.ctrl.copy())
    return {k: np.array(v) for k, v in states.items()}


def bare_physics(model: mujoco.MjModel, states: dict[str, np.ndarray], n_steps: int) -> float:
    """Wall seconds of n_steps mj_step calls, each from a recorded state (cycled)."""
    data = mujoco.MjData(model)
    n = len(states["qpos"])
    total = 0.0
    for i in range(n_steps):
        j = i % n
        data.qpos[:], data.qvel[:] = states["qpos"][j], states["qvel"][j]
        data.ctrl[:], data.qacc_warmstart[:] = states["ctrl"][j], states["warm"][j]
        t0 = time.perf_counter()
        mujoco.mj_step(model, data)
        total += time.perf_counter() - t0
    return total


def series_mb(records) -> float:
    return sum(a.nbytes for r in records for a in r.series.values()) / 2**20


# ---------------------------------------------------------------------- 5. the browser app
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class AppProcess:
    """``python app.py --port <free port>`` as a subprocess; times its start-up; stop() ends it."""

    def __init__(self, low_poly: bool, out: str):
        self.port = _free_port()
        cmd = [sys.executable, str(ROOT / "app.py"), "--port", str(self.port), "--out", out]
        cmd += ["--low-poly"] if low_poly else []
        self._ready = threading.Event()
        self.stdout: list[str] = []
        self.url_line = ""
        self.t_ready: float | None = None
        self.t0 = time.perf_counter()
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        threading.Thread(target=self._read, daemon=True).start()  # also keeps the pipe drained

    def _read(self) -> None:
        for line in self.proc.stdout:
            if self.t_ready is None and line.startswith("cc-viz: open http"):
                self.t_ready = time.perf_counter() - self.t0
                self.url_line = line
                self._ready.set()
            self.stdout.append(line)
        self._ready.set()  # exited

    def wait_port(self) -> float:
        """Seconds from launch until the port accepts a TCP connection."""
        while True:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return time.perf_counter() - self.t0
            except OSError:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"app exited with {self.proc.returncode}: {''.join(self.stdout)[-500:]}")
                if time.perf_counter() - self.t0 > APP_TIMEOUT_S:
                    raise RuntimeError("app port never opened")
                time.sleep(0.005)

    def wait_ready(self) -> float:
        """Seconds from launch until the app printed its URL (scene and GUI built)."""
        self._ready.wait(APP_TIMEOUT_S)
        if self.t_ready is None:
            raise RuntimeError(f"app printed no URL: {''.join(self.stdout)[-500:]}")
        if f":{self.port} " not in self.url_line:
            raise RuntimeError(f"app is not on port {self.port}: {self.url_line!r}")
        return self.t_ready

    def cpu_s(self) -> float:
        """utime + stime of the process (all threads) [s]."""
        with open(f"/proc/{self.proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self) -> None:
        """Ctrl-C (the app stops its threads and server), then kill if that takes over 10 s."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def app_startup(low_poly: bool, launches: int, out: str) -> tuple[list[float], list[float]]:
    """(port-open seconds, URL-printed seconds) of each launch after one warm-up launch."""
    port_s, ready_s = [], []
    for i in range(launches + 1):
        app = AppProcess(low_poly, out)
        try:
            t_port = app.wait_port()
            t_ready = app.wait_ready()
        finally:
            app.stop()
        if i > 0:  # launch 0 warms the file cache
            port_s.append(t_port)
            ready_s.append(t_ready)
    return port_s, ready_s


def _machine_busy_s() -> float:
    """Non-idle CPU seconds of the whole machine, all cores (/proc/stat)."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return (sum(v[:8]) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")


def _decode_window(payload: bytes) -> list[dict]:
    """The messages of one viser websocket message (see viser.infra._infra: zstd msgpack + buffers)."""
    import msgspec
    import zstandard

    size, n = int.from_bytes(payload[:8], "little"), int.from_bytes(payload[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(payload[16:16 + n], max_output_size=size)
    return msgspec.msgpack.decode(inner)["messages"]


def app_watched_trial(low_poly: bool, out: str) -> dict:
    """CPU use of the app process and scene updates/s at the page during a real-time run of trials."""
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise RuntimeError("Chromium not found (apt-get install chromium)")
    received: list[tuple[float, bytes | str]] = []
    app = AppProcess(low_poly, out)
    try:
        app.wait_ready()
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 720})
                page.on("websocket", lambda ws: ws.on(
                    "framereceived", lambda payload: received.append((time.monotonic(), payload))))
                page.goto(f"http://127.0.0.1:{app.port}")
                run = page.get_by_role("button", name="Run trials")  # the GUI's default: 5 trials
                run.click(timeout=APP_TIMEOUT_S * 1000)
                page.get_by_text(re.compile(r"t = \d+\.\d\d s")).first.wait_for(timeout=APP_TIMEOUT_S * 1000)
                page.wait_for_timeout(1000)
                t0, cpu0, busy0 = time.monotonic(), app.cpu_s(), _machine_busy_s()
                page.wait_for_timeout(APP_WINDOW_S * 1000)  # Playwright delivers the frames meanwhile
                t1, cpu1, busy1 = time.monotonic(), app.cpu_s(), _machine_busy_s()
                trial_text = page.get_by_text(re.compile(r"trial \d+")).first.inner_text()
            finally:
                browser.close()
    finally:
        app.stop()
    window = [(t, b) for t, b in received if t0 <= t < t1]
    updates, clock = 0, []  # clock: (received at, trial, trial time) from the status line
    for t, payload in window:
        if isinstance(payload, str):
            continue
        msgs = _decode_window(payload)
        updates += any(m["type"] in POSE_MESSAGES and m.get("name") == UPDATE_NODE for m in msgs)
        for m in msgs:
            if m["type"] != "GuiUpdateMessage":
                continue
            for value in m["updates"].values():  # a markdown's text travels as "_markdown"
                hit = STATUS_CLOCK.search(value) if isinstance(value, str) else None
                if hit:
                    clock.append((t, int(hit[1]), float(hit[2])))
    # Simulated seconds per wall second as the page saw it (1.0: the app kept real time).
    sim_s = sum(b[2] - a[2] for a, b in zip(clock, clock[1:]) if a[1] == b[1] and b[2] >= a[2])
    wall = t1 - t0
    return {
        "app_cpu_percent": 100.0 * (cpu1 - cpu0) / wall,
        "app_updates_per_s": updates / wall,
        "app_ws_messages_per_s": len(window) / wall,
        "app_machine_cpu_percent": 100.0 * (busy1 - busy0) / wall,
        "app_window_s": wall,
        "app_sim_speed": sim_s / (clock[-1][0] - clock[0][0]) if len(clock) > 1 else None,
        "app_status_at_end": " ".join(trial_text.split()),
    }


def app_measurements(low_poly: bool) -> dict:
    """Part 5. The app saves every finished trial (as for a user), here into a temporary --out."""
    with tempfile.TemporaryDirectory(prefix="bench_app_") as out:
        port_s, ready_s = app_startup(low_poly, STARTUP_LAUNCHES, out)
        res = {"app_startup_s": float(np.median(port_s)), "app_startup_ready_s": float(np.median(ready_s)),
               "app_startup_runs_s": port_s, "app_startup_ready_runs_s": ready_s, "app_low_poly": low_poly}
        if not low_poly:
            lp_port, lp_ready = app_startup(True, STARTUP_LAUNCHES, out)
            res["app_startup_low_poly_s"] = float(np.median(lp_port))
            res["app_startup_ready_low_poly_s"] = float(np.median(lp_ready))
        res.update(app_watched_trial(low_poly, out))
    return res


def sweep_times() -> dict:
    """Part 6: the same 8 runs with 1 and 2 local workers and through a local Ray instance."""
    from cc_viz.batch.runner import Run, run_many, start_pool, start_ray

    runs = [Run(task=TASK, trials=SWEEP_TRIALS, seed=s) for s in range(SWEEP_RUNS)]
    res: dict = {"sweep_runs": SWEEP_RUNS, "sweep_trials": SWEEP_TRIALS, "sweep_repeats": SWEEP_REPEATS,
                 "pool_start_s": start_pool()}

    def timed(name: str, **how) -> None:
        """One timing of the runs into ``<name>_runs_s``; its errors added to ``<name>_errors``."""
        t0 = time.perf_counter()
        out = run_many(runs, **how)
        res.setdefault(f"{name}_runs_s", []).append(time.perf_counter() - t0)
        res[f"{name}_errors"] = res.get(f"{name}_errors", 0) + sum("error" in o["runner"] for o in out)
        print(f"  ({name}_s = {res[f'{name}_runs_s'][-1]:.1f})", flush=True)

    def medians(*names: str) -> None:
        for name in names:
            res[f"{name}_s"] = float(np.median(res[f"{name}_runs_s"]))

    for _ in range(SWEEP_REPEATS):  # alternating: a slow stretch of the shared machine hits both
        # jobs=1 alone would run in this process, already warm: a pool of one is a fair comparison
        timed("sweep_1_worker", jobs=1, pool=True)
        timed("sweep_2_workers", jobs=2, pool=True)
    medians("sweep_1_worker", "sweep_2_workers")
    for key, jobs in (("sweep_cold_1_worker_s", 1), ("sweep_cold_2_workers_s", 2)):
        code = (f"from cc_viz.batch.runner import Run, run_many\nif __name__ == '__main__':\n"
                f"    out = run_many([Run(task={TASK!r}, trials={SWEEP_TRIALS}, seed=s) for s in range({SWEEP_RUNS})], "
                f"jobs={jobs}, pool=True)\n    assert not any('error' in o['runner'] for o in out)")
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        res[key] = time.perf_counter() - t0
        print(f"  ({key} = {res[key]:.1f})", flush=True)
    try:
        import ray
    except ImportError:
        res["sweep_ray_s"], res["sweep_ray_note"] = None, "ray not installed (pip install -e .[ray])"
        return res
    t0 = time.perf_counter()
    start_ray("local", jobs=2)
    res["ray_start_s"] = time.perf_counter() - t0
    try:
        for i in range(SWEEP_REPEATS):  # Ray and the pool alternating, both beside the running instance
            pair = [("sweep_ray", dict(ray_address="local")),  # joins the instance just started
                    ("sweep_2_workers_beside_ray", dict(jobs=2, pool=True))]
            for name, how in pair[::1 if i % 2 == 0 else -1]:  # each first in every other pair: what one
                timed(name, **how)                              # leaves running does not hit the other only
    finally:
        ray.shutdown()
    medians("sweep_ray", "sweep_2_workers_beside_ray")
    res["ray_vs_pool"] = float(np.median(np.divide(res["sweep_ray_runs_s"], res["sweep_2_workers_beside_ray_runs_s"])))
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=5, help="trials of the timed closed-loop run")
    ap.add_argument("--trials-for-growth", type=int, default=100, help="trials for the RSS growth (0: skip)")
    ap.add_argument("--no-app", action="store_true", help="skip part 5 (the browser app)")
    ap.add_argument("--app-low-poly", action="store_true", help="part 5 with python app.py --low-poly")
    ap.add_argument("--no-sweep", action="store_true", help="skip part 6 (8 runs: 1 and 2 workers, Ray)")
    ap.add_argument("--json", metavar="FILE", help="write the results as JSON")
    args = ap.parse_args()

    cpus = os.sched_getaffinity(0)
    pinned = max(cpus)
    os.sched_setaffinity(0, {pinned})  # parts 1-3 on one CPU (see the module docstring)
    warm = Experiment(load_task(TASK), controller="framework")
    warm.run(1)  # warm-up: the kernels' cache load
    states = instrumented_trial(warm)  # the states the bare physics replays
    ex = Experiment(load_task(TASK), controller="framework")
    dt = ex.sim.dt
    sim_s = wall_s = bare_s = 0.0
    n_steps = 0
    for _ in range(args.trials):  # trial by trial, each beside as many bare steps: a slow stretch hits both
        s, w = closed_loop(ex, 1)
        n = int(round(s / dt))
        sim_s, wall_s, n_steps = sim_s + s, wall_s + w, n_steps + n
        bare_s += bare_physics(ex.scene.model, states, n)
    os.sched_setaffinity(0, cpus)  # the app and the sweeps' workers inherit it
    statuses = [r.status for r in ex.records]
    rss_peak = peak_rss_mb()

    growth = None
    if args.trials_for_growth > 0:
        before, kept_before = rss_mb(), series_mb(ex.records)
        closed_loop(ex, args.trials_for_growth)
        growth = rss_mb() - before
        kept = series_mb(ex.records) - kept_before

    app_res, app_error = {}, None
    if not args.no_app:
        try:
            app_res = app_measurements(args.app_low_poly)
        except Exception as e:  # noqa: BLE001 - report it, keep parts 1-4
            app_error = f"{type(e).__name__}: {e}"

    sweep_res = {} if args.no_sweep else sweep_times()

    closed_rtf, bare_rtf = sim_s / wall_s, n_steps * dt / bare_s
    res = {
        "bare_physics_rtf": bare_rtf,
        "closed_loop_rtf": closed_rtf,
        "closed_loop_vs_bare": bare_rtf / closed_rtf,
        "fraction_of_bare": closed_rtf / bare_rtf,  # issue 26's target: >= 0.5
        # the step's cost beside the physics: all but mj_step (the arm's terms, the forward model,
        # both laws, detection, the record, Python between the compiled calls, planning)
        "controller_us": (wall_s - bare_s) / n_steps * 1e6,
        "controller_vs_mj_step": (wall_s - bare_s) / bare_s,
        "rss_peak_mb": rss_peak,
        "rss_growth_100_trials_mb": growth,
        "app_startup_s": app_res.get("app_startup_s"),
        "app_cpu_percent": app_res.get("app_cpu_percent"),
        "app_updates_per_s": app_res.get("app_updates_per_s"),
        # context for the numbers above
        "task": TASK, "trials": args.trials, "steps": n_steps, "trials_for_growth": args.trials_for_growth,
        "pinned_cpu": pinned,
        "closed_loop_step_us": wall_s / n_steps * 1e6, "mj_step_us": bare_s / n_steps * 1e6,
        **{k: v for k, v in app_res.items() if k not in ("app_startup_s", "app_cpu_percent", "app_updates_per_s")},
        "app_error": app_error,
        **sweep_res,
    }

    print(f"{TASK}: {args.trials} trials, {n_steps} steps ({sim_s:.1f} s simulated), statuses {sorted(set(statuses))}")
    print(f"  bare physics (mj_step only)   RTF {bare_rtf:8.1f}   {res['mj_step_us']:7.1f} us/step")
    print(f"  closed loop, headless         RTF {closed_rtf:8.1f}   {res['closed_loop_step_us']:7.1f} us/step")
    print(f"  closed loop is {res['closed_loop_vs_bare']:.1f}x slower than bare physics "
          f"(fraction of bare: {res['fraction_of_bare']:.3f}, target >= 0.5)")
    print(f"  the step beside the physics (terms, forward model, both laws, detection, record, planning): "
          f"{res['controller_us']:.1f} us/step, {res['controller_vs_mj_step']:.2f}x a bare mj_step (target <= 1)")
    print(f"  peak RSS after {args.trials} trials: {rss_peak:.1f} MB")
    if growth is None:
        print("  RSS growth: skipped (--trials-for-growth 0)")
    else:
        print(f"  RSS growth over {args.trials_for_growth} more trials: {growth:.1f} MB "
              f"(the kept TrialRecords' time series: {kept:.1f} MB)")
    if args.no_app:
        print("  app start-up, CPU use, updates/s: skipped (--no-app)")
    elif app_error:
        print(f"  app start-up, CPU use, updates/s: failed ({app_error})")
    else:
        a = app_res
        meshes = "--low-poly" if a["app_low_poly"] else "default meshes"
        runs = ", ".join(f"{x:.2f}" for x in a["app_startup_runs_s"])
        print(f"  app start-up (python app.py, {meshes}): port open {a['app_startup_s']:.2f} s (median of {runs}), "
              f"URL printed {a['app_startup_ready_s']:.2f} s   [target < 3 s]")
        if "app_startup_low_poly_s" in a:
            print(f"  app start-up with --low-poly: port open {a['app_startup_low_poly_s']:.2f} s, "
                  f"URL printed {a['app_startup_ready_low_poly_s']:.2f} s")
        print(f"  app, real-time trial, 1 headless Chromium watching ({a['app_window_s']:.1f} s): "
              f"Python process CPU {a['app_cpu_percent']:.1f} % of one core   [target <= 40 %]")
        print(f"  app scene updates delivered to the page: {a['app_updates_per_s']:.1f} /s   [target >= 25] "
              f"({a['app_ws_messages_per_s']:.1f} websocket messages/s in all)")
        speed = "n/a" if a["app_sim_speed"] is None else f"{a['app_sim_speed']:.2f}"
        print(f"  simulated s per wall s over that window, from the status lines the page got: {speed} (1x asked)")
        print(f"  machine during that window: {a['app_machine_cpu_percent']:.0f} % busy of "
              f"{100 * (os.cpu_count() or 1)} % ({os.cpu_count()} cores; Chromium renders in software); "
              f"page showed: {a['app_status_at_end']}")
    if args.no_sweep:
        print("  sweep of 8 runs: skipped (--no-sweep)")
    else:
        r = sweep_res
        ray_s = "n/a (" + r.get("sweep_ray_note", "") + ")" if r.get("sweep_ray_s") is None else \
            (f"{r['sweep_ray_s']:.1f} s, {100 * (r['ray_vs_pool'] - 1):+.0f} % against the pool alternating with it "
             f"(median of the pairs; target within 15 %; + {r['ray_start_s']:.1f} s to start the instance)")
        print(f"  sweep, {SWEEP_RUNS} runs x {SWEEP_TRIALS} trials of {TASK}, medians of {SWEEP_REPEATS}: "
              f"1 worker {r['sweep_1_worker_s']:.1f} s, "
              f"2 workers {r['sweep_2_workers_s']:.1f} s ({r['sweep_1_worker_s'] / r['sweep_2_workers_s']:.2f}x; "
              f"target >= 1.7) on started workers (the pool's start: {r['pool_start_s']:.1f} s), "
              f"local Ray (2 CPUs) {ray_s}")
        print(f"  the same as a fresh command, start-up included: 1 worker {r['sweep_cold_1_worker_s']:.1f} s, "
              f"2 workers {r['sweep_cold_2_workers_s']:.1f} s "
              f"({r['sweep_cold_1_worker_s'] / r['sweep_cold_2_workers_s']:.2f}x)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
