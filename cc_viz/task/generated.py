"""What a generated task is, whichever family made it: its ground truth (:class:`ContactTruth`),
the task with its files (:class:`Generated`), and how the files are made and written (boxes as
MJCF, the task dict as TOML, a content-addressed cache; numbers rounded so files and truth agree).
The families are :mod:`cc_viz.task.generate` (axis) and :mod:`cc_viz.task.changing`."""

from __future__ import annotations

import hashlib
import os
import pathlib
import tempfile
from dataclasses import dataclass

import numpy as np

from cc_viz.task.schema import Task
from cc_viz.util.atomic import write_atomic

__all__ = ["ContactTruth", "Generated", "write", "MOVE_AFTER_TRIAL"]

#: A generated task's moving surface (if any) moves after this many trials.
MOVE_AFTER_TRIAL = 3
PRESS_N = 5.0              # force pressing on earlier contacts while sliding / holding [N]
OVERSHOOT_M = 0.02         # a segment meant to end in contact ends this far beyond the truth


@dataclass(frozen=True)
class ContactTruth:
    """Where a contact really is: the tip centre's coordinate along the approach axis at touch.

    Attributes:
        name: the expected contact's name (= its surface geom's name).
        surface: the geom the tool should hit.
        axis: 0, 1, 2 for x, y, z: the axis the tool approaches the surface along.
        sign: +1 or -1: the approach direction along that axis (-1 for a support: moving down).
        coordinate_m: the tip centre's coordinate along ``axis`` when it touches [m].
        point_m: (3,) the tip centre where the nominal path touches (the guess is drawn around
            it); only ``coordinate_m`` (for a slanted surface: the plane through point_m along
            ``normal``) is a property of the surface alone.
        normal_m: (3,) the surface's unit normal (towards the tool) when it is no world axis;
            None: -sign along axis.
    """

    name: str
    surface: str
    axis: int
    sign: int
    coordinate_m: float
    point_m: tuple[float, float, float]
    normal_m: tuple[float, float, float] | None = None

    @property
    def normal(self) -> np.ndarray:
        """(3,) the surface's unit normal, towards the tool (given, else -sign along axis)."""
        if self.normal_m is not None:
            return np.array(self.normal_m, float)
        return -self.sign * np.eye(3)[self.axis]

    def error_m(self, p) -> float:
        """How far p [m] is from this contact's touch plane along the true normal (+: on the
        tool's side): for an axis contact, p's coordinate along the axis minus the truth's, signed
        along the approach."""
        return float(self.normal @ (np.asarray(p, float) - self.point_m))


@dataclass(frozen=True)
class Generated:
    """A generated task.

    Attributes:
        seed: the generator seed (also the task's noise seed).
        task: the validated task (loaded from ``toml`` and ``mjcf`` written to a cache directory).
        toml: the task file's text (``environment`` names ``<task.name>.xml`` next to it).
        mjcf: the environment file's text.
        truth: per contact, in task order, before any move.
    """

    seed: int
    task: Task
    toml: str
    mjcf: str
    truth: tuple[ContactTruth, ...]

    def truth_at(self, trial: int) -> tuple[ContactTruth, ...]:
        """The truth during trial ``trial`` (1-based): after every move with after_trial < trial."""
        out = []
        for t in self.truth:
            shift = np.zeros(3)
            for m in self.task.moves:
                if m.geom == t.surface and m.after_trial < trial:
                    shift += m.shift_m
            point = tuple(round(float(v), 9) for v in np.add(t.point_m, shift))
            out.append(ContactTruth(t.name, t.surface, t.axis, t.sign, point[t.axis], point, t.normal_m))
        return tuple(out)

    @property
    def moved(self) -> bool:
        return bool(self.task.moves)


def _r(x: float) -> float:
    """Rounded to 0.1 mm (what is written), never -0.0."""
    return round(float(x), 4) + 0.0


