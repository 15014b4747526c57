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

The parts: :mod:`cc_viz.session_commands` (the typed commands), :mod:`cc_viz.session_views`
(snapshots and what they hold), :mod:`cc_viz.pacing` (steps per wall time), :mod:`cc_viz.autosave`.
The experiment itself is changed only through its own methods (``Experiment.use_task``, ...).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import pathlib
import queue
import threading
import time
from collections import deque
from typing import Any, Callable

import numpy as np

from cc_viz import autosave, checks, prediction, rundir, scene as scene_mod
from cc_viz.experiment import Experiment
from cc_viz.pacing import MAX_BATCH, Pacer
from cc_viz.session_commands import (
    AddTask, Applied, Command, EditTask, MoveGeom, Pause, ResetLearning, ResetRobot, Run, SelectTask, SetController, SetSpeed, Step, Wake,
)
from cc_viz.session_views import (  # noqa: F401 (re-exported: the app reads them from here)
    ContactForce, Notice, Row, Snapshot, TrialView, row_of, true_points, view_of_record, view_of_trial,
)
from cc_viz.task import Task, TaskError, builtin_tasks, load_task, task_from_dict, with_confidence, with_contact
from cc_viz.trial import CONTROLLERS, Trial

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
#: Applied commands remembered in :attr:`Session.applied_log`.
APPLIED_LOG_LEN = 10_000
#: The longest move of an environment geom a person may make at once [m] (as a task's [[move]]).
MAX_MOVE_M = 0.5
#: Uploaded tasks a session keeps offering (each is a directory under ``out/uploads/``).
MAX_UPLOADED_TASKS = 50
#: Where uploads are validated and kept, under the session's ``out``.
UPLOADS_DIR = "uploads"


class Refused(ValueError):
    """A command with an invalid value; nothing was changed. ``str()`` says why."""


def task_choices(extra: str | pathlib.Path | None = None) -> dict[str, pathlib.Path]:
    """Label -> task file of every task a client may choose: the built-in tasks, plus ``extra`` (the
    command line's --task when it is a path). Clients choose by label only, never by path."""
    out = {name: scene_mod.SCENES_DIR / f"{name}.toml" for name in builtin_tasks()}
    if extra is not None and str(extra) not in out:
        p = pathlib.Path(extra)
        if p.suffix == ".toml" or p.is_file():
            out[p.name if p.name not in out else str(p)] = p.resolve()
    return out



