"""TOML read with bounds checked first: ``tomllib`` is recursive (deep inline arrays or tables
raise RecursionError), slow on deep dotted headers (``[a.a.a...]``: quadratic in the depth) and
refuses long integers with a ValueError. :func:`read` scans the text once, cheaply, and refuses
such a file before ``tomllib`` sees it, with one line saying what is allowed."""

from __future__ import annotations

import tomllib

#: Nesting of tables, dotted keys and arrays, all counted together (a task needs 4).
MAX_DEPTH = 16
#: Characters of one bare value (a number, a date, true/false).
MAX_TOKEN_CHARS = 100
_TOKEN = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_+-.:")


def read(text: str) -> dict:
    """The TOML ``text`` as data.

    Raises:
        ValueError: one line (no file name): too deep, a value too long, or not valid TOML.
    """
    problem = scan(text)
    if problem:
        raise ValueError(problem)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"not valid TOML: {e}") from None
    except RecursionError:  # the scan's bound should make this unreachable: a refusal all the same
        raise ValueError(f"not valid TOML: nested too deeply (at most {MAX_DEPTH})") from None
    except (ValueError, OverflowError, MemoryError) as e:
        raise ValueError(f"not valid TOML: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None


def _string_end(text: str, i: int) -> int:
    """The index just past the string starting at ``text[i]`` (a quote); the line's end if unterminated."""
    q = text[i]
    if text.startswith(q * 3, i):
        j = i + 3
        while True:
            k = text.find(q * 3, j)
            if k < 0:
                return len(text)
            if q == '"' and _escaped(text, k):
                j = k + 1
                continue
            k += 3
            for _ in range(2):  # a closing delimiter may follow up to two quotes of content
                if k < len(text) and text[k] == q:
                    k += 1
            return k
    j = i + 1
    while j < len(text) and text[j] != "\n":
        if q == '"' and text[j] == "\\":
            j += 2
            continue
        if text[j] == q:
            return j + 1
        j += 1
    return j


def _escaped(text: str, k: int) -> bool:
    n = 0
    while k - 1 - n >= 0 and text[k - 1 - n] == "\\":
        n += 1
    return n % 2 == 1


def scan(text: str) -> str | None:
    """Why ``text`` is refused before parsing (nesting deeper than :data:`MAX_DEPTH`, a value
    longer than :data:`MAX_TOKEN_CHARS`), or None. Linear; not a TOML check (``tomllib`` is)."""
    return _Scanner(text).run()


class _Scanner:
    """:func:`scan`'s one pass: where it is (``i``, ``line``), the parts of the last [table]
    header, the '[' / '{' open in values with their depth, and whether a key is being read."""

    def __init__(self, text: str):
        self.text, self.n, self.i, self.line = text, len(text), 0, 1
        self.header = 0          # parts of the last [table] header
        self.opened: list[tuple[str, int]] = []  # open '[' / '{' in values, with their depth
        self.in_key, self.fresh, self.parts, self.cur = True, True, 1, 0

    def deep(self) -> str:
        return f"line {self.line}: tables, dotted keys and arrays nested more than {MAX_DEPTH} deep"

    def run(self) -> str | None:
        text, n = self.text, self.n
        while self.i < n:
            ch = text[self.i]
            if ch == "\n":
                self.line += 1
                if not self.opened:
                    self.in_key, self.fresh, self.parts = True, True, 1
                self.i += 1
            elif ch in " \t\r":
                self.i += 1
            elif ch == "#":
                j = text.find("\n", self.i)
                self.i = n if j < 0 else j
            elif ch in "\"'":
                self.i, self.fresh = _string_end(text, self.i), False
            else:
                problem = self.key(ch) if self.in_key else self.value(ch)
                if problem:
                    return problem
        return None

    def key(self, ch: str) -> str | None:
        """One character of a key (or a [table] header): the depth of its dotted parts."""
        base = self.opened[-1][1] if self.opened else self.header
        if ch == "[" and self.fresh and not self.opened:  # a [table] or [[array of tables]] header
            text, j, self.header = self.text, self.i, 1
            while j < self.n and text[j] not in "\n#":
                if text[j] in "\"'":
                    j = _string_end(text, j)
                    continue
                self.header += text[j] == "."
                j += 1
            if self.header > MAX_DEPTH:
                return self.deep()
            self.i = j
            return None
        self.fresh = False
        if ch == ".":
            self.parts += 1
            if base + self.parts > MAX_DEPTH:
                return self.deep()
        elif ch == "=":
            self.in_key, self.cur = False, base + self.parts
        elif ch == "}" and self.opened:  # an empty inline table
            self.opened.pop()
            self.in_key, self.cur = False, self.opened[-1][1] if self.opened else self.cur
        self.i += 1
        return None

    def value(self, ch: str) -> str | None:
        """One character of a value: arrays and inline tables opened and closed, a bare value's length."""
        opened = self.opened
        if ch in "[{":
            self.cur += 1
            if self.cur > MAX_DEPTH:
                return self.deep()
            opened.append((ch, self.cur))
            if ch == "{":
                self.in_key, self.parts = True, 1
        elif ch in "]}":
            if opened:
                opened.pop()
            self.cur = opened[-1][1] if opened else self.cur
        elif ch == ",":
            if opened and opened[-1][0] == "{":
                self.in_key, self.parts = True, 1
            elif opened:
                self.cur = opened[-1][1]
        elif ch in _TOKEN:
            j = self.i
            while j < self.n and self.text[j] in _TOKEN:
                j += 1
            if j - self.i > MAX_TOKEN_CHARS:
                return f"line {self.line}: a value of {j - self.i:,} characters; a number may have at most {MAX_TOKEN_CHARS}"
            self.i = j
            return None
        self.i += 1
        return None
