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

This module is the thread-safe face (validate, then post; read snapshots). The parts:
:mod:`cc_viz.app.commands` (the typed commands, :class:`Refused`), :mod:`cc_viz.app.loop`
(the simulation thread: command handlers, trials, failures, saving, publishing),
:mod:`cc_viz.app.tasks` (the task choices, uploads, loading), :mod:`cc_viz.app.views`
(snapshots and what they hold), :mod:`cc_viz.app.pacing` (steps per wall time), :mod:`cc_viz.learning.autosave`.
The experiment itself is changed only through its own methods (``Experiment.use_task``, ...).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import queue
import threading
import time
from collections import deque
from typing import Any, Callable

import numpy as np

from cc_viz.app.pacing import Pacer
from cc_viz.belief import region
from cc_viz.learning import rundir
from cc_viz.learning.history import TrialEntry
from cc_viz.model import mjlog
from cc_viz.util import checks
from cc_viz.app.commands import (
    STEP_STEPS, Applied, Command, EditTask, MoveGeom, Pause, Refused, ResetLearning, ResetRobot, Run, SelectTask,
    SetController, SetSpeed, Step, Wake, refuse_bad,
)
from cc_viz.app.loop import SimLoop
from cc_viz.app.tasks import TaskChoices
from cc_viz.app.views import Notice, Snapshot, TrialView
from cc_viz.control.policies import CONTROLLERS
from cc_viz.task.load import DEFAULT_TASK, with_confidence, with_contact
from cc_viz.task.limits import MAX_IMPACT_CEILING_N, MAX_MOVE_M
from cc_viz.task.schema import Task
from cc_viz.trial.trial import Trial

#: Simulation speed factors a client may choose; math.inf runs as fast as the CPU allows.
SPEEDS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, math.inf)
#: Bounds of the "number of trials" of one run.
MAX_TRIALS = 200
#: Confidence of the anticipated region: strictly inside (0, 1); the GUI offers this range.
CONFIDENCE_RANGE = (0.5, 0.9999)
#: Bounds the GUI accepts for a contact's initial std [m], target force [N] and beta [m/s per N];
#: task files accept any positive value, these keep a person from typing a nonsense magnitude.
STD_RANGE_M = (1e-4, 0.5)
FORCE_RANGE_N = (0.5, MAX_IMPACT_CEILING_N)   # the task files' own ceiling: a larger one is refused there too
BETA_RANGE = (1e-5, 0.1)
#: Applied commands remembered in :attr:`Session.applied_log`.
APPLIED_LOG_LEN = 10_000
#: The longest move of an environment geom a person may make at once [m] (as a task's [[move]]).


