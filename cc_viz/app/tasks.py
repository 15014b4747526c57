"""Which tasks a Session's clients may choose, and loading them: the built-in tasks, the command
line's --task, a resumed run's task and the tasks uploaded from a page (``"upload: <name>"``).

Clients choose by label only, never by path. :class:`TaskChoices` is a part of Session (a base
class); its attributes (``choices``, ``seed``, ``out``, ``_fixed_tasks``, the locks) are set up by
``Session.__init__``.
"""

from __future__ import annotations

import pathlib

from cc_viz.app.commands import AddTask, Refused, refuse_bad
from cc_viz.learning import rundir
from cc_viz.learning.experiment import Experiment
from cc_viz.model import scene as scene_mod
from cc_viz.task.load import DEFAULT_TASK, builtin_tasks, load_task, task_from_dict
from cc_viz.task.schema import Task, TaskError

#: Uploaded tasks a session keeps offering (each is a directory under ``out/uploads/``).
MAX_UPLOADED_TASKS = 50
#: Where uploads are validated and kept, under the session's ``out``.
UPLOADS_DIR = "uploads"


def task_choices(extra: str | pathlib.Path | None = None) -> dict[str, pathlib.Path]:
    """Label -> task file of every task a client may choose: the built-in tasks, plus ``extra`` (the
    command line's --task when it is a path). Clients choose by label only, never by path."""
    out = {name: scene_mod.SCENES_DIR / f"{name}.toml" for name in builtin_tasks()}
    if extra is not None and str(extra) not in out:
        p = pathlib.Path(extra)
        if p.suffix == ".toml" or p.is_file():
            out[p.name if p.name not in out else str(p)] = p.resolve()
    return out


class TaskChoices:
    """Session's task choices (see the module docstring)."""

    def _resolve(self, task, controller, choices, resume) -> tuple[Experiment | None, str]:
        """(the resumed experiment or None, the task's label); sets ``self.choices``."""
        resumed = None
        if resume is not None:
            try:
                resumed, state = rundir.load_run(pathlib.Path(resume), task, controller, self.seed)
                # Trials before this index predate a "reset learning" (kept in state.json for resuming).
                resumed.keep_learning_from(int(state.get("app", {}).get("learn_from", 0)))
            except (ValueError, TaskError) as e:
                raise Refused(str(e)) from None
            task = resumed.task.name
        task = task or DEFAULT_TASK
        self.choices = dict(choices) if choices is not None else task_choices(None if resumed else task)
        if resumed is not None:
            if task not in self.choices:
                self.choices[task] = pathlib.Path(resume) / rundir.STATE_FILE
                self._fixed_tasks[task] = resumed.task
        elif task not in self.choices:
            self.choices.update(task_choices(task))
            label = next((k for k, p in self.choices.items() if k == task or str(p) == str(pathlib.Path(task).resolve())),
                         None)
            if label is None:
                raise Refused(f"unknown task {task!r}; choose one of {sorted(self.choices)}")
            task = label
        return resumed, task

    @property
    def upload_dir(self) -> pathlib.Path | None:
        """Where uploaded tasks are validated and kept: ``out/uploads`` (None without ``out``)."""
        return self.out / UPLOADS_DIR if self.out is not None else None

    def add_task(self, task: Task, path: pathlib.Path) -> str:
        """Offer a validated task (an upload; ``path`` its stored TOML) to every client as
        ``"upload: <name>"`` (made unique); returns the label. The loaded task is not changed."""
        if self.seed is not None:  # like every task file: the command line's seed wins
            task = refuse_bad(task_from_dict, dict(task.to_dict(), seed=int(self.seed)), task.source)
        with self._post_lock:
            uploaded = [k for k in self.choices if k.startswith("upload: ")]
            if len(uploaded) >= MAX_UPLOADED_TASKS:
                raise Refused(f"this session already offers {MAX_UPLOADED_TASKS} uploaded tasks, the most it keeps; "
                              "restart the app to upload more")
            base = "upload: " + " ".join(task.name.split())[:40]
            label = next(x for x in (base if i == 1 else f"{base} ({i})" for i in range(1, len(self.choices) + 2))
                         if x not in self.choices)
            self._fixed_tasks[label] = task
            self.choices = {**self.choices, label: pathlib.Path(path)}  # replaced, never mutated: readers iterate it
            self._post(AddTask(label))
        return label

    def _load(self, label: str) -> Task:
        if label in self._fixed_tasks:
            return self._fixed_tasks[label]
        try:
            task = load_task(self.choices[label])
            if self.seed is not None:
                d = task.to_dict()
                d["seed"] = int(self.seed)
                task = task_from_dict(d, task.source)
        except TaskError as e:
            raise Refused(str(e)) from None
        return task

    def _make_experiment(self, task: Task) -> Experiment:
        try:
            return Experiment(task, "framework")
        except ValueError as e:  # e.g. a start position out of reach
            raise Refused(str(e)) from None
