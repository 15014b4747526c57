"""A generic checker for nested TOML-like data: collects ``(field path, message)`` problems.

Each getter returns the checked value, or None after recording a problem, so one pass over a
task reports every problem at once (no knock-on errors).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import re
from typing import Any, Callable

import numpy as np

MISSING = object()
_SAFE_NAME = re.compile(r"[A-Za-z0-9_ .-]+")

def field_defaults(cls) -> dict[str, Any]:
    return {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}


def fmt(v: Any) -> str:
    """A value as the user wrote it (TOML-ish)."""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "a table {" + ", ".join(f"{k} = {fmt(x)}" for k, x in v.items()) + "}"
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt(x) for x in v) + "]"
    if isinstance(v, numbers.Real):
        return repr(float(v)) if isinstance(v, (float, np.floating)) else repr(int(v))
    return f"{v!r} ({type(v).__name__})"


def is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def is_finite(v: Any) -> bool:
    try:
        return math.isfinite(float(v))
    except OverflowError:  # an int too large for a float
        return False


def as_list(v: Any) -> list | None:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return list(v)
    return None


class Checker:
    """Collects problems; each getter returns the checked value or None (problem recorded)."""

    def __init__(self) -> None:
        self.problems: list[tuple[str, str]] = []

    def add(self, path: str, msg: str) -> None:
        self.problems.append((path, msg))

    def table(self, value: Any, path: str, allowed: tuple[str, ...], *, optional: bool) -> dict | None:
        """A (sub-)table: must be a dict with only known keys. Unknown keys are reported."""
        if value is MISSING or value is None:
            return {} if optional else None
        if not isinstance(value, dict):
            self.add(path, f"must be a table, got {fmt(value)}")
            return None
        for key in value:
            if key not in allowed:
                where = f"{path}.{key}" if path else str(key)
                close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
                hint = f" (did you mean {close[0]!r}?)" if close else f"; allowed fields: {', '.join(allowed)}"
                self.add(where, f"unknown field{hint}")
        return value

    def get(self, tbl: dict, key: str, path: str, default: Any) -> Any:
        v = tbl.get(key, None)
        if v is None:
            if default is MISSING:
                self.add(path, "missing (required)")
            return MISSING if default is MISSING else default
        return v

    def string(self, tbl: dict, key: str, path: str, default: Any = MISSING) -> str | None:
        v = self.get(tbl, key, path, default)
        if v is MISSING:
            return None
        if v is default:
            return v
        if not isinstance(v, str) or not v.strip():
            self.add(path, f"must be a non-empty string, got {fmt(v)}")
            return None
        return v

    def integer(self, tbl: dict, key: str, path: str, default: Any = MISSING) -> int | None:
        v = self.get(tbl, key, path, default)
        if v is MISSING:
            return None
        if not isinstance(v, (int, np.integer)) or isinstance(v, (bool, np.bool_)) or v < 0:
            self.add(path, f"must be an integer >= 0, got {fmt(v)}")
            return None
        return int(v)

    def number(self, tbl: dict, key: str, path: str, default: Any, ok: Callable[[float], bool], desc: str
               ) -> float | None:
        """A finite number satisfying ``ok``; desc completes "must be a finite number ..."."""
        v = self.get(tbl, key, path, default)
        if v is MISSING:
            return None
        if not is_number(v) or not is_finite(v) or not ok(float(v)):
            self.add(path, f"must be a finite number {desc}, got {fmt(v)}")
            return None
        return float(v)

    def vector(self, tbl: dict, key: str, path: str, n: int, default: Any = MISSING,
               ok: Callable[[float], bool] = lambda x: True, desc: str = "finite") -> tuple[float, ...] | None:
        """n finite numbers each satisfying ``ok``; desc as in "must be 3 <desc> numbers"."""
        v = self.get(tbl, key, path, default)
        if v is MISSING:
            return None
        items = as_list(v)
        if (items is None or len(items) != n or not all(is_number(x) for x in items)
                or not all(is_finite(x) and ok(float(x)) for x in items)):
            self.add(path, f"must be {n} {desc} numbers, got {fmt(v)}")
            return None
        return tuple(float(x) for x in items)


    def bounded(self, path: str, v, lo: float, hi: float, unit: str = ""):
        """v (a number or a tuple of them; None passes) if every number is in [lo, hi], else None
        and the problem (the one range check of a task's numbers, after the type checks)."""
        if v is None:
            return None
        xs = v if isinstance(v, tuple) else (v,)
        if all(lo <= x <= hi for x in xs):
            return v
        shown = fmt(list(v)) if isinstance(v, tuple) else fmt(v)
        self.add(path, f"must be {'all ' if isinstance(v, tuple) else ''}in [{lo:g}, {hi:g}]{' ' + unit if unit else ''}, "
                       f"got {shown}")
        return None

    def name(self, path: str, v: str | None, max_len: int, allowed: str) -> str | None:
        """A name of safe characters (labels, files, run directories), else None and the problem."""
        if v is None:
            return None
        if len(v) > max_len or not _SAFE_NAME.fullmatch(v) or v.startswith("."):
            shown = fmt(v if len(v) <= max_len else v[:max_len] + "...")
            self.add(path, f"must be at most {max_len} {allowed}, got {shown}")
            return None
        return v


def positive(x: float) -> bool:
    return x > 0


def nonnegative(x: float) -> bool:
    return x >= 0
