"""A task uploaded from a browser: a stranger's files, checked before anything of them is used.

An upload is a task TOML plus the MJCF environment it names: two uploads one after the other
(either order; :class:`Pending` holds the first for its page), or one ``.zip`` holding both. A
TOML whose ``environment`` names a built-in scene (``table.xml``, ...) needs no XML.

What is refused, each with one line naming the file and the problem (:class:`UploadError`):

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
import io
import math
import pathlib
import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from typing import Callable

from cc_viz.model import scene
from cc_viz.task import toml_limits
from cc_viz.task.load import task_from_dict
from cc_viz.task.schema import Task, TaskError

MAX_FILE_BYTES = 1_000_000
MAX_ZIP_BYTES = 2_000_000
MAX_GEOMS = 100
#: Zip members (the TOML, the XML, a folder and macOS's __MACOSX entries), checked before any is read.
MAX_MEMBERS = 8
#: Bytes all members of a zip may inflate to, together.
MAX_UNZIPPED_BYTES = 2_000_000
#: The only compressions read: deflate's output is bounded by each read, bz2's and LZMA's not.
ZIP_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflated"}
_CHUNK = 64 * 1024
#: Elements and nesting of an uploaded MJCF (adding elements to a spec grows with their square).
MAX_ELEMENTS = 1000
MAX_DEPTH = 16
#: Ranges of an uploaded world's numbers, by attribute; any other number: :data:`OTHER_RANGE`.
WORLD_RANGES = {
    "rgba": (0.0, 1.0), "diffuse": (0.0, 1.0), "specular": (0.0, 1.0), "ambient": (0.0, 1.0),
    "emission": (0.0, 1.0), "reflectance": (0.0, 1.0), "shininess": (0.0, 1.0),
    "size": (0.0, 10.0), "pos": (-10.0, 10.0), "fromto": (-10.0, 10.0), "friction": (0.0, 10.0),
    "margin": (0.0, 1.0), "gap": (0.0, 1.0), "density": (0.0, 1e5),
    "contype": (0, 2**32 - 1), "conaffinity": (0, 2**32 - 1),
}
OTHER_RANGE = (-1e4, 1e4)
#: Attributes holding names or keywords, not numbers.
_TEXT_ATTRIBUTES = frozenset({"name", "class", "childclass", "material", "texture", "target", "type", "mode",
                              "mesh", "hfield", "fluidshape", "content_type"})
_DECIMAL = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")
_NUMBERISH = re.compile(r"[+-]?(\.?\d|nan|inf)", re.IGNORECASE)
#: Bounds on a task's tables (each segment end costs an inverse-kinematics solve to validate).
MAX_ITEMS = {"segment": 100, "contact": 20, "move": 50}
#: The MJCF elements an uploaded environment may use: a static world of primitive geoms.
MJCF_ELEMENTS = frozenset({"mujoco", "worldbody", "frame", "geom", "site", "light", "camera", "default", "asset",
                           "material"})
#: Attributes that name other files (MuJoCo's compiler dirs; ``file``, ``fileright``, ... of assets).
_DIR_ATTRIBUTES = ("meshdir", "texturedir", "assetdir")
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
SUFFIXES = (".toml", ".xml", ".zip")


class UploadError(ValueError):
    """An upload that was refused; ``problems`` has one line per problem (``str()`` joins them)."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


@dataclasses.dataclass(frozen=True)
class Accepted:
    """A validated upload: the task, and the directory (under the root) holding its files."""

    task: Task
    directory: pathlib.Path
    toml_path: pathlib.Path


def builtin_scenes() -> list[str]:
    """File names of the built-in environments a TOML may name without uploading them."""
    return sorted(p.name for p in scene.SCENES_DIR.glob("*.xml"))


def _mb(n: int) -> str:
    return f"{n / 1e6:g} MB"


def check_name(name: object, what: str = "file") -> str | None:
    """The problem with an uploaded file name, or None: plain names only, nothing to escape with."""
    if not isinstance(name, str) or not name:
        return f"{what} has no name"
    if "/" in name or "\\" in name or name.startswith(("..", ".")) or ":" in name:
        return f"{what} name {name!r} is refused: give a plain file name (no folders, '../' or absolute paths)"
    if not _NAME.fullmatch(name):
        return f"{what} name {name!r} is refused: use letters, digits, '_', '-' and '.' (at most 64)"
    if not name.lower().endswith(SUFFIXES):
        where = name if what == "file" else f"{what} {name!r}"
        return f"{where}: only .toml (the task), .xml (its environment) or .zip (both) can be uploaded"
    return None


