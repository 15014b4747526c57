"""What an experiment carries over from trial to trial and saves (:class:`Learned`: the contact
filters, approach velocities and force-velocity data), and which trials teach (:func:`learns_from`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cc_viz.belief import prediction
from cc_viz.learning.impact import ImpactModel
from cc_viz.task.schema import Task
from cc_viz.trial.records import TrialRecord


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


def learns_from(record: TrialRecord | str) -> bool:
    """Whether a trial (its record or status) teaches anything. One that raised (a bug: status
    "error") teaches nothing; an aborted, timed-out or missed one teaches what it can
    (``Experiment._learn_contacts``), so no failure repeats unchanged."""
    status = record if isinstance(record, str) else record.status
    return not status.startswith("error")
