"""An experiment's history: one typed, immutable entry per finished trial (``TrialEntry``).

``Experiment.trials`` holds these; the results table, the drawn true points, the replay of
learning after an edited guess and resuming all read them. JSON (summary.json, state.json) and
CSV (trials.csv) exist only at the edge: :meth:`TrialEntry.to_dict` writes the summary entry,
:meth:`TrialEntry.from_dict` reads a saved one back (the same dict again, key for key), and
:func:`trials_csv` writes the table. Values are kept as they were measured or read (no unit or
type changes), so a saved run written again is the same text.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass

import numpy as np

from cc_viz.learning import paper_metrics
from cc_viz.trial import records

Vector = tuple[float, ...]


@dataclass(frozen=True)
class ContactOutcome:
    """What learning did with one contact after a trial (``Experiment._learn_contacts``).

    ``measurement_std_m`` and ``pair`` belong to a contact the trial detected (its position was
    fused): measurement_std_m is then never None, and pair is None when the touch made no impact.
    """

    belief_update: str                      # learning.BeliefOutcome.kind
    velocity_rule: str                      # learning.VelocityOutcome.rule
    next_approach_velocity_mps: float
    measurement_std_m: float | None = None  # the detection's std [m] (detected contacts only)
    pair: tuple[float, float] | None = None  # (touch speed [m/s], impact force [N]) fed to the fit

    @property
    def measured(self) -> bool:
        return self.measurement_std_m is not None

    def to_dict(self) -> dict:
        out: dict = {"belief_update": self.belief_update}
        if self.measured:
            out.update(measurement_std_m=self.measurement_std_m, pair=None if self.pair is None else list(self.pair))
        out.update(velocity_rule=self.velocity_rule, next_approach_velocity_mps=self.next_approach_velocity_mps)
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "ContactOutcome | None":
        """The outcome stored in a contact's summary entry (None: the trial taught nothing)."""
        if "belief_update" not in d:
            return None
        pair = d.get("pair")
        return cls(d["belief_update"], d["velocity_rule"], d["next_approach_velocity_mps"],
                   d["measurement_std_m"] if "measurement_std_m" in d else None,
                   None if pair is None else (pair[0], pair[1]))


@dataclass(frozen=True)
class ContactEntry:
    """One contact of a finished trial (world frame [m], forces [N]; None: not measured)."""

    name: str
    detected: bool
    surface: str | None
    true_position_m: Vector | None
    measured_position_m: Vector | None
    contact_point_m: Vector | None
    prediction_error_m: float | None        # |belief mean - true position| (detected only)
    belief_mean_m: Vector | None            # the belief the trial planned with
    belief_std_m: Vector | None
    impact_force_n: float | None
    target_force_n: float
    force_error_n: float | None
    approach_velocity_mps: float
    entered_region: bool
    detected_at_s: float | None
    touch_at_s: float | None
    touch_velocity_mps: float | None
    outside_gate: bool
    peak_force_n: float | None
    rejected_detections: tuple[tuple[float, str], ...]  # (time [s], reason) of refused detections
    learned: ContactOutcome | None = None   # None: the trial taught this contact nothing
    reflex: bool = False                    # met before the plan slowed for it (the touch reflex)
    released_at_s: float | None = None      # when a segment broke it (None: held to the end / never made)
    normal: Vector | None = None            # the surface normal force control used after it
    measured_normal: Vector | None = None   # the measured force's direction from contact to the press
    hold_force_n: float | None = None       # pressed along the normal at the end of the final hold [N]
    hold_target_n: float | None = None      # what the target asked there [N] (None: not held; trial.hold)
    hold_error_m: float | None = None       # the tool's distance from where it was made, along the normal [m]

    _SCALARS = ("name", "detected", "surface", "true_position_m", "measured_position_m", "contact_point_m",
                "prediction_error_m", "belief_mean_m", "belief_std_m", "impact_force_n", "target_force_n",
                "force_error_n", "approach_velocity_mps", "entered_region", "detected_at_s", "touch_at_s",
                "touch_velocity_mps", "outside_gate", "peak_force_n", "reflex")
    _HOLD = ("hold_force_n", "hold_target_n", "hold_error_m")
    _VECTORS = ("true_position_m", "measured_position_m", "contact_point_m", "belief_mean_m", "belief_std_m")

    @classmethod
    def of(cls, res, contact, learned: ContactOutcome | None) -> "ContactEntry":
        """From a ``records.ContactResult`` and the task's ``ExpectedContact`` it is about."""
        err = (float(np.linalg.norm(res.belief_mean_m - res.true_position_m))
               if res.detected and res.true_position_m is not None else None)
        return cls(name=contact.name, detected=res.detected, surface=res.surface,
                   true_position_m=_vec(res.true_position_m), measured_position_m=_vec(res.measured_position_m),
                   contact_point_m=_vec(res.contact_point_m), prediction_error_m=err,
                   belief_mean_m=_vec(res.belief_mean_m), belief_std_m=_vec(res.belief_std_m),
                   impact_force_n=_num(res.impact_force_n), target_force_n=contact.target_force_n,
                   force_error_n=_num(res.impact_force_n - contact.target_force_n),
                   approach_velocity_mps=res.approach_velocity_mps, entered_region=res.entered_region,
                   detected_at_s=_num(res.time_s), touch_at_s=_num(res.touch_time_s),
                   touch_velocity_mps=_num(res.touch_velocity_mps), outside_gate=res.outside_gate,
                   peak_force_n=_num(res.peak_force_n), rejected_detections=tuple(res.rejected), learned=learned,
                   reflex=res.reflex, released_at_s=_num(res.released_s), normal=_vec(res.normal),
                   measured_normal=_vec(res.measured_normal),
                   hold_force_n=_num(res.hold_force_n), hold_target_n=_num(res.hold_target_n),
                   hold_error_m=_num(res.hold_error_m))

    def to_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self._SCALARS}
        for k in self._VECTORS:
            out[k] = None if out[k] is None else list(out[k])
        out["released_at_s"] = self.released_at_s
        out["normal"] = None if self.normal is None else list(self.normal)
        out["measured_normal"] = None if self.measured_normal is None else list(self.measured_normal)
        for k in self._HOLD:
            out[k] = getattr(self, k)
        out["rejected_detections"] = [{"time_s": t, "reason": why} for t, why in self.rejected_detections]
        return {**out, **(self.learned.to_dict() if self.learned is not None else {})}

    @classmethod
    def from_dict(cls, d: dict) -> "ContactEntry":
        values = {k: d[k] for k in cls._SCALARS if k != "reflex"}
        values["reflex"] = bool(d.get("reflex", False))  # files saved before the reflex have none
        values["released_at_s"] = d.get("released_at_s")   # nor these: saved before contacts ended
        values["normal"] = None if d.get("normal") is None else tuple(d["normal"])
        values["measured_normal"] = None if d.get("measured_normal") is None else tuple(d["measured_normal"])
        for k in cls._HOLD:   # nor these: saved before the hold was judged
            values[k] = d.get(k)
        for k in cls._VECTORS:
            values[k] = None if values[k] is None else tuple(values[k])
        rejected = tuple((r["time_s"], r["reason"]) for r in d["rejected_detections"])
        return cls(**values, rejected_detections=rejected, learned=ContactOutcome.from_dict(d))