@dataclass(frozen=True)
class _Box:
    name: str
    pos: tuple[float, float, float]
    size: tuple[float, float, float]  # half sizes
    friction: float
    rgba: str
    quat: tuple[float, float, float, float] | None = None  # wxyz; None: axis-aligned
    solref_s: float | None = None  # the surface's contact time constant [s]; None: the tip's

    def xml(self) -> str:
        f = " ".join
        quat = "" if self.quat is None else f' quat="{f(repr(round(v, 9) + 0.0) for v in self.quat)}"'
        solref = "" if self.solref_s is None else f' solref="{_num(self.solref_s)} 1"'
        return (f'    <geom name="{self.name}" type="box" pos="{f(_num(v) for v in self.pos)}"{quat} '
                f'size="{f(_num(v) for v in self.size)}" rgba="{self.rgba}" friction="{_num(self.friction)} 0.005 0.0001"{solref}/>')


def _box(name: str, lo, hi, friction: float, rgba: str) -> _Box:
    """An axis-aligned box from its corners (rounded to 0.1 mm; centre and half size then need
    5 decimals to give exactly those faces)."""
    lo, hi = [_r(v) for v in lo], [_r(v) for v in hi]
    return _Box(name, tuple(_r5((a + b) / 2) for a, b in zip(lo, hi)),
                tuple(_r5((b - a) / 2) for a, b in zip(lo, hi)), friction, rgba)


def _r5(x: float) -> float:
    return round(float(x), 5) + 0.0


def _num(v: float) -> str:
    return repr(_r5(v)) if isinstance(v, float) else repr(v)


def _round3(p) -> np.ndarray:
    return np.array([_r(v) for v in p])


def _mjcf(seed: int, boxes: list[_Box], name: str = "generated",
          what: str = "support, walls and stops, every face axis-aligned") -> str:
    lines = [f"<!-- Generated task {seed} (cc_viz.task.generate): {what}. -->",
             f'<mujoco model="{name}_{seed}">', "  <worldbody>", '    <frame name="robot_base" pos="0 0 0"/>']
    lines += [b.xml() for b in boxes]
    lines += ['    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" rgba="0.85 0.85 0.85 1" '
              'contype="0" conaffinity="0"/>', "  </worldbody>", "</mujoco>", ""]
    return "\n".join(lines)


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v + 0.0)
    return repr(v)


def _toml(d: dict, header: str) -> str:
    """The task dict as TOML (scalars, one [table] of scalars, arrays of flat tables)."""
    lines = [header, ""]
    tables = {k: v for k, v in d.items() if isinstance(v, dict)}
    arrays = {k: v for k, v in d.items() if isinstance(v, list) and v and isinstance(v[0], dict)}
    for k, v in d.items():
        if k not in tables and k not in arrays:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in tables.items():
        lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    for k, items in arrays.items():
        for item in items:
            lines += ["", f"[[{k}]]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


def write(gen: Generated, directory: str | os.PathLike) -> pathlib.Path:
    """Write ``<name>.toml`` and ``<name>.xml`` into directory (created); returns the TOML's path."""
    return _write_files(pathlib.Path(directory), gen.task.name, gen.toml, gen.mjcf)


def _cache_dir(text: str) -> pathlib.Path:
    """Validation reads the environment file, so a generated task lives in a content-addressed
    directory (identical content from parallel processes lands in the same place)."""
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    return pathlib.Path(tempfile.gettempdir()) / f"cc_viz_generated-{os.getuid()}" / digest


def _write_files(directory: pathlib.Path, name: str, toml: str, mjcf: str) -> pathlib.Path:
    directory.mkdir(parents=True, exist_ok=True)
    for suffix, text in ((".xml", mjcf), (".toml", toml)):
        path = directory / (name + suffix)
        if path.is_file() and path.read_text() == text:
            continue
        write_atomic(path, text)  # a parallel reader sees all or nothing
    return directory / (name + ".toml")
