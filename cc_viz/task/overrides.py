"""A task with some of its fields replaced by dotted keys (``controller.confidence``,
``contact.<name|*>.<field>``, ``noise.<field>``), validated again like a task file: what a sweep's
grid point and a run's overrides are (:mod:`cc_viz.batch.sweep`, :mod:`cc_viz.batch.runner`)."""

from __future__ import annotations

from cc_viz.task.load import task_from_dict
from cc_viz.task.schema import Task


def apply_overrides(task: Task, overrides: dict[str, float]) -> Task:
    """The task with dotted-key fields replaced (validated again: TaskError names the problem)."""
    d = task.to_dict()
    for key, value in overrides.items():
        part = key.split(".")
        if part[0] == "contact":
            for c in d["contact"]:
                if part[1] in ("*", c["name"]):
                    if part[2] == "std_m":  # one std for every axis (an isotropic guess)
                        c.pop("cov_m2", None)
                        value_ = [value] * 3
                    else:
                        value_ = value
                    c[part[2]] = value_
        else:
            d[part[0]][part[1]] = value
    label = ", ".join(f"{k}={v:g}" for k, v in overrides.items())
    return task_from_dict(d, f"{task.source} ({label})")