def _refuse_bad(check: Callable, *args) -> Any:
    """check(*args), its ValueError (a bad value) as Refused."""
    try:
        return check(*args)
    except ValueError as e:
        raise Refused(str(e)) from None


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
        self.seed = seed
        self.publish_period_s = publish_period_s
        self.out = pathlib.Path(out) if out is not None else None
        self._fixed_tasks: dict[str, Task] = {}  # labels loaded as validated tasks: the resumed one, uploads
        resumed, task = self._resolve(task, controller, choices, resume)
        self._init_threading()

        # State owned by the simulation thread (read by others only through snapshots).
        self._label = task
        self.experiment = resumed if resumed is not None else self._make_experiment(self._load(task))
        self._save_dir = pathlib.Path(resume) if resumed is not None else self._free_dir(task)
        self._task_gen = 0
        self._params_gen = 0
        self._rows: list[Row] = [row_of(t) for t in self.experiment.trials]
        self._trial: Trial | None = None
        self._trial_index = len(self.experiment.trials)
        self._sim_time = 0.0
        self._paused = False
        self._step_budget = 0
        self._pacer = Pacer(speed)
        self._run_total = 0
        self._run_done = 0
        self._pending: list[tuple[str, Callable[[], None]]] = []
        self._rate = 0.0
        self._snap: Snapshot | None = None
        self._last_view: TrialView | None = None
        # What validation sees: the accepted task and controller including edits still queued.
        self._accepted_task = self.experiment.task
        self._accepted_controller = controller
        self.experiment.set_controller(controller)
        # The one dispatch table: command type -> what the simulation thread does with it.
        self._handlers: dict[type, Callable[[Any], None]] = {
            Run: self._do_run, Pause: self._do_pause, Step: self._do_step, SetSpeed: self._do_speed,
            ResetRobot: self._do_reset_robot, ResetLearning: self._do_reset_learning,
            SetController: self._do_controller, SelectTask: self._do_task, EditTask: self._do_edit,
            MoveGeom: self._do_move, AddTask: lambda cmd: None,  # (applying it publishes the new choices)
        }
        self._publish(force=True)

    def _resolve(self, task, controller, choices, resume) -> tuple[Experiment | None, str]:
        """(the resumed experiment or None, the task's label); sets ``self.choices``."""
        resumed = None
        if resume is not None:
            try:
                resumed, state = rundir.load_run(pathlib.Path(resume), task, controller, self.seed)
                # Trials before this index predate a "reset learning" (kept in state.json for resuming).
                resumed.keep_learning_from(int(state.get("app", {}).get("learn_from", 0)))
            except (ValueError, TaskError) as e:
                raise Refused(str(e)) from None
            task = resumed.task.name
        task = task or "three_contacts"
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
        return resumed, task

    def _init_threading(self) -> None:
        self._queue: queue.Queue = queue.Queue()
        self._post_lock = threading.Lock()     # validation + enqueue are one atomic step
        self._state_lock = threading.RLock()   # held by the sim thread while it changes records/learning
        self._snap_lock = threading.Lock()
        self._count_lock = threading.Lock()
        self._notices: deque[Notice] = deque(maxlen=200)
        self._notice_seq = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        #: Every applied command, oldest first (the last APPLIED_LOG_LEN); for tests and debugging.
        self.applied_log: deque[Applied] = deque(maxlen=APPLIED_LOG_LEN)
        self._posted = 0                       # commands posted / applied (wait_idle compares them)
        self._applied = 0
        self._task_posts = 0                   # task switches posted / applied
        self._task_applied = 0
        self._snap_seq = 0
        self._last_publish = 0.0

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
        self._queue.put((0, Wake(), ""))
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
        guess = _refuse_bad(checks.finite_vector, guess_m, "guess_m", 3)
        with self._state_lock:
            c = dataclasses.replace(self._accepted_task.contact(name), guess_m=tuple(guess))
            return self.experiment.replayed_filter(c).belief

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
            self._post(Run(n))
        return f"running {n} trial{'s' * (n != 1)}"

    def pause(self, paused: bool = True) -> str:
        self._post(Pause(bool(paused)))
        return "paused" if paused else "resumed"

    def step(self) -> str:
        """Advance a paused trial by STEP_STEPS control steps (starts a paused trial when idle)."""
        self._post(Step())
        return f"stepping {STEP_STEPS} ms"

    def set_speed(self, speed: Any) -> str:
        try:
            s = float(speed)
        except (TypeError, ValueError):
            raise Refused(f"speed must be one of {SPEEDS}, got {speed!r}") from None
        if s not in SPEEDS:
            raise Refused(f"speed must be one of {', '.join(_speed_label(x) for x in SPEEDS)}, got {speed!r}")
        self._post(SetSpeed(s))
        return f"speed {_speed_label(s)}"

    def reset_robot(self) -> str:
        """Abort the running trial (it is not learned from) and put the robot at its start."""
        self._post(ResetRobot())
        return "robot reset"

    def reset_learning(self) -> str:
        """Beliefs, approach velocities and the forward model back to the task's initial guesses."""
        with self._post_lock:
            return self._post_deferrable(ResetLearning(), "learning reset")

    def set_controller(self, name: Any) -> str:
        if name not in CONTROLLERS:
            raise Refused(f"controller must be one of {CONTROLLERS}, got {name!r}")
        with self._post_lock:
            self._accepted_controller = name
            return self._post_deferrable(SetController(name), f"controller {name}")

    def select_task(self, label: Any) -> str:
        """Load another task (by its label in ``choices`` only): a new experiment on its scene."""
        if not isinstance(label, str) or label not in self.choices:
            raise Refused(f"unknown task {label!r}; choose one of {sorted(self.choices)}")
        task = self._load(label)
        with self._post_lock:
            self._accepted_task = task
            self._task_posts += 1
            return self._post_deferrable(SelectTask(label, task), f"task {label}")

    @property
    def upload_dir(self) -> pathlib.Path | None:
        """Where uploaded tasks are validated and kept: ``out/uploads`` (None without ``out``)."""
        return self.out / UPLOADS_DIR if self.out is not None else None

    def add_task(self, task: Task, path: pathlib.Path) -> str:
        """Offer a validated task (an upload; ``path`` its stored TOML) to every client as
        ``"upload: <name>"`` (made unique); returns the label. The loaded task is not changed."""
        if self.seed is not None:  # like every task file: the command line's seed wins
            task = _refuse_bad(task_from_dict, dict(task.to_dict(), seed=int(self.seed)), task.source)
        with self._post_lock:
            uploaded = [k for k in self.choices if k.startswith("upload: ")]
            if len(uploaded) >= MAX_UPLOADED_TASKS:
                raise Refused(f"this session already offers {MAX_UPLOADED_TASKS} uploaded tasks, the most it keeps; "
                              "restart the app to upload more")
            base = "upload: " + " ".join(task.name.split())[:40]
            label = next(x for x in (base if i == 1 else f"{base} ({i})" for i in range(1, len(self.choices) + 2))
                         if x not in self.choices)
            self._fixed_tasks[label] = task
            self.choices = {**self.choices, label: pathlib.Path(path)}  # replaced, never mutated: readers iterate it
            self._post(AddTask(label))
        return label

    def set_confidence(self, confidence: Any) -> str:
        c = _refuse_bad(checks.finite_in, confidence, "confidence", *CONFIDENCE_RANGE)
        with self._post_lock:
            task = _refuse_bad(with_confidence, self._accepted_task, c)
            return self._accept_edit(task, f"confidence {c:g} (lambda {prediction.confidence_to_lambda(c):.3f})")

    def set_contact(self, name: Any, *, guess_m: Any = None, std_m: Any = None, target_force_n: Any = None,
                    beta: Any = None) -> str:
        """Edit one expected contact's initial guess [m], initial std [m] (3 axes), target force [N]
        or learning rate beta [m/s per N]. A new guess or std restarts that contact's belief from
        the new prior, updated again with the measurements made so far."""
        if name not in self._accepted_task.contact_names:
            raise Refused(f"no contact {name!r}; the task has {list(self._accepted_task.contact_names)}")
        changes = {}
        if guess_m is not None:
            changes["guess_m"] = _refuse_bad(checks.finite_vector, guess_m, f"{name}: initial guess", 3)
        if std_m is not None:
            std = _refuse_bad(checks.finite_vector, std_m, f"{name}: initial std", 3)
            lo, hi = STD_RANGE_M
            if not np.all((std >= lo) & (std <= hi)):
                raise Refused(f"{name}: initial std must be 3 numbers in [{lo:g}, {hi:g}] m, got {std.tolist()}")
            changes["std_m"] = std
        if target_force_n is not None:
            changes["target_force_n"] = _refuse_bad(checks.finite_in, target_force_n, f"{name}: target force [N]",
                                                    *FORCE_RANGE_N)
        if beta is not None:
            changes["beta"] = _refuse_bad(checks.finite_in, beta, f"{name}: beta", *BETA_RANGE)
        what = ", ".join({"guess_m": "guess", "std_m": "std", "target_force_n": "target force", "beta": "beta"}[k]
                         for k in changes)
        with self._post_lock:
            task = _refuse_bad(lambda: with_contact(self._accepted_task, name, **changes))
            return self._accept_edit(task, f"{name}: {what or 'nothing'} set")

    def move_geom(self, geom: str, position_m: Any) -> str:
        """Move environment geom ``geom`` (one the task's contacts name) to ``position_m`` [m, world]
        before the next trial; at most MAX_MOVE_M from where it is."""
        if geom not in self._accepted_task.required_geoms:
            raise Refused(f"geom {geom!r} cannot be moved; the task's surfaces are {list(self._accepted_task.required_geoms)}")
        pos = _refuse_bad(checks.finite_vector, position_m, f"{geom}: position", 3)
        now = self.snapshot().geom_positions[geom]
        if np.linalg.norm(pos - now) > MAX_MOVE_M:
            raise Refused(f"{geom}: a move of {np.linalg.norm(pos - now):.3f} m is more than {MAX_MOVE_M} m")
        if np.array_equal(pos, now):
            return "unchanged"
        return self._post_deferrable(MoveGeom(geom, tuple(float(x) for x in pos)), f"{geom} moved")

    def _accept_edit(self, task: Task, what: str) -> str:
        if task == self._accepted_task:
            return "unchanged"
        self._accepted_task = task
        return self._post_deferrable(EditTask(task), what)

    def _post_deferrable(self, cmd: Command, what: str) -> str:
        self._post(cmd)
        snap = self.snapshot()
        if snap.trial is not None:
            return f"{what}: applies when trial {snap.trial.index} ends"
        return what

    def _post(self, cmd: Command) -> None:
        with self._count_lock:
            self._posted += 1
            self._queue.put((self._posted, cmd, threading.current_thread().name))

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

    def _free_dir(self, label: str) -> pathlib.Path | None:
        return _refuse_bad(autosave.free_dir, self.out, label)

    def _save(self, interrupted: bool = False) -> None:
        """Rewrite the run directory (sim thread, after learning). A failure is reported, never raised."""
        if self._save_dir is None:
            return
        ex = self.experiment
        requested = len(ex.trials) + max(self._run_total - self._run_done, 0)
        try:
            autosave.save(ex, self._save_dir, requested, interrupted)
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
                if self._trial is None and self._run_done < self._run_total and (not self._paused or self._step_budget > 0):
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

    def _apply(self, item: tuple[int, Command, str]) -> None:
        seq, cmd, origin = item
        if isinstance(cmd, Wake):  # stop()'s wake-up, not a client's command
            return
        try:
            handler = self._handlers[type(cmd)]
            # A deferred command waits for the running trial's end; while earlier ones wait (between
            # the trials of a run) it queues behind them, or an older edit would overwrite it.
            if cmd.deferred and (self._trial is not None or self._pending):
                self._pending.append((cmd.kind, lambda: handler(cmd)))
                if isinstance(cmd, SelectTask):  # the rest of the run would belong to the old task
                    self._run_total = self._run_done + 1
            else:
                handler(cmd)
        except Exception as e:  # noqa: BLE001 - a bad command must not stop the thread
            log.exception("command %s failed", cmd.kind)
            self._notify("error", f"Could not apply {cmd.kind}", f"{type(e).__name__}: {e}")
        self._applied += 1
        self.applied_log.append(Applied(seq, cmd, origin))
        self._publish(force=True)

    def _do_run(self, cmd: Run) -> None:
        if self._trial is not None or self._run_done < self._run_total:  # another client's run won
            self._notify("warning", "Run refused", "a run is already in progress")
            return
        self._run_total, self._run_done = cmd.n, 0
        self._paused = False
        self._pacer.restart()

    def _do_pause(self, cmd: Pause) -> None:
        self._paused = cmd.paused
        self._pacer.restart()

    def _do_step(self, cmd: Step) -> None:
        self._paused = True
        self._step_budget += STEP_STEPS
        if self._trial is None and self._run_done >= self._run_total:
            self._run_total, self._run_done = 1, 0

    def _do_speed(self, cmd: SetSpeed) -> None:
        self._pacer.speed = cmd.speed
        self._pacer.restart()

    def _do_reset_robot(self, cmd: ResetRobot) -> None:
        aborted = self._trial
        self._trial = None
        self._run_total = self._run_done = 0
        self._step_budget = 0
        self.experiment.reset_robot()
        self._apply_pending()
        if aborted is not None:
            self._notify("info", "Robot reset", f"trial {self._trial_index} aborted (not learned from)")
            self._trial_index -= 1

    def _apply_pending(self) -> None:
        pending, self._pending = self._pending, []
        for kind, fn in pending:
            try:
                fn()
            except Exception as e:  # noqa: BLE001
                log.exception("pending %s failed", kind)
                self._notify("error", f"Could not apply {kind}", f"{type(e).__name__}: {e}")

    def _do_reset_learning(self, cmd: ResetLearning) -> None:
        with self._state_lock:
            self.experiment.reset_learning()
            self._params_gen += 1

    def _do_controller(self, cmd: SetController) -> None:
        self.experiment.set_controller(cmd.name)

    def _do_task(self, cmd: SelectTask) -> None:
        self._task_applied += 1
        try:
            ex = self._make_experiment(cmd.task)
        except Exception:
            with self._post_lock:  # back to the task still loaded (later edits were validated
                self._accepted_task = self.experiment.task  # against the new one: they will fail)
            raise
        save_dir = self._free_dir(cmd.label)
        with self._state_lock:
            ex.set_controller(self.experiment.controller)
            self.experiment = ex
            self._label = cmd.label
            self._save_dir = save_dir
            self._rows = []
            self._last_view = None
            self._trial_index = 0
            self._task_gen += 1
            self._params_gen += 1

    def _do_edit(self, cmd: EditTask) -> None:
        with self._state_lock:
            self.experiment.use_task(cmd.task)
            self._params_gen += 1

    def _do_move(self, cmd: MoveGeom) -> None:
        with self._state_lock:
            e = self.experiment.move_geom_to(cmd.geom, cmd.position_m)
            self._params_gen += 1
            self._save()  # the move is in state.json at once: a resume reproduces it
        self._notify("info", f"{cmd.geom} moved", f"from ({', '.join(f'{x:.3f}' for x in e['old_m'])}) to "
                     f"({', '.join(f'{x:.3f}' for x in e['new_m'])}) m before trial {e['after_trial'] + 1}")

    def _begin_trial(self) -> None:
        self._apply_pending()
        try:
            self._trial = self.experiment.new_trial()
        except Exception as e:  # noqa: BLE001 - planning failed: report, keep serving
            self._run_total = self._run_done = 0
            self._fail(e, when="planning the next trial")
            return
        self._trial_index += 1
        self._pacer.restart()

    def _steps_due(self) -> int:
        """How many control steps to run now: a step command's, else what the pacing allows."""
        if self._step_budget > 0:
            return min(self._step_budget, MAX_BATCH)
        return self._pacer.steps_due(self._trial.t, self.experiment.sim.dt)

    def _advance(self) -> None:
        n = self._steps_due()
        if n < 10 and self._step_budget == 0:  # batch steps: sleep until ~10 are due
            time.sleep((10 - n) * self.experiment.sim.dt / self._pacer.speed)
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
        self._last_view = view_of_record(self._trial_index, record, self.experiment.task)
        with self._state_lock:
            self._trial = None
            self._run_done += 1
            self.experiment.learn(record)  # an aborted trial teaches what it can (Experiment.learn)
            if record.status.startswith(("aborted", "error")):
                self._run_total = self._run_done        # stop the run: the person decides
                self.experiment.reset_robot()
                taught = "" if record.status.startswith("error") else " and the failing contact's velocity lowered"
                self._notify("error", f"Trial {self._trial_index} aborted",
                             f"{record.status}. The robot was reset; learning from earlier trials is kept{taught}.")
            else:
                if record.status != "ok":
                    self._notify("warning", f"Trial {self._trial_index}: {record.status}")
            self._rows.append(row_of(self.experiment.trials[-1]))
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
                    self._last_view = view_of_record(index, record, self.experiment.task)
                    self.experiment.learn(record)  # kept in the history, not learned from
                    self._rows.append(row_of(self.experiment.trials[-1]))
                    self._save()
                except Exception:  # noqa: BLE001 - the record itself may be what is broken
                    log.exception("could not record the failed trial")
            else:
                self._trial = None
                self._run_total = self._run_done = 0
            try:
                self.experiment.reset_robot()
            except Exception:  # noqa: BLE001
                log.exception("could not reset the robot")
        where = when or (f"trial {index}" if trial is not None else "the simulation")
        self._notify("error", f"Error in {where}", f"{msg}. The robot was reset; learning from earlier "
                                                  "trials is kept.")
        self._apply_pending()
        self._publish(force=True)

    def _publish(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_publish < self.publish_period_s:
            return
        self._last_publish = now
        ex = self.experiment
        view = view_of_trial(self._trial_index, self._trial, ex.task) if self._trial is not None else None
        # Pending edits show at once; a pending task switch only once it is applied.
        accepted = self._accepted_task if self._task_posts == self._task_applied else ex.task
        self._snap_seq += 1
        snap = Snapshot(
            seq=self._snap_seq, task_gen=self._task_gen, params_gen=self._params_gen, task_label=self._label,
            task=accepted, lam=accepted.lam,
            beliefs={k: f.belief for k, f in ex.learned.filters.items()},
            true_points=true_points(ex.trials, ex.task.contact_names, view),
            approach_velocity=dict(ex.learned.approach_velocity),
            xpos=ex.sim.data.xpos.copy(), xquat=ex.sim.data.xquat.copy(), ee_position_m=ex.sim.ee_position(),
            # noise-free: the noisy reading would draw from the trial's noise stream
            wrist_force_n=ex.sim.scene.external_force_world(ex.sim.data),
            contacts=tuple(ContactForce(*c) for c in ex.sim.contact_forces()), trial=view, last_trial=self._last_view,
            scene=ex.scene, rows=tuple(self._rows),
            geom_positions={g: ex.scene.model.geom_pos[i].copy() for g, i in ex.scene.env_geoms.items()},
            controller=self._accepted_controller, paused=self._paused, speed=self._pacer.speed,
            run_done=self._run_done, run_total=self._run_total, pending=tuple(k for k, _ in self._pending),
            sim_rate=self._rate, applied=self._applied, sim_time_s=self._sim_time, save_dir=self._save_dir,
            choices=tuple(self.choices))
        with self._snap_lock:
            self._snap = snap


def _speed_label(s: float) -> str:
    return "max" if math.isinf(s) else f"{s:g}x"
