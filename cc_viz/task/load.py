"""Task files (cc_viz/scenes/*.toml): the target trajectory P, the expected contacts, and every setting.

A task file is TOML, read with :mod:`tomllib` into a frozen :class:`Task`. Every field is
validated; a file with problems raises one :class:`TaskError` whose message has one line per
problem, each naming the file and the field path, e.g.::

    zigzag.toml: contact[1].std_m: must be 3 positive finite numbers, got [0.1, -1, 0.1]
    zigzag.toml: controller.stifness: unknown field (did you mean 'stiffness'?)

Field paths index arrays of tables from 0 (``segment[0]`` is the first ``[[segment]]``).

Schema (units in names; positions in the world frame [m]; the robot base is at the origin, the
table top at z = 0; the end-effector point is the centre of the tool-tip sphere, radius
``robot.TIP_RADIUS_M``, so it is at z = 0.015 when touching the table). The built-in files in
cc_viz/scenes/ list every field with its default and meaning as comments; the defaults themselves live in
the dataclasses of :mod:`cc_viz.task.schema` (:class:`Noise`, :class:`ControllerSettings`, :class:`Segment`,
:class:`ExpectedContact`), which are the single source of truth.

- top level: ``name``, ``environment`` (MJCF file, resolved relative to the task file, then
  cc_viz/scenes/), ``seed`` (int >= 0, default 0), ``start_position_m`` (3), ``orientation_wxyz``
  (4, default [0, 1, 0, 0] = tool pointing straight down, R = diag(1, -1, -1); normalised).
- ``[noise]``, ``[controller]``: see :class:`Noise`, :class:`ControllerSettings`.
- ``[[segment]]`` (>= 1): see :class:`Segment`.
- ``[[contact]]`` (>= 0): see :class:`ExpectedContact`; give ``std_m`` or ``cov_m2``, not both.
  Every contact is named by exactly one segment's ``contact`` and every segment's ``contact``
  names a defined contact.
- ``[[move]]`` (>= 0): see :class:`Move`: a scheduled change of the simulated world (a geom shifted
  between trials); the framework is not told.

Cross checks: the start and every segment end point must be reachable by the Panda with the tool
at ``orientation_wxyz`` (inverse kinematics, pose error < 1e-4; one solve per distinct point,
cached for the process); contact guesses must lie inside :data:`WORKSPACE_BOX_M`; each contact's
``surface`` must be a colliding geom of the environment file; approach velocities must lie in
[v_min_mps, v_max_mps]; ``timeout_s`` must exceed the nominal duration of P.

Modules: :mod:`cc_viz.task.schema` (the dataclasses), :mod:`cc_viz.task.validation` (the checks,
with :mod:`cc_viz.task.tables` for the arrays of tables, on the generic :mod:`cc_viz.task.checker`),
:mod:`cc_viz.model.reach` (inverse-kinematics reach); this
module loads files (each name is imported from the module that defines it).

Public API: :func:`load_task`, :func:`builtin_tasks`, :func:`task_from_dict`, :class:`Task`
(:meth:`Task.to_dict` round-trips through :func:`task_from_dict`), :class:`TaskError`.
"""

from __future__ import annotations

import dataclasses
import difflib
import pathlib
from typing import Any

from cc_viz.model import scene
from cc_viz.task import toml_limits
from cc_viz.task.schema import Task, TaskError
from cc_viz.task.validation import build as _build


DEFAULT_TASK = "three_contacts"  # the task a run or the app starts with when none is named


def builtin_tasks() -> list[str]:
    """Names of the built-in tasks (every ``*.toml`` in scenes/), sorted."""
    return sorted(p.stem for p in scene.SCENES_DIR.glob("*.toml"))


def load_task(name_or_path: str | pathlib.Path) -> Task:
    """Load a built-in task by name (``"zigzag"`` -> scenes/zigzag.toml) or a task file by path.

    A bare file name that does not exist in the working directory is also looked up in scenes/.

    Raises:
        TaskError: the file is missing, is not TOML, or has problems (one line each).
    """
    text = str(name_or_path)
    path = pathlib.Path(name_or_path)
    is_plain_name = isinstance(name_or_path, str) and path.suffix == "" and len(path.parts) == 1
    if is_plain_name:
        builtin = scene.SCENES_DIR / f"{text}.toml"
        if not builtin.is_file():
            names = builtin_tasks()
            close = difflib.get_close_matches(text, names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise TaskError(text, [("", f"no built-in task of that name{hint}; built-in tasks: {names}; "
                                        "or give the path of a .toml file")])
        path = builtin
    elif not path.is_file() and len(path.parts) == 1 and (scene.SCENES_DIR / path).is_file():
        path = scene.SCENES_DIR / path  # "zigzag.toml": a built-in file by its file name
    label = path.name
    if not path.is_file():
        raise TaskError(label, [("", f"task file not found: {path}")])
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise TaskError(label, [("", f"cannot read the file: {e}")]) from None
    try:
        data = toml_limits.read(text)  # nesting and number sizes bounded before tomllib parses it
    except ValueError as e:
        raise TaskError(label, [("", str(e))]) from None
    return _build(data, label=label, task_file=path.resolve())


def task_from_dict(data: dict[str, Any], source: str = "<task>") -> Task:
    """Validate a task given as a dict in the file's layout (what ``tomllib`` returns).

    Args:
        data: the task; sequences may be lists, tuples or numpy arrays; None means "absent".
        source: label used in error messages and stored as ``Task.source``. If it is the path of
            an existing file, a relative ``environment`` is resolved next to it.

    Raises:
        TaskError: one line per problem.
    """
    p = pathlib.Path(source)
    task_file = p.resolve() if p.is_file() else None
    label = p.name if task_file is not None else str(source)
    task = _build(data, label=label, task_file=task_file)
    return dataclasses.replace(task, source=str(source))


def with_seed(task: Task, seed: int | None) -> Task:
    """The task with another noise seed (validated again); None: the task's own."""
    if seed is None or seed == task.seed:
        return task
    d = task.to_dict()
    d["seed"] = seed
    return task_from_dict(d, f"{task.source} (seed {seed})")


def with_confidence(task: Task, confidence: float) -> Task:
    """The task with another region confidence (lambda follows), validated (TaskError)."""
    d = task.to_dict()
    d["controller"]["confidence"] = confidence
    return task_from_dict(d, task.source)


def with_contact(task: Task, name: str, *, guess_m: Any = None, std_m: Any = None, target_force_n: Any = None,
                 beta: Any = None) -> Task:
    """The task with contact ``name``'s initial guess [m], per-axis std [m] (replacing any
    covariance), target force [N] or beta [m/s per N] changed (None: kept), validated (TaskError;
    KeyError if there is no such contact)."""
    task.contact(name)
    d = task.to_dict()
    c = next(c for c in d["contact"] if c["name"] == name)
    if guess_m is not None:
        c["guess_m"] = [float(x) for x in guess_m]
    if std_m is not None:
        c.pop("cov_m2", None)
        c["std_m"] = [float(x) for x in std_m]
    if target_force_n is not None:
        c["target_force_n"] = target_force_n
    if beta is not None:
        c["beta"] = beta
    return task_from_dict(d, task.source)
