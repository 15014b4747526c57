"""A task uploaded from a browser: a stranger's files, checked before anything of them is used.

An upload is a task TOML plus the MJCF environment it names: two uploads one after the other
(either order; :class:`Pending` holds the first for its page), or one ``.zip`` holding both. A
TOML whose ``environment`` names a built-in scene (``table.xml``, ...) needs no XML.

What is refused, each with one line naming the file and the problem (:class:`UploadError`); the
files' bytes are checked by :mod:`cc_viz.task.unpack`, the MJCF by :mod:`cc_viz.task.mjcf_check`:

- a file name that is not a plain name (``../``, ``/abs``, ``a\\b``, a leading dot) or not
  ``.toml``/``.xml``/``.zip``; a file over :data:`MAX_FILE_BYTES` (a zip over
  :data:`MAX_ZIP_BYTES`);
- a zip of more than :data:`MAX_MEMBERS` members or with a member neither stored nor deflated
  (bz2 and LZMA inflate without an output bound), both before any member is read; a member
  inflating past :data:`MAX_FILE_BYTES` or all of them past :data:`MAX_UNZIPPED_BYTES` (read
  in chunks, whatever the headers say); folders, other files, or more than one TOML / XML;
- text that is not UTF-8 (UTF-16/UTF-32, with or without a byte order mark: NUL bytes);
- a TOML nested deeper, or with a longer number, than :mod:`cc_viz.task.toml_limits` allows
  (checked on the text before ``tomllib`` parses it);
- an ``environment`` that is not a plain ``.xml`` name of the upload or of a built-in scene;
- an MJCF with a DOCTYPE or ENTITY (no entity expansion), an ``<include>``, any file reference
  (``file=``, ``fileright=``..., ``meshdir``/``texturedir``/``assetdir``: an upload holds no other
  files), more than :data:`MAX_ELEMENTS` elements or nesting deeper than :data:`MAX_DEPTH`
  (counted while streaming, before any tree or MuJoCo spec is built), an element outside
  :data:`MJCF_ELEMENTS`, more than :data:`MAX_GEOMS` geoms, or a number (``rgba``, ``size``,
  ``pos``, ``friction``, ...) that is not finite or outside :data:`WORLD_RANGES`;
- a task with more segments, contacts or moves than an upload may have, or any problem
  ``--task`` would report (``cc_viz.task.load``), or an environment that does not compile with the robot.

Files are parsed from memory, by the caller's thread and under no lock; only after these checks
are they written, into a fresh directory under the given root (the app's run directory), where
the task is validated exactly as a ``--task`` file. A refused upload's directory is removed (also
when the session refuses to add it, :func:`accept_and_add`); an accepted one stays (its runs
resume from there). The environment is given to the validator as its absolute path in that directory,
so no name is ever looked up in the working directory.
"""

from __future__ import annotations

import dataclasses
import pathlib
import shutil
import tempfile
from typing import Callable

from cc_viz.model import scene
from cc_viz.task.load import task_from_dict
from cc_viz.task.mjcf_check import check_mjcf
from cc_viz.task.schema import Task, TaskError
from cc_viz.task.unpack import UploadError, check_name, read_toml, unpack

#: Bounds on a task's tables (each segment end costs an inverse-kinematics solve to validate).
MAX_ITEMS = {"segment": 100, "contact": 20, "move": 50}


@dataclasses.dataclass(frozen=True)
class Accepted:
    """A validated upload: the task, and the directory (under the root) holding its files."""

    task: Task
    directory: pathlib.Path
    toml_path: pathlib.Path


def builtin_scenes() -> list[str]:
    """File names of the built-in environments a TOML may name without uploading them."""
    return sorted(p.name for p in scene.SCENES_DIR.glob("*.xml"))


def environment_of(toml: bytes) -> str | None:
    """The ``environment`` a TOML names, or None when it cannot be read (:func:`accept` says why)."""
    try:
        env = read_toml("toml", toml).get("environment")
    except UploadError:
        return None
    return env if isinstance(env, str) else None


@dataclasses.dataclass(frozen=True)
class Unpacked:
    """One uploaded file, checked and unpacked (:func:`prepare`), ready for :meth:`Pending.hold`."""

    name: str
    files: dict[str, bytes]
    environment: str | None  # what a lone TOML names (None: not a TOML, or unreadable)


def prepare(name: str, content: bytes) -> Unpacked:
    """Everything :class:`Pending` needs of a file that costs parsing (its caller holds no lock)."""
    files = unpack(name, content)
    env = environment_of(content) if name.lower().endswith(".toml") else None
    return Unpacked(name, files, env)


