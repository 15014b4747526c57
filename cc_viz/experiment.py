"""N trials of a task with learning between them: beliefs, approach velocities, force-velocity fits.

Data flows one way: task -> plan (inside each trial) -> trial record -> learning -> next trial.
After every trial each detected contact updates its Kalman filter with the measured (noisy
encoder) position, and its approach velocity from the impact model (the line fit once it has two
distinct velocities, else the update rule Delta v = beta (F_d - F_m)).
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field

import numpy as np

from cc_viz import prediction, scene as scene_mod
from cc_viz.dynamics import ArmDynamics
from cc_viz.forward_model import ForwardModel
from cc_viz.impact import ImpactModel
from cc_viz.sim import Simulator
from cc_viz.trial import Segment, Settings, Trial, TrialRecord, quat_to_matrix


@dataclass(frozen=True)
class ContactSetup:
    """An expected contact's initial guess and learning parameters (positions world [m])."""

    name: str
    surface: str
    guess_m: np.ndarray
    cov_m2: np.ndarray
    target_force_n: float
    approach_velocity_mps: float
    beta: float
    measurement_std_m: float = 0.002
    process_std_m: float = 0.0


@dataclass(frozen=True)
class Setup:
    """Everything needed to run trials of one task."""

    name: str
    environment: str
    start_position_m: np.ndarray
    orientation_wxyz: np.ndarray
    segments: tuple[Segment, ...]
    contacts: tuple[ContactSetup, ...]
    settings: Settings
    ft_noise_n: float = 0.3
    encoder_noise_rad: float = 2e-5
    seed: int = 0
    v_min_mps: float = 0.005
    v_max_mps: float = 0.25
    config: dict = field(default_factory=dict)  # the task as plain data, for summary.json


@dataclass
class Learned:
    """What carries over between trials (and is saved)."""

    filters: dict[str, prediction.ContactFilter]
    approach_velocity: dict[str, float]
    impact: dict[str, ImpactModel]

    @classmethod
    def initial(cls, setup: Setup) -> "Learned":
        filters = {c.name: prediction.ContactFilter(c.guess_m, cov=c.cov_m2, R=np.eye(3) * c.measurement_std_m**2,
                                                    Q=np.eye(3) * c.process_std_m**2) for c in setup.contacts}
        return cls(filters=filters, approach_velocity={c.name: c.approach_velocity_mps for c in setup.contacts},
                   impact={c.name: ImpactModel() for c in setup.contacts})

    def to_dict(self) -> dict:
        return {"filters": {k: f.to_dict() for k, f in self.filters.items()},
                "approach_velocity_mps": dict(self.approach_velocity),
                "impact": {k: m.to_dict() for k, m in self.impact.items()}}