def unpack(name: str, content: bytes) -> dict[str, bytes]:
    """One uploaded file -> the files it holds (a zip's members; else itself), names and sizes checked."""
    problem = check_name(name)
    if problem:
        raise UploadError([problem])
    limit = MAX_ZIP_BYTES if name.lower().endswith(".zip") else MAX_FILE_BYTES
    if len(content) > limit:
        raise UploadError([f"{name}: {len(content):,} bytes; an uploaded {name.rsplit('.', 1)[-1]} file may be at "
                           f"most {_mb(limit)}"])
    if not content:
        raise UploadError([f"{name}: the file is empty"])
    if not name.lower().endswith(".zip"):
        return {name: content}
    return _unzip(name, content)


def _unzip(name: str, content: bytes) -> dict[str, bytes]:
    try:
        zf = zipfile.ZipFile(io.BytesIO(content))
        infos = zf.infolist()
    except (zipfile.BadZipFile, ValueError, OSError, NotImplementedError) as e:
        raise UploadError([f"{name}: not a valid zip file ({e})"]) from None
    if len(infos) > MAX_MEMBERS:  # before reading any: each member costs its inflation
        raise UploadError([f"{name}: {len(infos):,} members; an uploaded zip holds the task TOML and at most one "
                           f"environment XML (at most {MAX_MEMBERS} members)"])
    odd = sorted({i.compress_type for i in infos} - set(ZIP_METHODS))
    if odd:
        raise UploadError([f"{name}: compression method(s) {odd} refused; an uploaded zip's members must be stored "
                           "or deflated (a plain zip)"])
    files, problems, total = {}, [], 0
    for info in infos:
        if info.is_dir() or info.filename.startswith("__MACOSX/"):  # folders and macOS metadata: nothing to read
            continue
        member = f"{name}: {info.filename!r}"
        problem = check_name(info.filename, f"{name}: member")
        if problem is None and info.filename.lower().endswith(".zip"):
            problem = f"{member}: a zip inside the zip is refused"
        if problem is None and info.file_size > MAX_FILE_BYTES:
            problem = f"{member}: {info.file_size:,} bytes unpacked; a file may be at most {_mb(MAX_FILE_BYTES)}"
        if problem:
            problems.append(problem)
            continue
        try:
            data = _inflate(zf, info, MAX_FILE_BYTES, MAX_UNZIPPED_BYTES - total)
        except (zipfile.BadZipFile, RuntimeError, NotImplementedError, OSError, EOFError, ValueError) as e:
            problems.append(f"{member}: cannot be read ({e})")
            continue
        if data is None:
            problems.append(f"{member}: inflates to more than {_mb(MAX_FILE_BYTES)} (a file's limit), or the zip to "
                            f"more than {_mb(MAX_UNZIPPED_BYTES)} in all")
            break  # the budget is spent: nothing more is read
        total += len(data)
        files[info.filename] = data
    if problems:
        raise UploadError(problems)
    if not files:
        raise UploadError([f"{name}: the zip holds no files; put the task TOML and its environment XML in it"])
    return files


def _inflate(zf: zipfile.ZipFile, info: zipfile.ZipInfo, limit: int, budget: int) -> bytes | None:
    """A member's bytes, read in chunks (never trusting its header's size); None past ``limit``
    bytes or the zip's remaining ``budget``."""
    cap, chunks, n = min(limit, budget), [], 0
    with zf.open(info) as f:
        while True:
            chunk = f.read(_CHUNK)  # deflate: at most this much is inflated per read
            if not chunk:
                return b"".join(chunks)
            n += len(chunk)
            if n > cap:
                return None
            chunks.append(chunk)


def text_of(name: str, content: bytes) -> str:
    """An uploaded file's text: UTF-8 only (UTF-16/32 would hide a DOCTYPE from a check on bytes).

    Raises:
        UploadError: the encoding, named.
    """
    if content[:4] in (b"\x00\x00\xfe\xff", b"\xff\xfe\x00\x00") or content[:2] in (b"\xff\xfe", b"\xfe\xff") \
            or b"\x00" in content:
        raise UploadError([f"{name}: UTF-16 or UTF-32 text (a byte order mark or NUL bytes) is refused; save the file "
                           "as UTF-8"])
    try:
        return content.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise UploadError([f"{name}: not UTF-8 text ({e})"]) from None


