"""N trials of a task with learning between them: beliefs, approach velocities, force-velocity fits.

Data flows one way: task -> plan (inside each trial) -> trial record -> learning -> next trial.
After every trial each detected contact updates its Kalman filter with the measured (noisy
encoder) position, and its approach velocity from the impact model (the line fit once it has two
distinct velocities, else the update rule Delta v = beta (F_d - F_m)).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from dataclasses import dataclass

import numpy as np

from cc_viz.belief import prediction
from cc_viz.control import policies
from cc_viz.control.forward_model import ForwardModel
from cc_viz.learning import learning
from cc_viz.learning.history import ContactOutcome, TrialEntry, trials_csv
from cc_viz.learning.impact import ImpactModel
from cc_viz.model import scene as scene_mod
from cc_viz.model.dynamics import ArmDynamics
from cc_viz.model.sim import Simulator
from cc_viz.model.truth import Truth
from cc_viz.task.load import task_from_dict, with_confidence
from cc_viz.task.schema import Task
from cc_viz.trial.config import trial_segments, trial_settings
from cc_viz.trial.records import TrialRecord
from cc_viz.trial.trial import Trial
from cc_viz.util import checks


@dataclass
class Learned:
    """What carries over between trials (and is saved)."""

    filters: dict[str, prediction.ContactFilter]
    approach_velocity: dict[str, float]
    impact: dict[str, ImpactModel]

    @classmethod
    def initial(cls, task: Task) -> "Learned":
        """The task's initial guesses and approach velocities, no impact data."""
        return cls(filters={c.name: c.make_filter() for c in task.contacts},
                   approach_velocity={c.name: c.approach_velocity_mps for c in task.contacts},
                   impact={c.name: ImpactModel() for c in task.contacts})

    @classmethod
    def from_dict(cls, data: dict, task: Task) -> "Learned":
        """Inverse of :meth:`to_dict`; the contacts must be the task's."""
        names = set(task.contact_names)
        for key in ("filters", "approach_velocity_mps", "impact"):
            if set(data[key]) != names:
                raise ValueError(f"learned.{key}: contacts {sorted(data[key])} are not the task's {sorted(names)}")
        velocity = {k: float(v) for k, v in data["approach_velocity_mps"].items()}
        if not all(np.isfinite(v) and v > 0 for v in velocity.values()):
            raise ValueError(f"learned.approach_velocity_mps: must be finite and > 0, got {velocity}")
        return cls(filters={k: prediction.ContactFilter.from_dict(v) for k, v in data["filters"].items()},
                   approach_velocity=velocity,
                   impact={k: ImpactModel.from_dict(v) for k, v in data["impact"].items()})

    def to_dict(self) -> dict:
        return {"filters": {k: f.to_dict() for k, f in self.filters.items()},
                "approach_velocity_mps": dict(self.approach_velocity),
                "impact": {k: m.to_dict() for k, m in self.impact.items()}}


log = logging.getLogger(__name__)

KEEP_FULL_SERIES = 2   # trials whose 1 kHz time series stay in memory (besides the first)
THIN_OLD_SERIES = 20   # older trials keep every 20th sample (50 Hz): bounded memory over 100s of trials
STATE_VERSION = 1

VELOCITY_RULES = ("auto", "eq4", "update")  # auto: the trusted force-velocity fit, else Eq. 4; eq4 (update): Eq. 4 only