@dataclass(frozen=True)
class TrialEntry:
    """One finished trial: its metrics (``records.METRICS``, the fields and units of
    ``records.TrialRecord``, copied), contacts and the paper's metrics
    (``paper_metrics.trial_metrics``: a report, kept as its dict)."""

    index: int                      # 1-based, in the experiment's history
    status: str
    controller: str
    completion_time_s: float
    transition_time_s: float
    tracking_error_m: float
    timeline_error_m: float
    peak_acceleration_mps2: float
    peak_jerk_mps3: float
    peak_force_n: float
    region_entries: tuple[tuple[str, float], ...]   # (contact, time [s]) its region was entered
    contacts: tuple[ContactEntry, ...]
    paper: dict

    _SCALARS = ("index", *records.METRICS)

    @classmethod
    def of(cls, index: int, r, task, learned: dict[str, ContactOutcome] | None = None) -> "TrialEntry":
        """From a ``records.TrialRecord`` of ``task``; learned: what learning did per contact."""
        learned = learned or {}
        contacts = tuple(ContactEntry.of(res, task.contact(res.name), learned.get(res.name)) for res in r.contacts)
        return cls(index=index, **{k: getattr(r, k) for k in records.METRICS},
                   region_entries=tuple(r.region_entries), contacts=contacts,
                   paper=paper_metrics.trial_metrics(r, task))

    def contact(self, name: str) -> ContactEntry | None:
        return next((c for c in self.contacts if c.name == name), None)

    def to_dict(self) -> dict:
        """summary.json's (and state.json's) entry for this trial (JSON-ready)."""
        out = {k: getattr(self, k) for k in self._SCALARS}
        out["region_entries"] = [{"contact": n, "time_s": t} for n, t in self.region_entries]
        out["contacts"] = [c.to_dict() for c in self.contacts]
        out["paper"] = self.paper
        return out

    @classmethod
    def from_dict(cls, d: dict, controller: str) -> "TrialEntry":
        """A saved entry (KeyError or TypeError if malformed); ``controller``: the run's, for an
        entry saved without its own."""
        values = {k: d[k] for k in cls._SCALARS if k != "controller"}
        return cls(**values, controller=d.get("controller", controller),
                   region_entries=tuple((e["contact"], e["time_s"]) for e in d["region_entries"]),
                   contacts=tuple(ContactEntry.from_dict(c) for c in d["contacts"]), paper=d["paper"])


CSV_COLUMNS = ["trial", "status", "completion_time_s", "transition_time_s", "tracking_error_m",
               "peak_acceleration_mps2", "peak_jerk_mps3", "contact", "detected", "prediction_error_m",
               "belief_std_max_m", "impact_force_n", "target_force_n", "approach_velocity_mps",
               "timeline_error_m",  # added later: the printed table's error (vs P's original timeline)
               # and when the contact was made and broken [s] (empty: not made / kept to the end), its normal
               "detected_at_s", "released_at_s", "normal_x", "normal_y", "normal_z"]


def trials_csv(trials) -> str:
    """trials.csv: one row per trial and contact."""
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(CSV_COLUMNS)
    for t in trials:
        for c in t.contacts:
            w.writerow([t.index, t.status, f"{t.completion_time_s:.3f}", f"{t.transition_time_s:.3f}",
                        f"{t.tracking_error_m:.5f}", f"{t.peak_acceleration_mps2:.3f}", f"{t.peak_jerk_mps3:.2f}",
                        c.name, c.detected, _fmt(c.prediction_error_m, ".4f"), f"{max(c.belief_std_m):.4f}",
                        _fmt(c.impact_force_n, ".2f"), c.target_force_n, f"{c.approach_velocity_mps:.4f}",
                        f"{t.timeline_error_m:.5f}", _fmt(c.detected_at_s if c.detected else None, ".3f"),
                        _fmt(c.released_at_s, ".3f"),
                        *(("",) * 3 if c.normal is None else (format(x, ".5f") for x in c.normal))])
    return out.getvalue()


def _fmt(x: float | None, spec: str) -> str:
    return "" if x is None else format(x, spec)


def _vec(a) -> Vector | None:
    return None if a is None else tuple(float(x) for x in a)


def _num(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)
