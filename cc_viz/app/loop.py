"""The simulation thread of a :class:`cc_viz.app.session.Session`: it applies the posted commands in
queue order (one handler per command type), runs and paces trials, reports failures, saves after
every trial and publishes snapshots.

:class:`SimLoop` is a part of Session (a base class): it holds no state of its own; every attribute
it uses is set up by ``Session.__init__``. Only the simulation thread calls these methods (and
``Session.stop`` once that thread has ended).
"""

from __future__ import annotations

import logging
import pathlib
import queue
import sys
import time
from typing import Any, Callable

from cc_viz.app.pacing import MAX_BATCH
from cc_viz.batch import warmup
from cc_viz.learning import autosave
from cc_viz.learning.learned import learns_from
from cc_viz.trial import series
from cc_viz.app.commands import (
    STEP_STEPS, AddTask, Applied, Command, EditTask, MoveGeom, Pause, ResetLearning, ResetRobot, Run, SelectTask,
    SetController, SetSpeed, Step, Wake, refuse_bad,
)
from cc_viz.app.views import ContactForce, Notice, Snapshot, true_points, view_of_record, view_of_trial
from cc_viz.trial.compiled_step import warm_up
from cc_viz.trial.trial import Trial

log = logging.getLogger("cc_viz.app.session")  # one logger for the session, whichever part logs


class SimLoop:
    """The simulation thread's half of Session (see the module docstring)."""

    def _handler_table(self) -> dict[type, Callable[[Any], None]]:
        """The one dispatch table: command type -> what the simulation thread does with it."""
        return {
            Run: self._do_run, Pause: self._do_pause, Step: self._do_step, SetSpeed: self._do_speed,
            ResetRobot: self._do_reset_robot, ResetLearning: self._do_reset_learning,
            SetController: self._do_controller, SelectTask: self._do_task, EditTask: self._do_edit,
            MoveGeom: self._do_move, AddTask: lambda cmd: None,  # (applying it publishes the new choices)
        }

    # ------------------------------------------------------------------ reporting and saving
    def _notify(self, level: str, title: str, body: str = "") -> None:
        getattr(log, {"info": "info", "warning": "warning"}.get(level, "error"))("%s: %s", title, body)
        with self._snap_lock:
            self._notice_seq += 1
            self._notices.append(Notice(self._notice_seq, level, title, body))

    def _claim_dir(self, label: str) -> tuple[pathlib.Path | None, Any]:
        """A run directory of its own for ``label`` and its lock (one writer per directory)."""
        return refuse_bad(autosave.claim_dir, self.out, label)

    def _release_dir(self) -> None:
        if self._save_lock is not None:
            self._save_lock.release()
            self._save_lock = None

    def _save(self, interrupted: bool = False) -> None:
        """Rewrite the run directory (sim thread, after learning). A failure is reported, never raised."""
        if self._save_dir is None:
            return
        ex = self.experiment
        requested = len(ex.trials) + max(self._run_total - self._run_done, 0)
        try:
            autosave.save(ex, self._save_dir, requested, interrupted)
            series.save_latest(ex, self._save_dir)  # the latest trial's 1 kHz series (trial_NNN.npz)
        except Exception as e:  # noqa: BLE001 - disk full, permissions, ...: keep serving
            log.exception("saving to %s failed", self._save_dir)
            self._notify("error", "Could not save", f"{self._save_dir}: {type(e).__name__}: {e}. The trial is "
                                                    "kept in memory; downloads still work.")

    # ------------------------------------------------------------------ the simulation thread
    def _loop(self) -> None:
        self._warm_up()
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

    def _warm_up(self) -> None:
        """Load the control kernels before the first trial, the status saying so: after an install
        they compile (~20 s, in a child process: the page keeps being served and says so), and a
        trial started meanwhile would seem to hang at t = 0."""
        self._preparing = True
        self._publish(force=True)

        def compiling() -> None:
            self._compiling = True
            self._publish(force=True)
        try:
            warmup.load_compiled_step(self.experiment.sim, file=sys.stderr,  # says so there
                                      on_compile=compiling, load=warm_up)
        except Exception:  # noqa: BLE001 - the first trial will load them (and report what fails)
            log.exception("loading the control kernels failed")
        self._preparing = self._compiling = False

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
        save_dir, lock = self._claim_dir(cmd.label)
        with self._state_lock:
            self._release_dir()
            self._save_lock = lock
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
        try:
            done = trial.advance(n)
        except Exception as e:  # noqa: BLE001
            self._fail(e, trial=trial)
            return
        self._sim_time += done * self.experiment.sim.dt
        if self._step_budget > 0:
            self._step_budget -= min(done, self._step_budget)
        if done < n:  # the trial is over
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
            self.experiment.learn_or_fail(record)  # an aborted trial teaches what it can; failed learning: "error"
            if record.status.startswith(("aborted", "error")):
                self._run_total = self._run_done        # stop the run: the person decides
                self.experiment.reset_robot()
                taught = " and the failing contact's velocity lowered" if learns_from(record) else ""
                self._notify("error", f"Trial {self._trial_index} aborted",
                             f"{record.status}. The robot was reset; learning from earlier trials is kept{taught}.")
            else:
                if record.status != "ok":
                    self._notify("warning", f"Trial {self._trial_index}: {record.status}")
            self._rows.append(self.experiment.trials[-1])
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
                    self._rows.append(self.experiment.trials[-1])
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
            xpos=ex.sim.data.xpos.copy(), xquat=ex.sim.data.xquat.copy(), ee_position_m=ex.truth.ee_position(),
            # noise-free: the noisy reading would draw from the trial's noise stream
            wrist_force_n=ex.sim.true_force().copy(),
            contacts=tuple(ContactForce(*c) for c in ex.truth.contact_forces()), trial=view, last_trial=self._last_view,
            scene=ex.scene, rows=tuple(self._rows),
            geom_positions={g: ex.scene.model.geom_pos[i].copy() for g, i in ex.scene.env_geoms.items()},
            controller=self._accepted_controller, paused=self._paused, speed=self._pacer.speed,
            run_done=self._run_done, run_total=self._run_total, pending=tuple(k for k, _ in self._pending),
            sim_rate=self._rate, applied=self._applied, sim_time_s=self._sim_time, save_dir=self._save_dir,
            choices=tuple(self.choices), preparing=self._preparing, compiling=self._compiling)
        with self._snap_lock:
            self._snap = snap