class Pending:
    """One page's files waiting for their partner (not thread-safe: one per page, under its lock).

    :meth:`hold` (no parsing: cheap under a lock) returns the complete upload (name -> bytes) to
    :func:`accept`, or None and a line saying what is held and what to upload next.
    """

    def __init__(self):
        self.files: dict[str, bytes] = {}
        self.environment: str | None = None  # what the held TOML names

    def clear(self) -> None:
        self.files, self.environment = {}, None

    def add(self, name: str, content: bytes) -> tuple[dict[str, bytes] | None, str]:
        """:func:`prepare` and :meth:`hold` in one (a refused file clears what was held)."""
        try:
            unpacked = prepare(name, content)
        except UploadError:
            self.clear()
            raise
        return self.hold(unpacked)

    def hold(self, u: Unpacked) -> tuple[dict[str, bytes] | None, str]:
        if u.name.lower().endswith(".zip"):
            self.clear()
            return u.files, ""
        kind = pathlib.PurePath(u.name).suffix.lower()
        held = {n: b for n, b in self.files.items() if pathlib.PurePath(n).suffix.lower() != kind}  # a newer one replaces it
        held[u.name] = u.files[u.name]
        env = u.environment if kind == ".toml" else self.environment
        toml = next((n for n in held if n.lower().endswith(".toml")), None)
        if toml is None:
            self.files = held
            return None, f"{u.name} is held: now upload the task TOML that names it as its environment"
        unusable = env is None or check_name(env) is not None or not env.lower().endswith(".xml")
        if unusable or env in held or env in builtin_scenes():  # complete, or refused by accept(), which says why
            self.clear()
            return {n: b for n, b in held.items() if n == toml or n == env or unusable}, ""
        self.files, self.environment = held, env
        return None, f"{toml} is held: now upload {env}, the environment it names (or one .zip with both)"


def accept_and_add(files: dict[str, bytes], root: pathlib.Path, add: Callable[[Task, pathlib.Path], str]) -> str:
    """:func:`accept`, then ``add(task, toml_path)`` (the session offering it); if ``add`` refuses
    (e.g. its cap on uploads), the accepted directory is removed too. Returns what ``add`` returns."""
    accepted = accept(files, root)
    try:
        return add(accepted.task, accepted.toml_path)
    except BaseException:
        shutil.rmtree(accepted.directory, ignore_errors=True)
        raise


def accept(files: dict[str, bytes], root: pathlib.Path) -> Accepted:
    """Validate an upload (name -> bytes, names already checked by :func:`unpack`) as a ``--task``
    file, in a fresh directory under ``root``; the directory is removed again if it is refused.

    Raises:
        UploadError: one line per problem; nothing is left behind.
    """
    data, toml_name, env_name = _parse(files)
    root = pathlib.Path(root)
    root.mkdir(parents=True, exist_ok=True)
    directory = pathlib.Path(tempfile.mkdtemp(prefix=pathlib.PurePath(toml_name).stem + "-", dir=root))
    try:
        return _validate(files, data, toml_name, env_name, directory)
    except BaseException:
        shutil.rmtree(directory, ignore_errors=True)
        raise


def _parse(files: dict[str, bytes]) -> tuple[dict, str, str]:
    """The TOML's data, its name and its environment's name; everything checkable before writing."""
    tomls = [n for n in files if n.lower().endswith(".toml")]
    xmls = [n for n in files if n.lower().endswith(".xml")]
    if len(tomls) != 1 or len(xmls) > 1:
        raise UploadError([f"an upload is one task TOML and at most one environment XML; got {sorted(files)}"])
    toml_name = tomls[0]
    data = read_toml(toml_name, files[toml_name])
    problems = [f"{toml_name}: {key}: at most {n} [[{key}]] tables in an upload, got {len(data[key])}"
                for key, n in MAX_ITEMS.items() if isinstance(data.get(key), list) and len(data[key]) > n]
    env = data.get("environment")
    builtins = builtin_scenes()
    if not isinstance(env, str) or not env:
        problems.append(f"{toml_name}: environment: must name the MJCF file (.xml) of the upload, or a built-in "
                        f"scene {builtins}")
    elif check_name(env, "environment") or not env.lower().endswith(".xml"):
        problems.append(f"{toml_name}: environment: {env!r} is refused: name the .xml file of the upload by its plain "
                        f"name (no folders, '../' or absolute paths), or a built-in scene {builtins}")
    elif env not in files and env not in builtins:
        problems.append(f"{toml_name}: environment: {env!r} is neither in the upload nor a built-in scene {builtins}; "
                        "upload it too (or one .zip with both)")
    for x in xmls:
        if x != env:
            problems.append(f"{x}: not the environment {toml_name} names ({env!r})")
        else:
            problems += check_mjcf(x, files[x])
    if problems:
        raise UploadError(problems)
    return data, toml_name, env


def _validate(files: dict[str, bytes], data: dict, toml_name: str, env_name: str,
              directory: pathlib.Path) -> Accepted:
    for name, content in files.items():
        with open(directory / name, "xb") as f:  # a fresh directory: exclusive creation, no symlink followed
            f.write(content)
    env_path = (directory / env_name) if env_name in files else (scene.SCENES_DIR / env_name)
    toml_path = directory / toml_name
    data = dict(data, environment=str(env_path.resolve()))
    try:
        task = task_from_dict(data, source=str(toml_path))
    except TaskError as e:
        raise UploadError([_relabel(line, toml_name, directory) for line in str(e).splitlines()]) from None
    try:  # what the session will do when the task is chosen: the world must compile with the robot
        scene.load_scene(task.environment_path, task.required_geoms)
    except scene.SceneError as e:
        raise UploadError([_relabel(str(e).splitlines()[0], toml_name, directory)]) from None
    return Accepted(task=task, directory=directory, toml_path=toml_path)


def _relabel(line: str, toml_name: str, directory: pathlib.Path) -> str:
    """A validator's line with the upload's own names (not the run directory's paths)."""
    return line.replace(str(directory.resolve()) + "/", "").replace(str(directory) + "/", "").replace(
        str(scene.SCENES_DIR) + "/", "")
