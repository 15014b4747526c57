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
    n, i, line = len(text), 0, 1
    header = 0          # parts of the last [table] header
    opened: list[tuple[str, int]] = []  # open '[' / '{' in values, with their depth
    in_key, fresh, parts, cur = True, True, 1, 0
    deep = f"line {{}}: tables, dotted keys and arrays nested more than {MAX_DEPTH} deep"
    while i < n:
        ch = text[i]
        if ch == "\n":
            line += 1
            if not opened:
                in_key, fresh, parts = True, True, 1
            i += 1
            continue
        if ch in " \t\r":
            i += 1
            continue
        if ch == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        if ch in "\"'":
            i, fresh = _string_end(text, i), False
            continue
        if in_key:
            base = opened[-1][1] if opened else header
            if ch == "[" and fresh and not opened:  # a [table] or [[array of tables]] header
                j, header = i, 1
                while j < n and text[j] not in "\n#":
                    if text[j] in "\"'":
                        j = _string_end(text, j)
                        continue
                    header += text[j] == "."
                    j += 1
                if header > MAX_DEPTH:
                    return deep.format(line)
                i = j
                continue
            fresh = False
            if ch == ".":
                parts += 1
                if base + parts > MAX_DEPTH:
                    return deep.format(line)
            elif ch == "=":
                in_key, cur = False, base + parts
            elif ch == "}" and opened:  # an empty inline table
                opened.pop()
                in_key, cur = False, opened[-1][1] if opened else cur
            i += 1
            continue
        if ch in "[{":
            cur += 1
            if cur > MAX_DEPTH:
                return deep.format(line)
            opened.append((ch, cur))
            if ch == "{":
                in_key, parts = True, 1
        elif ch in "]}":
            if opened:
                opened.pop()
            cur = opened[-1][1] if opened else cur
        elif ch == ",":
            if opened and opened[-1][0] == "{":
                in_key, parts = True, 1
            elif opened:
                cur = opened[-1][1]
        elif ch in _TOKEN:
            j = i
            while j < n and text[j] in _TOKEN:
                j += 1
            if j - i > MAX_TOKEN_CHARS:
                return f"line {line}: a value of {j - i:,} characters; a number may have at most {MAX_TOKEN_CHARS}"
            i = j
            continue
        i += 1
    return None
