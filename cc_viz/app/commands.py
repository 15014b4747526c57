"""The commands a Session's clients post: typed values, validated when posted, applied in queue
order by the simulation thread between two control steps (its one dispatch table maps each type
to its handler).

``deferred`` commands would change a running trial's plan: they wait for its end.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, ClassVar

from cc_viz.task.schema import Task

#: Control steps one "step" command advances a paused trial (25 ms at 1 kHz).
STEP_STEPS = 25


class Refused(ValueError):
    """A command with an invalid value; nothing was changed. ``str()`` says why."""


def refuse_bad(check: Callable, *args) -> Any:
    """check(*args), its ValueError (a bad value) as Refused."""
    try:
        return check(*args)
    except ValueError as e:
        raise Refused(str(e)) from None


@dataclass(frozen=True)
class Command:
    kind: ClassVar[str]
    deferred: ClassVar[bool] = False

    @property
    def arg(self) -> Any:
        """The command's value as the applied log shows it: its one field, a tuple, or None."""
        values = tuple(getattr(self, f.name) for f in dataclasses.fields(self))
        return None if not values else values[0] if len(values) == 1 else values


@dataclass(frozen=True)
class Wake(Command):
    """Not a client's command: wakes the idle simulation thread (``Session.stop``)."""

    kind = "noop"


@dataclass(frozen=True)
class Run(Command):
    n: int
    kind = "run"


@dataclass(frozen=True)
class Pause(Command):
    paused: bool
    kind = "pause"


@dataclass(frozen=True)
class Step(Command):
    kind = "step"


@dataclass(frozen=True)
class SetSpeed(Command):
    speed: float
    kind = "speed"


@dataclass(frozen=True)
class ResetRobot(Command):
    kind = "reset_robot"


@dataclass(frozen=True)
class ResetLearning(Command):
    kind, deferred = "reset_learning", True


@dataclass(frozen=True)
class SetController(Command):
    name: str
    kind, deferred = "controller", True


@dataclass(frozen=True)
class SelectTask(Command):
    label: str
    task: Task
    kind, deferred = "task", True


@dataclass(frozen=True)
class EditTask(Command):
    """The loaded task with edited parameters (confidence, a contact's guess/std/force/beta)."""

    task: Task
    kind, deferred = "edit", True


@dataclass(frozen=True)
class MoveGeom(Command):
    """A person moves an environment geom the task names to ``position_m`` [m, world]."""

    geom: str
    position_m: tuple[float, float, float]
    kind, deferred = "move", True


@dataclass(frozen=True)
class AddTask(Command):
    """An uploaded task joins the choices under ``label`` (already added: this republishes them)."""

    label: str
    kind = "add_task"


@dataclass(frozen=True)
class Applied:
    """One applied command: ``seq`` is its place in the queue (1, 2, ...), ``origin`` the name of
    the thread that posted it. A deferred edit counts as applied when it is queued for the trial's
    end (it then runs in the same order)."""

    seq: int
    command: Command
    origin: str

    @property
    def kind(self) -> str:
        return self.command.kind

    @property
    def arg(self) -> Any:
        return self.command.arg