def read_toml(name: str, content: bytes) -> dict:
    """An uploaded TOML's data (bounds scanned before ``tomllib``); UploadError naming the file."""
    text = text_of(name, content)
    try:
        return toml_limits.read(text)
    except ValueError as e:
        raise UploadError([f"{name}: {e}"]) from None


def environment_of(toml: bytes) -> str | None:
    """The ``environment`` a TOML names, or None when it cannot be read (:func:`accept` says why)."""
    try:
        env = read_toml("toml", toml).get("environment")
    except UploadError:
        return None
    return env if isinstance(env, str) else None


def check_mjcf(name: str, content: bytes) -> list[str]:
    """Problems of an uploaded environment (empty: safe to hand to MuJoCo, which reads no other file)."""
    try:
        text = text_of(name, content)
    except UploadError as e:
        return e.problems
    if re.search(r"<!\s*(DOCTYPE|ENTITY)", text, re.IGNORECASE):
        return [f"{name}: a DOCTYPE or ENTITY declaration is refused (MJCF needs neither)"]
    try:
        root = _bounded_tree(name, text)  # text, not bytes: expat reads it as UTF-8, whatever it declares
    except UploadError as e:
        return e.problems
    except ET.ParseError as e:
        return [f"{name}: not well-formed XML: {e}"]
    if root.tag != "mujoco":
        return [f"{name}: the root element must be <mujoco>, got <{root.tag}>"]
    problems, others, geoms = [], set(), 0
    for el in root.iter():
        tag = el.tag if isinstance(el.tag, str) else "comment"
        refs = [f'{k}="{v}"' for k, v in el.attrib.items()
                if k.lower().startswith("file") or k.lower() in _DIR_ATTRIBUTES]
        if tag == "include":
            problems.append(f"{name}: <include {' '.join(refs)}> is refused: an upload is one environment file, "
                            "and no other file is read")
        elif refs:
            problems.append(f"{name}: <{tag} {' '.join(refs)}>: file references are refused (an upload holds only the "
                            "task TOML and this XML; use primitive geoms and rgba colours)")
        elif tag not in MJCF_ELEMENTS:
            others.add(tag)
        else:
            problems += _number_problems(name, tag, el.attrib)
        geoms += tag == "geom"
    if others:
        problems.append(f"{name}: element(s) {sorted(others)} are not allowed in an uploaded environment; allowed: "
                        f"{sorted(MJCF_ELEMENTS)}")
    if geoms > MAX_GEOMS:
        problems.append(f"{name}: {geoms} geoms; an uploaded environment may have at most {MAX_GEOMS}")
    return problems


def _bounded_tree(name: str, text: str) -> ET.Element:
    """The XML's root, parsed in chunks that stop at :data:`MAX_ELEMENTS` elements or
    :data:`MAX_DEPTH` levels (ET.ParseError if not well-formed; UploadError past the bounds)."""
    parser = ET.XMLPullParser(events=("start", "end"))
    root, count, depth = None, 0, 0

    def events():
        nonlocal root, count, depth
        for event, el in parser.read_events():
            if event == "end":
                depth -= 1
                continue
            root = el if root is None else root
            count, depth = count + 1, depth + 1
            if count > MAX_ELEMENTS:
                raise UploadError([f"{name}: more than {MAX_ELEMENTS} elements; an uploaded environment may have at "
                                   f"most {MAX_ELEMENTS}"])
            if depth > MAX_DEPTH:
                raise UploadError([f"{name}: elements nested more than {MAX_DEPTH} deep are refused"])

    for k in range(0, len(text), _CHUNK):
        parser.feed(text[k:k + _CHUNK])
        events()
    parser.close()
    events()
    if root is None:
        raise ET.ParseError("no element found")
    return root


def _number_problems(name: str, tag: str, attrib: dict[str, str]) -> list[str]:
    """Every number of an element finite and in its range (:data:`WORLD_RANGES`): a NaN colour
    would compile, then break every frame drawn of it."""
    out = []
    for key, value in attrib.items():
        tokens = value.split()
        if key in _TEXT_ATTRIBUTES or not any(_NUMBERISH.match(t) for t in tokens):
            continue
        lo, hi = WORLD_RANGES.get(key, OTHER_RANGE)
        if not all(_DECIMAL.fullmatch(t) and math.isfinite(float(t)) and lo <= float(t) <= hi for t in tokens):
            label = f'<{tag} name="{attrib["name"]}">' if "name" in attrib else f"<{tag}>"
            shown = value if len(value) <= 80 else value[:80] + "..."
            out.append(f'{name}: {label} {key}="{shown}": must be finite decimal numbers in [{lo:g}, {hi:g}]')
    return out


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