class Experiment:
    """Runs trials of a task on one scene, learning between them.

    Args:
        task: a validated task (``task.load_task``).
        controller: "framework" | "reactive" | "cautious" (baselines learn nothing).
        velocity_rule: "auto" (the force-velocity line once it is trusted, else Eq. 4) or "eq4"
            (Eq. 4 only: H2's convergence experiment; "update" is its older name); None: the
            task's ``controller.velocity_rule``.
    """

    def __init__(self, task: Task, controller: str = "framework", velocity_rule: str | None = None):
        policies.policy(controller)  # ValueError naming the choices
        if velocity_rule is None:
            velocity_rule = task.controller.velocity_rule
        if velocity_rule not in VELOCITY_RULES:
            raise ValueError(f"velocity_rule must be one of {VELOCITY_RULES}, got {velocity_rule!r}")
        self.velocity_rule = velocity_rule
        self.task = task
        self.controller = controller
        self.settings = trial_settings(task)
        self.scene = scene_mod.load_scene(task.environment_path, task.required_geoms)
        self.segments = trial_segments(task, self.scene.face_normal)
        self.dyn = ArmDynamics()
        self.q_start, err = self.dyn.solve_ik_seeded(np.array(task.start_position_m), task.rotation)
        if err > 1e-4:
            raise ValueError(f"{task.source}: start_position_m {list(task.start_position_m)} is out of reach")
        self.sim = Simulator(self.scene, self.q_start, ft_noise_n=task.noise.ft_force_n,
                             encoder_noise_rad=task.noise.encoder_rad, seed=task.seed)
        self.truth: Truth | None = Truth(self.sim)  # for judging and display; None: nothing judged
        self.learned = Learned.initial(task)
        self.forward_model = ForwardModel()
        self._forward_model_before: dict | None = None
        self.records: list[TrialRecord] = []  # this process's trials (resumed ones have no record)
        self.trials: list[TrialEntry] = []    # every trial's entry, resumed ones too
        self.world_shift_m: dict[str, np.ndarray] = {}  # geom -> shift applied so far (task.moves)
        #: Moves a person made between trials (the app), in order: after_trial, geom, old_m, new_m.
        self.user_moves: list[dict] = []

    def new_trial(self, approach_velocity: dict[str, float] | None = None) -> Trial:
        """Reset the robot and plan the next trial from the current beliefs (run it with .run()).

        Args:
            approach_velocity: contact name -> approach velocity [m/s] for this trial only,
                instead of the learned one (the velocity sweep of H2).
        """
        t = self.task
        self.apply_moves()
        self.sim.reset(self.q_start, seed=(t.seed, len(self.trials)))
        beliefs = {k: f.belief for k, f in self.learned.filters.items()}
        velocity = {**self.learned.approach_velocity, **(approach_velocity or {})}
        self._forward_model_before = self.forward_model.to_dict()  # restored if the trial fails
        return Trial(self.sim, self.dyn, self.segments, np.array(t.start_position_m), np.array(t.orientation_wxyz),
                     beliefs, velocity, self.settings, self.controller,
                     posture=self.q_start, forward_model=self.forward_model, truth=self.truth)

    def apply_moves(self) -> None:
        """Put the simulated world where the task's [[move]]s say it is before the next trial.

        The shift of each geom is a function of the number of trials done only (so a resumed run
        sees the same world); nothing the framework learns from is told.
        """
        done = len(self.trials)
        wanted: dict[str, np.ndarray] = {}
        for m in self.task.moves:
            if m.after_trial <= done:
                wanted[m.geom] = wanted.get(m.geom, np.zeros(3)) + np.array(m.shift_m)
        for geom in dict.fromkeys([*wanted, *self.world_shift_m]):
            delta = wanted.get(geom, np.zeros(3)) - self.world_shift_m.get(geom, np.zeros(3))
            if np.any(delta != 0.0):
                self.move_geom(geom, delta)

    def move_geom(self, geom: str, shift_m) -> None:
        """Shift an environment geom by shift_m (3,) [m] (world frame) and recompile the scene.

        The robot's state is carried over; the next ``new_trial`` resets it anyway.
        """
        spec_geom = self.scene.spec.geom(geom) if self.scene.spec is not None else None
        if spec_geom is None or geom not in self.scene.env_geoms:
            raise ValueError(f"no environment geom {geom!r} to move; the scene has {sorted(self.scene.env_geoms)}")
        shift = np.asarray(shift_m, dtype=float)
        spec_geom.pos = np.asarray(spec_geom.pos, dtype=float) + shift  # a world-body geom: pos is world frame
        model, data = self.scene.spec.recompile(self.sim.model, self.sim.data)
        self.scene = dataclasses.replace(self.scene, model=model)
        self.sim.use_scene(self.scene, data)
        self.world_shift_m[geom] = self.world_shift_m.get(geom, np.zeros(3)) + shift

    def move_geom_to(self, geom: str, position_m) -> dict:
        """A person moves environment geom ``geom`` to ``position_m`` (3,) [m, world] between trials.

        Recorded as an event (in state and summary; :meth:`from_state` replays it). Nothing the
        framework learns from is told: its beliefs must find the moved surface. Returns the event.
        """
        if geom not in self.scene.env_geoms:
            raise ValueError(f"no environment geom {geom!r} to move; the scene has {sorted(self.scene.env_geoms)}")
        old = self.scene.model.geom_pos[self.scene.env_geoms[geom]].copy()
        new = np.asarray(position_m, dtype=float)
        self._user_shift(geom, new - old)
        event = {"after_trial": len(self.trials), "geom": geom, "old_m": old.tolist(), "new_m": new.tolist()}
        self.user_moves.append(event)
        return event

    def _user_shift(self, geom: str, shift: np.ndarray) -> None:
        self.move_geom(geom, shift)
        self.world_shift_m[geom] = self.world_shift_m[geom] - shift  # not a [[move]]: apply_moves keeps it

    def discard_trial(self) -> None:
        """Undo what the trial begun by ``new_trial`` taught online (a failed or abandoned trial)."""
        if self._forward_model_before is not None:
            self.forward_model = ForwardModel.from_dict(self._forward_model_before)
            self._forward_model_before = None

    def run_trial(self, approach_velocity: dict[str, float] | None = None) -> TrialRecord:
        """Run one trial and learn from it; returns its record.

        An exception inside the trial (a bug, a fault) does not escape: it is logged with its
        traceback and the trial ends with status "error: ...", learning nothing from it.
        """
        trial = self.new_trial(approach_velocity)
        try:
            record = trial.run()
        except Exception as exc:  # noqa: BLE001 - reported in the record and the log
            log.exception("trial %d of %s failed", len(self.trials) + 1, self.task.name)
            trial.status = f"error: {type(exc).__name__}: {exc}"
            record = trial.record()
        self.learn_or_fail(record)
        return record

    def learn_or_fail(self, record: TrialRecord) -> None:
        """:meth:`learn`; an exception in the learning does not escape: the learning is put back
        as it was before this trial, and the trial is kept in the history with status
        ``error: learning: ...`` (teaching nothing). What the history itself cannot take raises."""
        before, forward_before = self.learned.to_dict(), self._forward_model_before
        try:
            self.learn(record)
        except Exception as exc:  # noqa: BLE001 - reported in the record and the log
            log.exception("learning from trial %d of %s failed", len(self.trials) + 1, self.task.name)
            self.learned = Learned.from_dict(before, self.task)
            self._forward_model_before = forward_before  # so the error's learn() undoes the trial's online learning
            record.status = f"error: learning: {type(exc).__name__}: {exc}"
            self.learn(record)

    def learn(self, record: TrialRecord) -> None:
        """Update beliefs and approach velocities from a finished trial (framework only).

        A failed trial (aborted, timed out, a contact missed) still teaches what it can
        (``learning``); one that raised (status "error") teaches nothing.
        """
        index = len(self.trials) + 1
        ok = learns_from(record)
        # The forward model's online learning of a failed trial is undone; one whose final hold fell
        # short ("ok, hold short: ...", judged from the simulator's record) keeps it.
        if not ok or not record.status.startswith("ok"):
            self.discard_trial()
        else:
            self._forward_model_before = None
        outcomes = self._learn_contacts(record) if policies.policy(self.controller).learns and ok else {}  # aborted too
        self.trials.append(TrialEntry.of(index, record, self.task, outcomes))
        self.records.append(record)
        if len(self.records) > KEEP_FULL_SERIES + 1:  # keep the first trial's and the latest in full
            old = self.records[-KEEP_FULL_SERIES - 1]
            old.series = {k: v[::THIN_OLD_SERIES].copy() for k, v in old.series.items()}  # a view would keep it all

    def _learn_contacts(self, record: TrialRecord) -> dict[str, ContactOutcome]:
        """Apply the learning rules to every contact of a trial; what was done, per contact."""
        ctrl, lam = self.task.controller, self.task.lam
        failed = record.status != "ok"
        reached = True  # contacts after the one a failed trial stopped at were never tried
        out = {}
        for res in record.contacts:
            c = self.task.contact(res.name)
            f, model = self.learned.filters[c.name], self.learned.impact[c.name]
            v_cmd = self.learned.approach_velocity[c.name]
            if np.isfinite(res.approach_cap_mps):  # flown at P's speed where the region started
                v_cmd = min(v_cmd, res.approach_cap_mps)
            measured: dict = {}
            if res.detected:
                r_std = learning.measurement_std(c.measurement_std_m, res.touch_velocity_mps, self.task.noise.encoder_rad)
                belief = learning.belief_step(f, res.measured_position_m, r_std, False, lam)
                v_touch = res.touch_velocity_mps if np.isfinite(res.touch_velocity_mps) and res.touch_velocity_mps > 1e-4 \
                    else res.approach_velocity_mps
                # A tool already (nearly) at rest when it touched made no impact, and one the touch
                # reflex took over (met before slowing, stiff gains) not the approach's: no pair.
                impact = v_touch >= learning.MIN_IMPACT_SPEED_RATIO * v_cmd and not res.reflex
                if impact:
                    model.add(v_touch, res.impact_force_n)
                    vel = learning.next_velocity(model, v_cmd, res.touch_velocity_mps, res.impact_force_n,
                                                 c.target_force_n, c.impact_limit_n, c.beta, ctrl.v_min_mps,
                                                 ctrl.v_max_mps, self.velocity_rule)
                elif res.reflex:
                    vel = learning.VelocityOutcome(v_cmd, "kept (met before slowing: the touch reflex took over)")
                else:
                    vel = learning.VelocityOutcome(v_cmd, "kept (the tool was at rest when it touched)")
                measured = {"measurement_std_m": belief.measurement_std_m,
                            "pair": (v_touch, res.impact_force_n) if impact else None}
            elif failed and reached:
                reached = False
                touched = bool(np.isfinite(res.touch_time_s))  # touched, but the trial failed on it
                belief = learning.belief_step(f, None, None, not touched, lam)
                vel = learning.after_failure(v_cmd, res.peak_force_n, c.target_force_n, c.impact_limit_n,
                                             ctrl.v_min_mps)
            else:
                vel = learning.VelocityOutcome(v_cmd, "kept (not reached)")
                belief = learning.belief_step(f, None, None, False, lam)
            self.learned.approach_velocity[c.name] = vel.velocity_mps
            out[c.name] = ContactOutcome(belief.kind, vel.rule, vel.velocity_mps, **measured)
        return out

    def run(self, n_trials: int, progress=None) -> list[TrialRecord]:
        """Run n trials, learning after each; progress(i, n, record) after each if given."""
        for i in range(n_trials):
            record = self.run_trial()
            if progress is not None:
                progress(i + 1, n_trials, record)
        return self.records

    # ------------------------------------------------------------------ saved state
    def state(self) -> dict:
        """Everything needed to continue exactly where this left off (JSON-ready)."""
        return {"version": STATE_VERSION, "task": self.task.to_dict(), "controller": self.controller,
                "velocity_rule": self.velocity_rule, "learned": self.learned.to_dict(),
                "forward_model": self.forward_model.to_dict(), "trials": [t.to_dict() for t in self.trials],
                "user_moves": [dict(m) for m in self.user_moves]}

    @classmethod
    def from_state(cls, state: dict, source: str = "state") -> "Experiment":
        """An experiment continuing from :meth:`state` (ValueError naming the problem if malformed)."""
        try:
            if state.get("version") != STATE_VERSION:
                raise ValueError(f"version {state.get('version')!r} is not {STATE_VERSION}")
            task = task_from_dict(state["task"], f"{source} [task]")
            ex = cls(task, state["controller"], state.get("velocity_rule"))
            ex.learned = Learned.from_dict(state["learned"], task)
            ex.forward_model = ForwardModel.from_dict(state["forward_model"])
            trials = state["trials"]
            if not isinstance(trials, list) or [t.get("index") for t in trials] != list(range(1, len(trials) + 1)):
                raise ValueError("trials: must be the list of trials 1..n")
            ex.trials = [TrialEntry.from_dict(t, ex.controller) for t in trials]
            for m in state.get("user_moves", []):  # the world as the person left it (shifts add up)
                old, new = (checks.finite_vector(m[k], f"user_moves: {k}", 3) for k in ("old_m", "new_m"))
                ex._user_shift(str(m["geom"]), new - old)
                ex.user_moves.append({"after_trial": int(m["after_trial"]), "geom": str(m["geom"]),
                                      "old_m": old.tolist(), "new_m": new.tolist()})
        except KeyError as exc:
            raise ValueError(f"{source}: missing key {exc}") from exc
        except (TypeError, AttributeError) as exc:
            raise ValueError(f"{source}: malformed ({exc})") from exc
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from exc
        except Exception as exc:  # any other shape (deep nesting, numbers too large): refused all the same
            raise ValueError(f"{source}: malformed ({type(exc).__name__}: {str(exc)[:200]})") from exc
        return ex

    # ------------------------------------------------------------------ reports
    def summary(self) -> dict:
        """Every trial's scalar metrics and contacts, the configuration and what was learned."""
        fits = {}
        for name, m in self.learned.impact.items():
            fit = m.fit()
            fits[name] = None if fit is None else {"slope": fit.slope, "intercept": fit.intercept, "r2": fit.r2, "n": fit.n}
        return {"task": self.task.name, "controller": self.controller, "seed": self.task.seed,
                "config": self.task.to_dict(), "learned": self.learned.to_dict(), "fits": fits,
                "user_moves": [dict(m) for m in self.user_moves], "trials": [t.to_dict() for t in self.trials]}

    def trials_csv(self) -> str:
        """trials.csv: one row per trial and contact."""
        return trials_csv(self.trials)

    def summary_json(self) -> str:
        return json.dumps(self.summary(), indent=1)

    # ------------------------------------------------------------------ edits (the app's commands)
    # Callers (the app's Session) change an experiment only through these, between trials. The task
    # is the one source of what they edit: settings (lambda) and beliefs are derived from it here.
    learn_from = 0  # trials before this index predate a reset of learning (the app saves it)

    def set_controller(self, name: str) -> None:
        """Run the next trials with another controller ("framework" | "reactive" | "cautious")."""
        policies.policy(name)  # ValueError naming the choices
        self.controller = name

    def reset_robot(self) -> None:
        """Put the robot back at its start pose (between trials)."""
        self.sim.reset(self.q_start)

    def reset_learning(self) -> None:
        """Beliefs, approach velocities and the forward model back to the task's initial guesses;
        the trials so far stay in the history but no belief is rebuilt from them any more."""
        self.learned = Learned.initial(self.task)
        self.forward_model = ForwardModel()
        self.learn_from = len(self.trials)

    def keep_learning_from(self, index: int) -> None:
        """Resuming a run whose learning was reset before trial ``index + 1`` (0: never)."""
        if not 0 <= index <= len(self.trials):
            raise ValueError(f"learn_from must be in [0, {len(self.trials)}], got {index}")
        self.learn_from = index

    def set_confidence(self, confidence: float) -> None:
        """Another region confidence; lambda follows (TaskError if out of range)."""
        self.use_task(with_confidence(self.task, confidence))

    def use_task(self, task: Task) -> None:
        """Continue with an edited version of the loaded task (same contacts and environment).

        A contact whose prior (guess, covariance) changed gets a belief rebuilt from the new prior
        and this experiment's measurements of it; one whose target force changed gets the
        approach velocity the force-velocity line gives for it, once the line is usable.
        """
        old = self.task
        if task.contact_names != old.contact_names or task.environment_path != old.environment_path:
            raise ValueError(f"an edit of task {task.name!r} does not fit the loaded task {old.name!r}")
        self.task = task
        self.settings = trial_settings(task)  # lambda follows the task's confidence
        v_min, v_max = task.controller.v_min_mps, task.controller.v_max_mps
        for c in task.contacts:
            before = old.contact(c.name)
            if (c.guess_m, c.cov_m2) != (before.guess_m, before.cov_m2):
                self.learned.filters[c.name] = self.replayed_filter(c)
            model = self.learned.impact[c.name]
            if c.target_force_n != before.target_force_n and (fit := model.fit()) is not None and fit.slope > 0:
                self.learned.approach_velocity[c.name] = model.velocity_for(
                    c.target_force_n, self.learned.approach_velocity[c.name], c.beta, v_min, v_max)

    def replayed_filter(self, contact) -> prediction.ContactFilter:
        """A filter from ``contact``'s prior (an ExpectedContact), updated with every framework
        measurement of it since the last reset of learning, resumed trials too.

        The same belief step ``learn`` made (``learning.belief_step``), replayed from what the
        trial entries recorded (resumed trials have no record).
        """
        f = contact.make_filter()
        lam = self.task.lam
        for t in self.trials[self.learn_from:]:
            if not policies.policy(t.controller).learns or not learns_from(t.status):
                continue
            res = t.contact(contact.name)
            if res is not None and res.learned is not None:
                learning.replay_belief(f, res.measured_position_m, res.learned, lam)
        return f


def learns_from(record: TrialRecord | str) -> bool:
    """Whether a trial (its record or status) teaches anything. One that raised (a bug: status
    "error") teaches nothing; an aborted, timed-out or missed one teaches what it can
    (``Experiment._learn_contacts``), so no failure repeats unchanged."""
    status = record if isinstance(record, str) else record.status
    return not status.startswith("error")