class Experiment:
    """Runs trials of a setup on one scene, learning between them.

    Args:
        setup: the task.
        controller: "framework" | "reactive" | "cautious" (baselines learn nothing).
    """

    def __init__(self, setup: Setup, controller: str = "framework"):
        self.setup = setup
        self.controller = controller
        required = tuple(dict.fromkeys(c.surface for c in setup.contacts))
        self.scene = scene_mod.load_scene(setup.environment, required)
        self.dyn = ArmDynamics()
        R = quat_to_matrix(setup.orientation_wxyz)
        self.q_start, err = self.dyn.solve_ik(setup.start_position_m, R)
        if err > 1e-4:
            raise ValueError(f"{setup.name}: start_position_m {setup.start_position_m.tolist()} is out of reach")
        self.sim = Simulator(self.scene, self.q_start, ft_noise_n=setup.ft_noise_n,
                             encoder_noise_rad=setup.encoder_noise_rad, seed=setup.seed)
        self.learned = Learned.initial(setup)
        self.forward_model = ForwardModel()
        self.records: list[TrialRecord] = []

    def new_trial(self) -> Trial:
        """Reset the robot and plan the next trial from the current beliefs (run it with .run())."""
        s = self.setup
        self.sim.reset(self.q_start)
        beliefs = {k: f.belief for k, f in self.learned.filters.items()}
        return Trial(self.sim, self.dyn, list(s.segments), s.start_position_m, s.orientation_wxyz, beliefs,
                     dict(self.learned.approach_velocity), s.settings, self.controller, posture=self.q_start,
                     forward_model=self.forward_model)

    def learn(self, record: TrialRecord) -> None:
        """Update beliefs and approach velocities from a finished trial (framework only)."""
        self.records.append(record)
        if self.controller != "framework":
            return
        for c, res in zip(self.setup.contacts, record.contacts):
            if not res.detected:
                continue
            self.learned.filters[c.name].update(res.measured_position_m)
            model = self.learned.impact[c.name]
            model.add(res.approach_velocity_mps, res.impact_force_n)
            self.learned.approach_velocity[c.name] = model.velocity_for(
                c.target_force_n, res.approach_velocity_mps, c.beta, self.setup.v_min_mps, self.setup.v_max_mps)

    def run(self, n_trials: int, progress=None) -> list[TrialRecord]:
        for i in range(n_trials):
            record = self.new_trial().run()
            self.learn(record)
            if progress is not None:
                progress(i + 1, n_trials, record)
        return self.records

    # ------------------------------------------------------------------ reports
    def summary(self) -> dict:
        trials = []
        for i, r in enumerate(self.records):
            contacts = []
            for c, res in zip(self.setup.contacts, r.contacts):
                err = (float(np.linalg.norm(res.belief_mean_m - res.true_position_m)) if res.detected else None)
                contacts.append({
                    "name": c.name, "detected": res.detected, "surface": res.surface,
                    "true_position_m": _list(res.true_position_m), "measured_position_m": _list(res.measured_position_m),
                    "contact_point_m": _list(res.contact_point_m), "prediction_error_m": err,
                    "belief_mean_m": _list(res.belief_mean_m), "belief_std_m": _list(res.belief_std_m),
                    "impact_force_n": _num(res.impact_force_n), "target_force_n": c.target_force_n,
                    "force_error_n": _num(res.impact_force_n - c.target_force_n),
                    "approach_velocity_mps": res.approach_velocity_mps, "entered_region": res.entered_region,
                    "detected_at_s": _num(res.time_s),
                })
            trials.append({
                "index": i + 1, "status": r.status, "completion_time_s": r.completion_time_s,
                "transition_time_s": r.transition_time_s, "tracking_error_m": r.tracking_error_m,
                "timeline_error_m": r.timeline_error_m, "peak_acceleration_mps2": r.peak_acceleration_mps2,
                "peak_jerk_mps3": r.peak_jerk_mps3, "peak_force_n": r.peak_force_n,
                "region_entries": [{"contact": n, "time_s": t} for n, t in r.region_entries],
                "contacts": contacts,
            })
        fits = {}
        for name, m in self.learned.impact.items():
            fit = m.fit()
            fits[name] = None if fit is None else {"slope": fit.slope, "intercept": fit.intercept, "r2": fit.r2, "n": fit.n}
        return {"task": self.setup.name, "controller": self.controller, "seed": self.setup.seed,
                "config": self.setup.config, "learned": self.learned.to_dict(), "fits": fits, "trials": trials}

    def trials_csv(self) -> str:
        """One row per trial and contact."""
        out = io.StringIO()
        w = csv.writer(out)
        w.writerow(["trial", "status", "completion_time_s", "transition_time_s", "tracking_error_m",
                    "peak_acceleration_mps2", "peak_jerk_mps3", "contact", "detected", "prediction_error_m",
                    "belief_std_max_m", "impact_force_n", "target_force_n", "approach_velocity_mps"])
        for t in self.summary()["trials"]:
            for c in t["contacts"]:
                w.writerow([t["index"], t["status"], f"{t['completion_time_s']:.3f}", f"{t['transition_time_s']:.3f}",
                            f"{t['tracking_error_m']:.5f}", f"{t['peak_acceleration_mps2']:.3f}",
                            f"{t['peak_jerk_mps3']:.2f}", c["name"], c["detected"],
                            "" if c["prediction_error_m"] is None else f"{c['prediction_error_m']:.4f}",
                            f"{max(c['belief_std_m']):.4f}", "" if c["impact_force_n"] is None else f"{c['impact_force_n']:.2f}",
                            c["target_force_n"], f"{c['approach_velocity_mps']:.4f}"])
        return out.getvalue()

    def summary_json(self) -> str:
        return json.dumps(self.summary(), indent=1)


def _list(a) -> list | None:
    return None if a is None else [float(x) for x in a]


def _num(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)
