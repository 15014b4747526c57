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
    """A command: each subclass names its ``kind`` (and whether it is ``deferred``) in its class
    line, and is made a frozen dataclass of its fields here."""

    kind: ClassVar[str]
    deferred: ClassVar[bool] = False

    def __init_subclass__(cls, kind: str, deferred: bool = False, **kw):
        super().__init_subclass__(**kw)
        cls.kind, cls.deferred = kind, deferred
        dataclass(frozen=True)(cls)

    @property
    def arg(self) -> Any:
        """The command's value as the applied log shows it: its one field, a tuple, or None."""
        values = tuple(getattr(self, f.name) for f in dataclasses.fields(self))
        return None if not values else values[0] if len(values) == 1 else values


class Wake(Command, kind="noop"):
    """Not a client's command: wakes the idle simulation thread (``Session.stop``)."""


class Run(Command, kind="run"):
    """Run ``n`` trials."""

    n: int


class Pause(Command, kind="pause"):
    """Pause (True) or resume (False) stepping."""

    paused: bool


class Step(Command, kind="step"):
    """Advance a paused trial by ``STEP_STEPS`` control steps."""


class SetSpeed(Command, kind="speed"):
    """Step at ``speed`` times wall time (inf: as fast as the CPU goes)."""

    speed: float


class ResetRobot(Command, kind="reset_robot"):
    """Abort the running trial (it is not learned from) and put the robot at its start."""


class ResetLearning(Command, kind="reset_learning", deferred=True):
    """Beliefs, approach velocities and the forward model back to the task's initial guesses."""


class SetController(Command, kind="controller", deferred=True):
    """Use the controller called ``name`` (framework, reactive, cautious) from the next trial."""

    name: str


class SelectTask(Command, kind="task", deferred=True):
    """Load the task offered as ``label``."""

    label: str
    task: Task


class EditTask(Command, kind="edit", deferred=True):
    """The loaded task with edited parameters (confidence, a contact's guess/std/force/beta)."""

    task: Task


class MoveGeom(Command, kind="move", deferred=True):
    """A person moves an environment geom the task names to ``position_m`` [m, world]."""

    geom: str
    position_m: tuple[float, float, float]


class AddTask(Command, kind="add_task"):
    """An uploaded task joins the choices under ``label`` (already added: this republishes them)."""

    label: str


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
