"""An interactive session: one Experiment stepped by one simulation thread, steered by commands.

The browser app (``cc_viz.viz``) is a thin client of this module, which imports no viser:

- Any thread may call the public ``run``/``pause``/``set_*``/... methods. Each validates its input
  at once (raising :class:`Refused` with a message and changing nothing), then posts a command to
  ONE queue. The simulation thread applies commands in the order they were posted, always between
  two control steps, so several clients steering at once see one consistent history.
- Edits that would change a running trial's plan (task parameters, controller, task choice,
  reset of learning) are kept and applied when the current trial ends; the method's return value
  says so. Speed, pause and step apply at once; "reset robot" aborts the running trial.
- The simulation thread publishes an immutable :class:`Snapshot` (robot pose, live trial series,
  beliefs, results) at most every ``publish_period_s``; readers never touch MuJoCo state.
- Time is simulation time: pacing (``speed``) only decides how long the thread sleeps between
  batches of steps, so a given seed gives the same numbers at any speed, paused or not.
- A trial that diverges or raises is reported (a ``Notice``, logged), the robot is reset, learning
  from earlier trials is kept, and the thread keeps serving.
- With ``out``, every finished trial rewrites state.json, summary.json and trials.csv (atomically,
  on the simulation thread) in the loaded task's own directory ``out/<task label>/``; a directory
  that already holds a state.json is never reused (``<label>-2``, ``-3``, ... instead), except the
  one given to ``resume``, which the session continues and keeps saving to.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import pathlib
import queue
import re
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from cc_viz import prediction, rundir, scene as scene_mod
from cc_viz.experiment import Experiment, Learned, learns_from
from cc_viz.forward_model import ForwardModel
from cc_viz.task import Task, TaskError, builtin_tasks, load_task, task_from_dict
from cc_viz.trial import CONTROLLERS, PHASE_NAMES, Trial, TrialRecord

log = logging.getLogger(__name__)

#: Simulation speed factors a client may choose; math.inf runs as fast as the CPU allows.
SPEEDS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, math.inf)
#: Control steps one "step" command advances a paused trial (25 ms at 1 kHz).
STEP_STEPS = 25
#: Bounds of the "number of trials" of one run.
MAX_TRIALS = 200
#: Confidence of the anticipated region: strictly inside (0, 1); the GUI offers this range.
CONFIDENCE_RANGE = (0.5, 0.9999)
#: Bounds the GUI accepts for a contact's initial std [m], target force [N] and beta [m/s per N];
#: task files accept any positive value, these keep a person from typing a nonsense magnitude.
STD_RANGE_M = (1e-4, 0.5)
FORCE_RANGE_N = (0.5, 100.0)
BETA_RANGE = (1e-5, 0.1)
_MAX_BATCH = 200  # steps per batch at most, so commands are never more than ~50 ms late
#: Applied commands remembered in :attr:`Session.applied_log`.
APPLIED_LOG_LEN = 10_000


class Refused(ValueError):
    """A command with an invalid value; nothing was changed. ``str()`` says why."""


@dataclass(frozen=True)
class Notice:
    """A message for every client (and the log). level: "info" | "warning" | "error"."""

    seq: int
    level: str
    title: str
    body: str


@dataclass(frozen=True)
class TrialView:
    """The trial being run, as readers may see it.

    ``series`` are the trial's own preallocated arrays; entries ``[:k]`` are final (the thread
    only writes at index >= k), so reading them from another thread is safe.
    """

    index: int                    # 1-based trial number in this experiment
    t: float                      # simulated time into the trial [s]
    k: int                        # number of recorded steps
    series: dict[str, np.ndarray]
    phase: str
    alpha: float
    detected: dict[str, np.ndarray]   # contact name -> true end-effector position at contact [m]


@dataclass(frozen=True)
class Row:
    """One finished trial, for the results table and the across-trials plots."""

    index: int
    status: str
    controller: str
    completion_time_s: float
    transition_time_s: float
    tracking_error_m: float
    peak_force_n: float
    contacts: tuple[dict, ...]    # per contact: name, detected, impact_force_n, target_force_n,
                                  # approach_velocity_mps, belief_std_m (max axis), prediction_error_m


@dataclass(frozen=True)
class Snapshot:
    """Everything a viewer draws, copied by the simulation thread (never mutated afterwards)."""

    seq: int
    task_gen: int                 # changes when another task is loaded (rebuild the 3-D scene)
    params_gen: int               # changes when the task's parameters or the beliefs change
    task_label: str
    task: Task                    # the accepted task (pending edits included)
    lam: float                    # lambda of the accepted confidence
    beliefs: dict[str, prediction.Belief]   # the beliefs the next (or current) trial plans with
    true_points: dict[str, np.ndarray]      # contact -> (K, 3) true contact positions so far [m]
    approach_velocity: dict[str, float]     # contact -> approach velocity of the next trial [m/s]
    xpos: np.ndarray              # (nbody, 3) body positions, world frame [m]
    xquat: np.ndarray             # (nbody, 4) body orientations, wxyz
    trial: TrialView | None       # the trial being run
    last_trial: TrialView | None  # the last finished trial (its recorded series, complete)
    scene: scene_mod.Scene        # the compiled scene of the loaded task (read-only)
    rows: tuple[Row, ...]
    controller: str
    paused: bool
    speed: float
    run_done: int                 # trials finished in the current run
    run_total: int                # trials in the current run (0: no run)
    pending: tuple[str, ...]      # what will apply when the current trial ends
    sim_rate: float               # simulated s per wall s of stepping (how fast the CPU could go)
    applied: int                  # commands applied so far (compare with Session.posted)
    sim_time_s: float             # simulated time stepped since the session started, all trials [s]
    save_dir: pathlib.Path | None  # where finished trials are saved (None: not saved)


@dataclass(frozen=True)
class Applied:
    """One applied command: ``seq`` is its place in the queue (1, 2, ...), ``origin`` the name of
    the thread that posted it. A deferred edit counts as applied when it is queued for the trial's
    end (it then runs in the same order)."""

    seq: int
    kind: str
    arg: Any
    origin: str


def task_choices(extra: str | pathlib.Path | None = None) -> dict[str, pathlib.Path]:
    """Label -> task file of every task a client may choose: scenes/*.toml, plus ``extra`` (the
    command line's --task when it is a path). Clients choose by label only, never by path."""
    out = {name: scene_mod.SCENES_DIR / f"{name}.toml" for name in builtin_tasks()}
    if extra is not None and str(extra) not in out:
        p = pathlib.Path(extra)
        if p.suffix == ".toml" or p.is_file():
            out[p.name if p.name not in out else str(p)] = p.resolve()
    return out


def _finite_vector(value: Any, n: int, what: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise Refused(f"{what} must be {n} numbers, got {value!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise Refused(f"{what} must be {n} finite numbers, got {value!r}")
    return v


def _finite_in(value: Any, lo: float, hi: float, what: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise Refused(f"{what} must be a number, got {value!r}") from None
    if not (math.isfinite(x) and lo <= x <= hi):
        raise Refused(f"{what} must be a finite number in [{lo:g}, {hi:g}], got {value!r}")
    return x


class Session:
    """The app's model: an Experiment, its simulation thread and its command queue.

    Args:
        task: a label of ``choices`` (or a built-in name / task file path, which is added).
        controller: "framework" | "reactive" | "cautious".
        seed: overrides the task files' seed (sensor noise) when given.
        speed: initial speed factor (one of :data:`SPEEDS`).
        choices: label -> task file a client may choose (default :func:`task_choices`).
        publish_period_s: least wall time between two snapshots during a trial [s].
        out: base directory of the autosave (None: nothing is saved).
        resume: a run directory to continue (its task, learning and trials; saved there again).
            ``task`` (None: any), ``controller`` and ``seed`` must then agree with the saved run.
    """

    def __init__(self, task: str | None = "three_contacts", controller: str = "framework", seed: int | None = None,
                 speed: float = 1.0, choices: dict[str, pathlib.Path] | None = None,
                 publish_period_s: float = 1 / 60, out: pathlib.Path | None = None,
                 resume: pathlib.Path | None = None):
        if controller not in CONTROLLERS:
            raise Refused(f"controller must be one of {CONTROLLERS}, got {controller!r}")
        if speed not in SPEEDS:
            raise Refused(f"speed must be one of {SPEEDS}, got {speed!r}")
        resumed, state = None, {}
        if resume is not None:
            try:
                resumed, state = rundir.load_run(pathlib.Path(resume), task, controller, seed)
            except (ValueError, TaskError) as e:
                raise Refused(str(e)) from None
            task, controller = resumed.task.name, resumed.controller
        task = task or "three_contacts"
        self._fixed_tasks: dict[str, Task] = {}  # labels without a task file: the resumed task
        self.choices = dict(choices) if choices is not None else task_choices(None if resumed else task)
        if resumed is not None:
            if task not in self.choices:
                self.choices[task] = pathlib.Path(resume) / rundir.STATE_FILE
                self._fixed_tasks[task] = resumed.task
        elif task not in self.choices:
            self.choices.update(task_choices(task))
            label = next((k for k, p in self.choices.items() if k == task or str(p) == str(pathlib.Path(task).resolve())),
                         None)
            if label is None:
                raise Refused(f"unknown task {task!r}; choose one of {sorted(self.choices)}")
            task = label
        self.seed = seed
        self.publish_period_s = publish_period_s
        self._queue: queue.Queue = queue.Queue()
        self._post_lock = threading.Lock()     # validation + enqueue are one atomic step
        self._state_lock = threading.RLock()   # held by the sim thread while it changes records/learning
        self._snap_lock = threading.Lock()
        self._notices: deque[Notice] = deque(maxlen=200)
        self._notice_seq = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._count_lock = threading.Lock()
        #: Every applied command, oldest first (the last APPLIED_LOG_LEN); for tests and debugging.
        self.applied_log: deque[Applied] = deque(maxlen=APPLIED_LOG_LEN)
        self.out = pathlib.Path(out) if out is not None else None

        # State owned by the simulation thread (read by others only through snapshots).
        self._label = task
        self.experiment = resumed if resumed is not None else self._make_experiment(self._load(task))
        self._save_dir = pathlib.Path(resume) if resumed is not None else self._free_dir(task)
        self._task_gen = 0
        self._params_gen = 0
        self._rows: list[Row] = [_row(t, self.experiment.controller) for t in self.experiment.trials]
        self._trial: Trial | None = None
        self._trial_index = len(self.experiment.trials)
        # Trials before this index predate a "reset learning" (kept in state.json for resuming).
        self._learn_from = int(state.get("app", {}).get("learn_from", 0))
        self._sim_time = 0.0
        self._paused = False
        self._step_budget = 0
        self._speed = speed
        self._run_total = 0
        self._run_done = 0
        self._pending: list[tuple[str, Callable[[], None]]] = []
        self._anchor: tuple[float, float] | None = None   # (wall time, trial time) pacing origin
        self._rate = 0.0
        self._snap: Snapshot | None = None
        self._last_view: TrialView | None = None
        self._posted = 0                       # commands posted / applied (wait_idle compares them)
        self._applied = 0
        self._task_posts = 0                   # task switches posted / applied
        self._task_applied = 0
        self._snap_seq = 0
        self._last_publish = 0.0
        # What validation sees: the accepted task and controller including edits still queued.
        self._accepted_task = self.experiment.task
        self._accepted_controller = controller
        self.experiment.controller = controller
        self._publish(force=True)

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "Session":
        """Start the simulation thread (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="cc-viz-sim", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the simulation thread. The current trial is dropped; if a run was in progress the
        saved state (the last finished trial's) is marked as interrupted."""
        self._stop.set()
        self._queue.put((0, "noop", None, ""))
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                return  # never write state a running thread may still change
            self._thread = None
            if self._trial is not None or self._run_done < self._run_total:
                self.experiment.discard_trial()  # its online learning is not saved
                self._trial = None
                self._save(interrupted=True)

    # ------------------------------------------------------------------ reading
    def snapshot(self) -> Snapshot:
        with self._snap_lock:
            return self._snap

    def notices_since(self, seq: int) -> list[Notice]:
        """Notices with a sequence number greater than ``seq``, oldest first."""
        with self._snap_lock:
            return [n for n in self._notices if n.seq > seq]

    @property
    def accepted_task(self) -> Task:
        """The task as edited by every command accepted so far (some may still be queued)."""
        return self._accepted_task

    @property
    def posted(self) -> int:
        """Commands posted so far."""
        return self._posted

    def wait_idle(self, timeout_s: float) -> bool:
        """Block until every command posted so far was applied, no trial runs and no run is left
        (polls snapshots; for tests and scripts). False on timeout."""
        target = self._posted
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            s = self.snapshot()
            if s.applied >= target and s.trial is None and s.run_done >= s.run_total:
                return True
            time.sleep(0.01)
        return False

    def wait_until(self, predicate: Callable[[Snapshot], bool], timeout_s: float) -> bool:
        """Poll snapshots until ``predicate(snapshot)`` holds (True) or the timeout passes (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate(self.snapshot()):
                return True
            time.sleep(0.01)
        return False

    def export(self) -> tuple[str, str]:
        """(summary.json, trials.csv) of the experiment so far, as text."""
        with self._state_lock:
            return self.experiment.summary_json(), self.experiment.trials_csv()

    def preview_belief(self, name: str, guess_m: Any) -> prediction.Belief:
        """The belief contact ``name`` would have with its initial guess at ``guess_m``: the new
        prior updated with this experiment's measurements of it (what releasing a drag gives)."""
        guess = _finite_vector(guess_m, 3, "guess_m")
        with self._state_lock:
            c = self._accepted_task.contact(name)
            c = dataclasses.replace(c, guess_m=tuple(guess))
            return self._replayed_filter(c).belief

    # ------------------------------------------------------------------ commands (any thread)
    def run(self, n: Any = 1) -> str:
        """Run ``n`` trials in a row (learning between them)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer, float)) or not float(n).is_integer():
            raise Refused(f"number of trials must be a whole number, got {n!r}")
        n = int(n)
        if not 1 <= n <= MAX_TRIALS:
            raise Refused(f"number of trials must be in [1, {MAX_TRIALS}], got {n}")
        with self._post_lock:
            snap = self.snapshot()
            if snap.run_total and snap.run_done < snap.run_total or snap.trial is not None:
                raise Refused("a run is in progress: wait for it, or press Reset robot to stop it")
            self._post("run", n)
        return f"running {n} trial{'s' * (n != 1)}"

    def pause(self, paused: bool = True) -> str:
        self._post("pause", bool(paused))
        return "paused" if paused else "resumed"

    def step(self) -> str:
        """Advance a paused trial by STEP_STEPS control steps (starts a paused trial when idle)."""
        self._post("step", None)
        return f"stepping {STEP_STEPS} ms"

    def set_speed(self, speed: Any) -> str:
        try:
            s = float(speed)
        except (TypeError, ValueError):
            raise Refused(f"speed must be one of {SPEEDS}, got {speed!r}") from None
        if s not in SPEEDS:
            raise Refused(f"speed must be one of {', '.join(_speed_label(x) for x in SPEEDS)}, got {speed!r}")
        self._post("speed", s)
        return f"speed {_speed_label(s)}"

    def reset_robot(self) -> str:
        """Abort the running trial (it is not learned from) and put the robot at its start."""
        self._post("reset_robot", None)
        return "robot reset"

    def reset_learning(self) -> str:
        """Beliefs, approach velocities and the forward model back to the task's initial guesses."""
        with self._post_lock:
            return self._post_deferrable("reset_learning", None, "learning reset")

    def set_controller(self, name: Any) -> str:
        if name not in CONTROLLERS:
            raise Refused(f"controller must be one of {CONTROLLERS}, got {name!r}")
        with self._post_lock:
            self._accepted_controller = name
            return self._post_deferrable("controller", name, f"controller {name}")

    def select_task(self, label: Any) -> str:
        """Load another task (by its label in ``choices`` only): a new experiment on its scene."""
        if not isinstance(label, str) or label not in self.choices:
            raise Refused(f"unknown task {label!r}; choose one of {sorted(self.choices)}")
        task = self._load(label)
        with self._post_lock:
            self._accepted_task = task
            self._task_posts += 1
            return self._post_deferrable("task", (label, task), f"task {label}")

    def set_confidence(self, confidence: Any) -> str:
        c = _finite_in(confidence, *CONFIDENCE_RANGE, "confidence")
        with self._post_lock:
            d = self._accepted_task.to_dict()
            d["controller"]["confidence"] = c
            return self._accept_edit(d, f"confidence {c:g} (lambda {prediction.confidence_to_lambda(c):.3f})")

    def set_contact(self, name: Any, *, guess_m: Any = None, std_m: Any = None, target_force_n: Any = None,
                    beta: Any = None) -> str:
        """Edit one expected contact's initial guess [m], initial std [m] (3 axes), target force [N]
        or learning rate beta [m/s per N]. A new guess or std restarts that contact's belief from
        the new prior, updated again with the measurements made so far."""
        with self._post_lock:
            d = self._accepted_task.to_dict()
            idx = [i for i, c in enumerate(d["contact"]) if c["name"] == name]
            if not idx:
                raise Refused(f"no contact {name!r}; the task has {[c['name'] for c in d['contact']]}")
            c = d["contact"][idx[0]]
            what = []
            if guess_m is not None:
                c["guess_m"] = _finite_vector(guess_m, 3, f"{name}: initial guess").tolist()
                what.append("guess")
            if std_m is not None:
                std = _finite_vector(std_m, 3, f"{name}: initial std")
                lo, hi = STD_RANGE_M
                if not np.all((std >= lo) & (std <= hi)):
                    raise Refused(f"{name}: initial std must be 3 numbers in [{lo:g}, {hi:g}] m, got {std.tolist()}")
                c.pop("cov_m2", None)
                c["std_m"] = std.tolist()
                what.append("std")
            if target_force_n is not None:
                c["target_force_n"] = _finite_in(target_force_n, *FORCE_RANGE_N, f"{name}: target force [N]")
                what.append("target force")
            if beta is not None:
                c["beta"] = _finite_in(beta, *BETA_RANGE, f"{name}: beta")
                what.append("beta")
            return self._accept_edit(d, f"{name}: {', '.join(what) or 'nothing'} set")

    def _accept_edit(self, d: dict, what: str) -> str:
        try:
            task = task_from_dict(d, self._accepted_task.source)
        except TaskError as e:
            raise Refused(str(e)) from None
        if task == self._accepted_task:
            return "unchanged"
        self._accepted_task = task
        return self._post_deferrable("edit", task, what)

    def _post_deferrable(self, kind: str, arg: Any, what: str) -> str:
        self._post(kind, arg)
        snap = self.snapshot()
        if snap.trial is not None:
            return f"{what}: applies when trial {snap.trial.index} ends"
        return what

    def _post(self, kind: str, arg: Any) -> None:
        with self._count_lock:
            self._posted += 1
            self._queue.put((self._posted, kind, arg, threading.current_thread().name))

    # ------------------------------------------------------------------ helpers
    def _load(self, label: str) -> Task:
        if label in self._fixed_tasks:
            return self._fixed_tasks[label]
        try:
            task = load_task(self.choices[label])
            if self.seed is not None:
                d = task.to_dict()
                d["seed"] = int(self.seed)
                task = task_from_dict(d, task.source)
        except TaskError as e:
            raise Refused(str(e)) from None
        return task

    def _make_experiment(self, task: Task) -> Experiment:
        try:
            return Experiment(task, "framework")
        except ValueError as e:  # e.g. a start position out of reach
            raise Refused(str(e)) from None

    def _notify(self, level: str, title: str, body: str = "") -> None:
        getattr(log, {"info": "info", "warning": "warning"}.get(level, "error"))("%s: %s", title, body)
        with self._snap_lock:
            self._notice_seq += 1
            self._notices.append(Notice(self._notice_seq, level, title, body))

    def _replayed_filter(self, c) -> prediction.ContactFilter:
        """A filter from contact c's prior, updated with every framework measurement since the
        last reset of learning (the same updates ``Experiment.learn`` made, resumed trials too)."""
        f = c.make_filter()
        ex = self.experiment
        for t in ex.trials[self._learn_from:]:
            if t.get("controller", ex.controller) != "framework" or not learns_from(t["status"]):
                continue
            for res in t["contacts"]:
                if res["name"] == c.name and res["detected"]:
                    f.update(np.array(res["measured_position_m"]))
        return f

    def _free_dir(self, label: str) -> pathlib.Path | None:
        """The first of out/<label>, out/<label>-2, ... without a state.json (never overwrite a run)."""
        if self.out is None:
            return None
        name = re.sub(r"[^\w.-]", "_", label)
        for i in range(1, 10_000):
            d = self.out / (name if i == 1 else f"{name}-{i}")
            try:
                if not (d / rundir.STATE_FILE).exists():
                    return d
            except OSError:  # unreadable: saving there will fail and say so
                return d
        raise Refused(f"{self.out}: no free directory for task {label!r}")

    def _save(self, interrupted: bool = False) -> None:
        """Rewrite the run directory (sim thread, after learning). A failure is reported, never raised."""
        if self._save_dir is None:
            return
        ex = self.experiment
        requested = len(ex.trials) + max(self._run_total - self._run_done, 0)
        try:
            self._save_dir.mkdir(parents=True, exist_ok=True)
            rundir.write_run(ex, self._save_dir, requested, interrupted=interrupted,
                             extra={"app": {"learn_from": self._learn_from}})
        except Exception as e:  # noqa: BLE001 - disk full, permissions, ...: keep serving
            log.exception("saving to %s failed", self._save_dir)
            self._notify("error", "Could not save", f"{self._save_dir}: {type(e).__name__}: {e}. The trial is "
                                                    "kept in memory; downloads still work.")

    # ------------------------------------------------------------------ the simulation thread
    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._drain()
                if self._stop.is_set():
                    break
                if self._trial is None and self._run_done < self._run_total and not self._paused:
                    self._begin_trial()
                elif self._trial is None and self._run_done < self._run_total and self._step_budget > 0:
                    self._begin_trial()
                if self._trial is not None and (not self._paused or self._step_budget > 0):
                    self._advance()
                else:  # idle or paused: show the latest state, then sleep until a command comes
                    self._publish(force=True)
                    self._apply(self._queue.get())
            except Exception as e:  # noqa: BLE001 - the thread must survive anything
                self._fail(e)

    def _drain(self) -> None:
        while True:
            try:
                cmd = self._queue.get_nowait()
            except queue.Empty:
                return
            self._apply(cmd)

    def _apply(self, cmd: tuple[int, str, Any, str]) -> None:
        seq, kind, arg, origin = cmd
        if kind == "noop":  # stop()'s wake-up, not a client's command
            return
        try:
            self._apply_unguarded(kind, arg)
        except Exception as e:  # noqa: BLE001 - a bad command must not stop the thread
            log.exception("command %s failed", kind)
            self._notify("error", f"Could not apply {kind}", f"{type(e).__name__}: {e}")
        self._applied += 1
        self.applied_log.append(Applied(seq, kind, arg, origin))
        self._publish(force=True)

    def _apply_unguarded(self, kind: str, arg: Any) -> None:
        if kind == "run":
            if self._trial is not None or self._run_done < self._run_total:  # another client's run won
                self._notify("warning", "Run refused", "a run is already in progress")
                return
            self._run_total, self._run_done = arg, 0
            self._paused = False
            self._anchor = None
        elif kind == "pause":
            self._paused = arg
            self._anchor = None
        elif kind == "step":
            self._paused = True
            self._step_budget += STEP_STEPS
            if self._trial is None and self._run_done >= self._run_total:
                self._run_total, self._run_done = 1, 0
        elif kind == "speed":
            self._speed = arg
            self._anchor = None
        elif kind == "reset_robot":
            aborted = self._trial
            self._trial = None
            self._run_total = self._run_done = 0
            self._step_budget = 0
            self.experiment.sim.reset(self.experiment.q_start)
            self._apply_pending()
            if aborted is not None:
                self._notify("info", "Robot reset", f"trial {self._trial_index} aborted (not learned from)")
                self._trial_index -= 1
        elif kind in ("reset_learning", "controller", "task", "edit"):
            fn = {"reset_learning": self._do_reset_learning, "controller": self._do_controller,
                  "task": self._do_task, "edit": self._do_edit}[kind]
            if self._trial is not None:
                self._pending.append((kind, lambda: fn(arg)))
                if kind == "task":  # the rest of the run would belong to the old task
                    self._run_total = self._run_done + 1
            else:
                fn(arg)
        else:
            raise ValueError(f"unknown command {kind!r}")

    def _apply_pending(self) -> None:
        pending, self._pending = self._pending, []
        for kind, fn in pending:
            try:
                fn()
            except Exception as e:  # noqa: BLE001
                log.exception("pending %s failed", kind)
                self._notify("error", f"Could not apply {kind}", f"{type(e).__name__}: {e}")

    def _do_reset_learning(self, _=None) -> None:
        with self._state_lock:
            ex = self.experiment
            ex.learned = Learned.initial(ex.task)
            ex.forward_model = ForwardModel()
            self._learn_from = len(ex.trials)
            self._params_gen += 1

    def _do_controller(self, name: str) -> None:
        self.experiment.controller = name

    def _do_task(self, arg: tuple[str, Task]) -> None:
        label, task = arg
        self._task_applied += 1
        try:
            ex = self._make_experiment(task)
        except Exception:
            with self._post_lock:  # back to the task still loaded (later edits were validated
                self._accepted_task = self.experiment.task  # against the new one: they will fail)
            raise
        save_dir = self._free_dir(label)
        with self._state_lock:
            ex.controller = self.experiment.controller
            self.experiment = ex
            self._label = label
            self._save_dir = save_dir
            self._rows = []
            self._last_view = None
            self._trial_index = 0
            self._learn_from = 0
            self._task_gen += 1
            self._params_gen += 1

    def _do_edit(self, task: Task) -> None:
        ex = self.experiment
        if task.contact_names != ex.task.contact_names or task.environment_path != ex.task.environment_path:
            raise ValueError(f"an edit of task {task.name!r} does not fit the loaded task {ex.task.name!r}")
        with self._state_lock:
            old = ex.task
            ex.task = task
            ex.settings = dataclasses.replace(ex.settings, lam=task.lam)
            ctrl = task.controller
            for c_new in task.contacts:
                c_old = old.contact(c_new.name)
                if c_new.guess_m != c_old.guess_m or c_new.cov_m2 != c_old.cov_m2:
                    ex.learned.filters[c_new.name] = self._replayed_filter(c_new)
                if c_new.target_force_n != c_old.target_force_n:
                    model = ex.learned.impact[c_new.name]
                    fit = model.fit()
                    if fit is not None and fit.slope > 0:  # the line gives the velocity for any force now
                        ex.learned.approach_velocity[c_new.name] = model.velocity_for(
                            c_new.target_force_n, ex.learned.approach_velocity[c_new.name], c_new.beta,
                            ctrl.v_min_mps, ctrl.v_max_mps)
            self._params_gen += 1

    def _begin_trial(self) -> None:
        self._apply_pending()
        try:
            self._trial = self.experiment.new_trial()
        except Exception as e:  # noqa: BLE001 - planning failed: report, keep serving
            self._run_total = self._run_done = 0
            self._fail(e, when="planning the next trial")
            return
        self._trial_index += 1
        self._anchor = None

    def _steps_due(self) -> int:
        """How many control steps to run now to keep trial time = speed x wall time."""
        if self._step_budget > 0:
            return min(self._step_budget, _MAX_BATCH)
        if math.isinf(self._speed):
            return 50
        now = time.monotonic()
        dt = self.experiment.sim.dt
        if self._anchor is None:
            self._anchor = (now, self._trial.t)
        wall0, t0 = self._anchor
        due = int(((now - wall0) * self._speed - (self._trial.t - t0)) / dt)
        if due > _MAX_BATCH:  # the CPU cannot keep up: run flat out without piling up a debt
            self._anchor = (now, self._trial.t)
            return _MAX_BATCH
        return max(due, 0)

    def _advance(self) -> None:
        n = self._steps_due()
        if n < 10 and self._step_budget == 0:  # batch steps: sleep until ~10 are due
            time.sleep((10 - n) * self.experiment.sim.dt / self._speed)
            n = self._steps_due()
        trial = self._trial
        w0, t0 = time.monotonic(), trial.t
        for _ in range(n):
            try:
                alive = trial.step()
            except Exception as e:  # noqa: BLE001
                self._fail(e, trial=trial)
                return
            self._sim_time += self.experiment.sim.dt
            if self._step_budget > 0:
                self._step_budget -= 1
            if not alive:
                self._finish(trial)
                return
        wall = time.monotonic() - w0
        if wall > 0:
            self._rate = 0.8 * self._rate + 0.2 * (trial.t - t0) / max(wall, 1e-6) if n else self._rate
        self._publish()

    def _finish(self, trial: Trial) -> None:
        record = trial.record()
        self._last_view = self._view_of_record(self._trial_index, record)
        with self._state_lock:
            self._trial = None
            self._run_done += 1
            self.experiment.learn(record)  # an aborted trial is kept in the history, not learned from
            if not learns_from(record):
                self._run_total = self._run_done        # stop the run: the person decides
                self.experiment.sim.reset(self.experiment.q_start)
                self._notify("error", f"Trial {self._trial_index} aborted",
                             f"{record.status}. The robot was reset; learning from earlier trials is kept.")
            else:
                if record.status != "ok":
                    self._notify("warning", f"Trial {self._trial_index}: {record.status}")
            self._rows.append(_row(self.experiment.trials[-1], record.controller))
            self._params_gen += 1
            self._save()
        if self._run_done >= self._run_total:
            self._apply_pending()
        self._publish(force=True)

    def _fail(self, exc: BaseException, trial: Trial | None = None, when: str | None = None) -> None:
        """An exception in a trial (or in the loop): report it, reset the robot, keep learning."""
        log.error("simulation error", exc_info=exc)
        msg = f"{type(exc).__name__}: {exc}"
        index = self._trial_index
        with self._state_lock:
            if trial is not None:
                self._trial = None
                self._run_done += 1
                self._run_total = self._run_done
                try:
                    record = trial.record()
                    record.status = f"error: {msg}"
                    self._last_view = self._view_of_record(index, record)
                    self.experiment.learn(record)  # kept in the history, not learned from
                    self._rows.append(_row(self.experiment.trials[-1], record.controller))
                    self._save()
                except Exception:  # noqa: BLE001 - the record itself may be what is broken
                    log.exception("could not record the failed trial")
            else:
                self._trial = None
                self._run_total = self._run_done = 0
            try:
                self.experiment.sim.reset(self.experiment.q_start)
            except Exception:  # noqa: BLE001
                log.exception("could not reset the robot")
        where = when or (f"trial {index}" if trial is not None else "the simulation")
        self._notify("error", f"Error in {where}", f"{msg}. The robot was reset; learning from earlier "
                                                  "trials is kept.")
        self._apply_pending()
        self._publish(force=True)

    @staticmethod
    def _view_of_record(index: int, r: TrialRecord) -> TrialView:
        s = r.series
        k = len(s["t"])
        return TrialView(index=index, t=r.completion_time_s, k=k, series=s,
                         phase=PHASE_NAMES[int(s["phase"][-1])] if k else PHASE_NAMES[0],
                         alpha=float(s["alpha"][-1]) if k else 0.0,
                         detected={c.name: c.true_position_m for c in r.contacts if c.detected})

    def _publish(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_publish < self.publish_period_s:
            return
        self._last_publish = now
        ex = self.experiment
        trial = self._trial
        view = None
        if trial is not None:
            alpha = float(trial.alpha.value(trial.t))
            k = trial.rec.k
            phase = PHASE_NAMES[int(trial.rec.data["phase"][k - 1])] if k else PHASE_NAMES[0]
            view = TrialView(index=self._trial_index, t=float(trial.t), k=k, series=trial.rec.data, phase=phase,
                             alpha=alpha, detected={n: r.true_position_m.copy() for n, r in trial.results.items()
                                                    if r.detected and r.true_position_m is not None})
        true_points = {}
        for c in ex.task.contacts:
            pts = [res["true_position_m"] for t in ex.trials for res in t["contacts"]
                   if res["name"] == c.name and res["detected"] and res["true_position_m"] is not None]
            if view is not None and c.name in view.detected:
                pts.append(view.detected[c.name])
            true_points[c.name] = np.array(pts).reshape(-1, 3)
        # Pending edits show at once; a pending task switch only once it is applied.
        accepted = self._accepted_task if self._task_posts == self._task_applied else ex.task
        self._snap_seq += 1
        snap = Snapshot(
            seq=self._snap_seq, task_gen=self._task_gen, params_gen=self._params_gen, task_label=self._label,
            task=accepted, lam=accepted.lam,
            beliefs={k: f.belief for k, f in ex.learned.filters.items()}, true_points=true_points,
            approach_velocity=dict(ex.learned.approach_velocity),
            xpos=ex.sim.data.xpos.copy(), xquat=ex.sim.data.xquat.copy(), trial=view, last_trial=self._last_view, scene=ex.scene,
            rows=tuple(self._rows),
            controller=self._accepted_controller, paused=self._paused, speed=self._speed, run_done=self._run_done,
            run_total=self._run_total, pending=tuple(k for k, _ in self._pending), sim_rate=self._rate,
            applied=self._applied, sim_time_s=self._sim_time, save_dir=self._save_dir)
        with self._snap_lock:
            self._snap = snap


def _row(t: dict, controller: str) -> Row:
    """A results-table row from a trial's summary entry (``Experiment.trials``, resumed ones too)."""
    nan = float("nan")
    contacts = tuple({"name": c["name"], "detected": bool(c["detected"]),
                      "impact_force_n": nan if c["impact_force_n"] is None else c["impact_force_n"],
                      "target_force_n": c["target_force_n"], "approach_velocity_mps": c["approach_velocity_mps"],
                      "belief_std_m": max(c["belief_std_m"]),
                      "prediction_error_m": nan if c["prediction_error_m"] is None else c["prediction_error_m"],
                      "rejected": tuple((d["time_s"], d["reason"]) for d in c.get("rejected_detections", ())),
                      "belief_update": c.get("belief_update", "")}
                     for c in t["contacts"])
    return Row(index=t["index"], status=t["status"], controller=t.get("controller", controller),
               completion_time_s=t["completion_time_s"], transition_time_s=t["transition_time_s"],
               tracking_error_m=t["tracking_error_m"], peak_force_n=t["peak_force_n"], contacts=contacts)


def _speed_label(s: float) -> str:
    return "max" if math.isinf(s) else f"{s:g}x"
