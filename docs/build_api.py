"""Build the API reference from the docstrings: ``python docs/build_api.py [OUT]`` (default docs/api/,
not committed), with pdoc (the test extra installs it). Google-style docstrings, as the code writes them.

Every warning pdoc gives is an error (status 1, each one printed), except one pdoc bug: it resolves
the annotations of a NamedTuple's ``__init__`` in the wrong namespace under ``from __future__ import
annotations`` ("Error parsing type annotation ForwardRef(...) for <class>.__init__"; pdoc issue 765)
- those are let through only when the class really is a NamedTuple. ``tests/packaging/test_api_docs.py``
runs this, so CI builds the reference on every run.
"""

from __future__ import annotations

import importlib
import os
import pathlib
import re
import sys
import warnings

ROOT = pathlib.Path(__file__).resolve().parents[1]
_NAMEDTUPLE_BUG = re.compile(r"Error parsing type annotation ForwardRef\('.*'\) for (cc_viz(?:\.\w+)+)\.__init__\.")


def _is_namedtuple(qualname: str) -> bool:
    module, _, cls = qualname.rpartition(".")
    try:
        obj = getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError):
        return False
    return isinstance(obj, type) and issubclass(obj, tuple) and hasattr(obj, "_fields")


def problems(messages: list[str]) -> list[str]:
    """The warnings that fail the build (all but pdoc's NamedTuple bug on a real NamedTuple)."""
    out = []
    for m in messages:
        bug = _NAMEDTUPLE_BUG.search(m)
        if not (bug and _is_namedtuple(bug.group(1))):
            out.append(m)
    return out


def build(out: pathlib.Path) -> list[str]:
    """Write the HTML reference of every cc_viz module into ``out``; returns the failing warnings."""
    os.environ.setdefault("PDOC_ALLOW_EXEC", "1")  # importing MuJoCo loads glfw, which runs a child process
    sys.path.insert(0, str(ROOT))
    import pdoc
    import pdoc.render

    pdoc.render.configure(docformat="google", footer_text="cc-viz")
    pdoc_dir = str(pathlib.Path(pdoc.__file__).parent)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pdoc.pdoc("cc_viz", output_directory=out)
    mine = [str(w.message) for w in caught if str(w.filename).startswith(pdoc_dir)]  # not third parties' own
    return problems(mine)


def main(argv: list[str]) -> int:
    out = pathlib.Path(argv[1]) if len(argv) > 1 else ROOT / "docs" / "api"
    bad = build(out)
    for m in bad:
        print(f"pdoc: {m}", file=sys.stderr)
    if bad:
        print(f"{len(bad)} warning(s): the API reference must build without any", file=sys.stderr)
        return 1
    print(f"wrote {out / 'index.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