class Session(TaskChoices, SimLoop):
    """The app's model: an Experiment, its simulation thread and its command queue.

    Args:
        task: a label of ``choices`` (or a built-in name / task file path, which is added).
        controller: "framework" | "reactive" | "cautious".
        seed: overrides the task files' seed (sensor noise) when given.
        speed: initial speed factor (one of :data:`SPEEDS`).
        choices: label -> task file a client may choose (default :func:`cc_viz.app.tasks.task_choices`).
        publish_period_s: least wall time between two snapshots during a trial [s].
        out: base directory of the autosave (None: nothing is saved).
        resume: a run directory to continue (its task, learning and trials; saved there again).
            ``task`` (None: any), ``controller`` and ``seed`` must then agree with the saved run.
    """

    def __init__(self, task: str | None = DEFAULT_TASK, controller: str = "framework", seed: int | None = None,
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
        if self.out is not None:
            mjlog.route(self.out)  # MuJoCo's warnings (a trial gone unstable) go with the runs, not into the cwd
        self._fixed_tasks: dict[str, Task] = {}  # labels loaded as validated tasks: the resumed one, uploads
        resumed, task = self._resolve(task, controller, choices, resume)
        self._init_threading()

        # State owned by the simulation thread (read by others only through snapshots).
        self._label = task
        self.experiment = resumed if resumed is not None else self._make_experiment(self._load(task))
        if resumed is not None:  # continued where it was saved, by this process alone
            self._save_dir = pathlib.Path(resume)
            try:
                self._save_lock = rundir.lock_dir(self._save_dir)
            except rundir.Busy as e:
                raise Refused(str(e)) from None
            except OSError:  # not writable: each save will fail and say so, as for any --out
                self._save_lock = None
        else:
            self._save_dir, self._save_lock = self._claim_dir(task)
        self._task_gen = 0
        self._params_gen = 0
        self._rows: list[TrialEntry] = list(self.experiment.trials)
        self._trial: Trial | None = None
        self._trial_index = len(self.experiment.trials)
        self._sim_time = 0.0
        self._paused = False
        self._preparing = False                # loading the control kernels (SimLoop._warm_up)
        self._compiling = False                # ... and compiling them first (a fresh install)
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
        self._handlers = self._handler_table()
        self._publish(force=True)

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
        self._release_dir()  # another app may write there now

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
        return self.wait_until(lambda s: s.applied >= target and s.trial is None and s.run_done >= s.run_total,
                               timeout_s)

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

    def preview_belief(self, name: str, guess_m: Any) -> region.Belief:
        """The belief contact ``name`` would have with its initial guess at ``guess_m``: the new
        prior updated with this experiment's measurements of it (what releasing a drag gives)."""
        guess = refuse_bad(checks.finite_vector, guess_m, "guess_m", 3)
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

    def set_confidence(self, confidence: Any) -> str:
        c = refuse_bad(checks.finite_in, confidence, "confidence", *CONFIDENCE_RANGE)
        with self._post_lock:
            task = refuse_bad(with_confidence, self._accepted_task, c)
            return self._accept_edit(task, f"confidence {c:g} (lambda {region.confidence_to_lambda(c):.3f})")

    def set_contact(self, name: Any, *, guess_m: Any = None, std_m: Any = None, target_force_n: Any = None,
                    beta: Any = None) -> str:
        """Edit one expected contact's initial guess [m], initial std [m] (3 axes), target force [N]
        or learning rate beta [m/s per N]. A new guess or std restarts that contact's belief from
        the new prior, updated again with the measurements made so far."""
        if name not in self._accepted_task.contact_names:
            raise Refused(f"no contact {name!r}; the task has {list(self._accepted_task.contact_names)}")
        changes = {}
        if guess_m is not None:
            changes["guess_m"] = refuse_bad(checks.finite_vector, guess_m, f"{name}: initial guess", 3)
        if std_m is not None:
            std = refuse_bad(checks.finite_vector, std_m, f"{name}: initial std", 3)
            lo, hi = STD_RANGE_M
            if not np.all((std >= lo) & (std <= hi)):
                raise Refused(f"{name}: initial std must be 3 numbers in [{lo:g}, {hi:g}] m, got {std.tolist()}")
            changes["std_m"] = std
        if target_force_n is not None:
            changes["target_force_n"] = refuse_bad(checks.finite_in, target_force_n, f"{name}: target force [N]",
                                                    *FORCE_RANGE_N)
        if beta is not None:
            changes["beta"] = refuse_bad(checks.finite_in, beta, f"{name}: beta", *BETA_RANGE)
        what = ", ".join({"guess_m": "guess", "std_m": "std", "target_force_n": "target force", "beta": "beta"}[k]
                         for k in changes)
        with self._post_lock:
            task = refuse_bad(lambda: with_contact(self._accepted_task, name, **changes))
            return self._accept_edit(task, f"{name}: {what or 'nothing'} set")

    def move_geom(self, geom: str, position_m: Any) -> str:
        """Move environment geom ``geom`` (one the task's contacts name) to ``position_m`` [m, world]
        before the next trial; at most MAX_MOVE_M from where it is."""
        if geom not in self._accepted_task.required_geoms:
            raise Refused(f"geom {geom!r} cannot be moved; the task's surfaces are {list(self._accepted_task.required_geoms)}")
        pos = refuse_bad(checks.finite_vector, position_m, f"{geom}: position", 3)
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


def _speed_label(s: float) -> str:
    return "max" if math.isinf(s) else f"{s:g}x"
