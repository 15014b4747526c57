"""The package's layout: no import cycle among cc_viz's modules, imports point down the layers, and
only cc_viz/viz imports viser.

The import graph is read from the source files with ast (nothing is imported), and it includes
imports inside functions: an import made late (to start faster, or to load viser only when needed)
still makes the modules depend on each other, so it may not close a cycle either. ``if
TYPE_CHECKING:`` blocks are skipped (they are never run).
"""

from __future__ import annotations

import ast
import pathlib

PACKAGE = pathlib.Path(__file__).resolve().parents[2] / "cc_viz"

# Low to high: a module may import its own layer and those before it (cli, the entry, is last).
LAYERS = ["util", "model", "belief", "planning", "control", "task", "trial", "learning", "batch", "app", "viz", "cli"]
UPWARD_ALLOWED = {
    # headless --record writes replays with the viewer's recorder, imported in the one function
    # that needs it: a headless run without --record never loads viser.
    ("cc_viz.batch.headless", "cc_viz.viz.record"),
    # headless --video draws P and its regions with the viewer's path model (no viser), likewise.
    ("cc_viz.batch.headless", "cc_viz.viz.video"),
}


def _modules() -> dict[str, pathlib.Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        parts = list(p.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = p
    return out


def _imports(path: pathlib.Path, module: str, is_package: bool, known: set[str] = frozenset()) -> set[str]:
    """Every module name ``path`` imports (at any depth), absolute; ``from a import b`` of a known
    module a.b names a.b only (cc_viz's package __init__s import nothing)."""
    names: set[str] = set()
    package = module if is_package else module.rpartition(".")[0]

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            if isinstance(child, ast.Import):
                names.update(a.name for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    parts = package.split(".")
                    base = ".".join(parts[:len(parts) - child.level + 1] + ([base] if base else []))
                subs = {f"{base}.{a.name}" for a in child.names} & set(known)
                names.update(subs)
                if len(subs) < len(child.names):
                    names.add(base)
            visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8")))
    return names


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    graph = {}
    for m, p in mods.items():
        deps = {n for n in _imports(p, m, p.name == "__init__.py", set(mods)) if n in mods and n != m}
        # a package's __init__ is imported with any of its modules, but cc_viz's are docstrings only
        graph[m] = {d for d in deps if d != "cc_viz" and not m.startswith(d + ".")}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle (its modules in order, the first repeated at the end), or None."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def dfs(v: str) -> list[str] | None:
        state[v] = 1
        path.append(v)
        for w in sorted(graph[v]):
            if state.get(w) == 1:
                return path[path.index(w):] + [w]
            if w not in state and (found := dfs(w)):
                return found
        state[v] = 2
        path.pop()
        return None

    for v in sorted(graph):
        if v not in state and (found := dfs(v)):
            return found
    return None


def _layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else -1


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycle_among_the_modules_function_level_imports_included():
    cycle = _cycle(_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_every_module_is_in_a_layer():
    loose = sorted(m for m in _modules() if _layer(m) < 0 and m not in ("cc_viz", "cc_viz.__main__"))
    assert not loose, f"modules outside the layers {LAYERS}: {loose}"


def test_imports_point_down_the_layers():
    up = sorted((m, d) for m, deps in _graph().items() for d in deps
                if _layer(d) > _layer(m) >= 0 and (m, d) not in UPWARD_ALLOWED)
    assert not up, "imports of a higher layer: " + ", ".join(f"{m} -> {d}" for m, d in up)


def test_only_cc_viz_viz_imports_viser():
    mods = _modules()
    bad = sorted(m for m, p in mods.items() if not (m == "cc_viz.viz" or m.startswith("cc_viz.viz."))
                 and any(n == "viser" or n.startswith("viser.") for n in _imports(p, m, p.name == "__init__.py")))
    assert not bad, f"viser imported outside cc_viz/viz: {bad}"


MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60
# The only exceptions, each with its reason:
SIZE_EXCEPTIONS = {
    # The compiled step is one file on purpose: numba caches compiled functions per source file,
    # and its parts call each other inlined; split, each file would compile and cache apart.
    "cc_viz.control.kernels": MAX_MODULE_LINES * 3,
    # The step's loop (the stop reasons between its parts, in order), kept whole in the kernels.
    "cc_viz.control.kernels.run_steps": 70,
}


def _sizes() -> tuple[dict[str, int], dict[str, int]]:
    """Lines per module and per function (methods and nested functions included, named
    ``module.Class.method`` / ``module.outer.inner``), decorators counted with what they decorate."""
    modules, functions = {}, {}
    for m, p in _modules().items():
        tree = ast.parse(p.read_text(encoding="utf-8"))
        modules[m] = len(p.read_text(encoding="utf-8").splitlines())

        def visit(node: ast.AST, prefix: str) -> None:
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    name = f"{prefix}.{child.name}"
                    if not isinstance(child, ast.ClassDef):
                        start = min([child.lineno] + [d.lineno for d in child.decorator_list])
                        functions[name] = child.end_lineno - start + 1
                    visit(child, name)
                else:
                    visit(child, prefix)

        visit(tree, m)
    return modules, functions


def test_no_module_over_400_lines_and_no_function_over_60():
    modules, functions = _sizes()
    big = sorted(f"{m} ({n} lines)" for m, n in modules.items() if n > SIZE_EXCEPTIONS.get(m, MAX_MODULE_LINES))
    long = sorted(f"{f} ({n} lines)" for f, n in functions.items() if n > SIZE_EXCEPTIONS.get(f, MAX_FUNCTION_LINES))
    assert not big and not long, f"modules over {MAX_MODULE_LINES} lines: {big}; functions over {MAX_FUNCTION_LINES}: {long}"


def test_no_function_of_the_step_takes_more_than_8_parameters():
    # Named state (structured records) instead of long positional argument lists.
    tree = ast.parse((PACKAGE / "control" / "kernels.py").read_text(encoding="utf-8"))
    wide = sorted(f"{n.name} ({len(n.args.args)})" for n in tree.body
                  if isinstance(n, ast.FunctionDef) and len(n.args.args) > 8)
    assert not wide, f"step functions with more than 8 parameters: {wide}"


def test_the_size_exceptions_are_still_needed():
    modules, functions = _sizes()
    sizes = {**modules, **functions}
    unneeded = sorted(k for k in SIZE_EXCEPTIONS
                      if sizes.get(k, 0) <= (MAX_MODULE_LINES if k in modules else MAX_FUNCTION_LINES))
    assert not unneeded, f"no longer over the limit (remove from SIZE_EXCEPTIONS): {unneeded}"


def _defined(path: pathlib.Path) -> set[str]:
    """The names a module defines at its top level (functions, classes, assignments), not imports."""
    out = set()
    for n in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(n.name)
        elif isinstance(n, (ast.Assign, ast.AnnAssign)):
            for t in (n.targets if isinstance(n, ast.Assign) else [n.target]):
                out.update(x.id for x in ast.walk(t) if isinstance(x, ast.Name))
    return out


def test_names_are_imported_from_the_module_that_defines_them():
    """No re-export facades: ``from cc_viz.a import name`` (in the package and its tests) names a
    module of a, or something a itself defines."""
    mods = _modules()
    defined = {m: _defined(p) for m, p in mods.items()}
    files = [*PACKAGE.rglob("*.py"), *(PACKAGE.parent / "tests").rglob("*.py")]
    bad = sorted(f"{p.relative_to(PACKAGE.parent)}:{n.lineno}: {a.name} from {n.module}"
                 for p in files for n in ast.walk(ast.parse(p.read_text(encoding="utf-8")))
                 if isinstance(n, ast.ImportFrom) and n.level == 0 and n.module in mods
                 for a in n.names if f"{n.module}.{a.name}" not in mods and a.name not in defined[n.module])
    assert not bad, "imported from a module that does not define it: " + ", ".join(bad)
