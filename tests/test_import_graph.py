"""The package's import graph, read from the source with `ast` (nothing is imported).

A cycle between modules makes import order matter and hides which module a concept belongs to.
Imports at module level (including those under `if` / `try`, not under `if TYPE_CHECKING`) are
the graph that must stay acyclic; importing `a.b.c` counts as importing the packages `a` and
`a.b` too (their `__init__` runs first). Imports inside functions are a second graph: with them,
no cycle may pass through the modules issue 39 freed (`FIXED`); the cycles that remain run
through the `adaptation` package, whose `__init__` imports its machinery (it re-exports `adapt`)
while `mjxrestore.config` imports its `AdaptConfig`, and through `mjxrestore` / `pipeline` (the
top-level functions import their modules when called). Imports inside functions are only those
(`LOCAL_IMPORTS`), the command line's and the top-level functions'. `python
tests/test_import_graph.py` prints the cycles.
"""

from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent / "mjxrestore"

# Modules whose cycles are fixed, in the function-level graph too (issue 39, items 2 and 5).
FIXED = ("mjxrestore.config", "mjxrestore.outputs", "mjxrestore.rl", "mjxrestore.env",
         "mjxrestore.motion")
# Packages whose `__init__` imports their machinery (issue 39, item 4): left out of that check.
REEXPORTING_PACKAGES = ("mjxrestore.adaptation", "mjxrestore.correction")
# The package's modules imported inside functions, outside the command line (which imports a
# command's modules when it runs, so that `--help` and `info` stay fast) and the top-level
# functions of `mjxrestore/__init__` (which keep `import mjxrestore` at the cost of JAX and
# MuJoCo): the config imports the adaptation package, whose modules need the config; and what
# `import mjxrestore` imports leaves the motion formats and processing, which import jaxlie and
# Flax, to the first file read or written.
LOCAL_IMPORTS = {
    "mjxrestore.adaptation.core": {"mjxrestore.config"},
    "mjxrestore.rl.evaluate": {"mjxrestore.config"},
    "mjxrestore.rl.export": {"mjxrestore.config"},
    "mjxrestore.motion.export": {"mjxrestore.motion.formats", "mjxrestore.motion.formats.bvh",
                                 "mjxrestore.motion.formats.smpl"},
    "mjxrestore.motion.io": {"mjxrestore.motion.processing", "mjxrestore.motion.support"},
}


def module_files() -> dict[str, pathlib.Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST):
    """(node, inside a function) of every import statement that runs at some point."""
    def walk(node, in_function):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.orelse:
                    yield from walk(ast.Module(body=[sub], type_ignores=[]), in_function)
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child, in_function
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                      ast.Lambda))
            yield from walk(child, inner)

    yield from walk(tree, False)


def _targets(node, module: str, is_package: bool, modules) -> set[str]:
    """The package's modules an import statement imports."""
    def known(name):  # the longest prefix of `name` that is one of the package's modules
        parts = name.split(".")
        for k in range(len(parts), 0, -1):
            if ".".join(parts[:k]) in modules:
                return ".".join(parts[:k])
        return None

    if isinstance(node, ast.Import):
        return {t for t in (known(a.name) for a in node.names) if t}
    if node.level:
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[:len(base) - node.level + 1]
        source = ".".join(base + ([node.module] if node.module else []))
    else:
        source = node.module or ""
    out = set()
    for a in node.names:
        t = known(f"{source}.{a.name}") if f"{source}.{a.name}" in modules else known(source)
        if t:
            out.add(t)
    return out


def _with_packages(targets: set[str], module: str) -> set[str]:
    """`targets` and the packages above them: importing `a.b.c` runs `a/__init__` and
    `a/b/__init__` first, except the packages of `module` itself (already running)."""
    mine = {".".join(module.split(".")[:k]) for k in range(1, module.count(".") + 1)}
    above = {".".join(t.split(".")[:k]) for t in targets for k in range(1, t.count(".") + 1)}
    return set(targets) | (above - mine)


def import_graphs():
    """(module-level graph, function-level graph): module -> set of the package's modules."""
    files = module_files()
    top: dict[str, set[str]] = {m: set() for m in files}
    inner: dict[str, set[str]] = {m: set() for m in files}
    for module, path in files.items():
        tree = ast.parse(path.read_text(), str(path))
        for node, in_function in _imports(tree):
            targets = _targets(node, module, path.name == "__init__.py", files)
            targets = _with_packages(targets, module) - {module}
            (inner if in_function else top)[module] |= targets
    return top, inner


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), sorted."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def _union(a, b):
    return {k: a.get(k, set()) | b.get(k, set()) for k in set(a) | set(b)}


def _under(module: str, packages) -> bool:
    return any(module == f or module.startswith(f + ".") for f in packages)


def test_the_graph_reads_the_package():
    """The reader finds the modules and the edges everyone knows are there."""
    top, inner = import_graphs()
    assert {"mjxrestore.cli", "mjxrestore.rl.run", "mjxrestore.motion.clip"} <= set(top)
    assert "mjxrestore.env.imitation" in top["mjxrestore.rl.trainer"]
    assert "mjxrestore.motion.clip" in top["mjxrestore.motion.io"]
    assert any(inner.values())  # imports inside functions are seen, as a graph of their own


def test_no_import_cycle_at_module_level():
    """No cycle among the imports that run when a module is imported."""
    top, _ = import_graphs()
    assert cycles(top) == []


def test_no_import_cycle_through_the_fixed_modules():
    """Counting imports inside functions too, no cycle passes through the config, the output
    policy, the env, the motion package or the RL package (config -> rl/run -> rl/evaluate ->
    rl/run, motion/clip -> export -> formats -> clip were two), other than through the
    adaptation or correction package (whose `__init__` re-exports its machinery)."""
    top, inner = import_graphs()
    graph = {m: {t for t in targets if not _under(t, REEXPORTING_PACKAGES)}
             for m, targets in _union(top, inner).items()
             if not _under(m, REEXPORTING_PACKAGES)}
    assert [c for c in cycles(graph) if any(_under(m, FIXED) for m in c)] == []


def test_imports_inside_functions_are_the_known_ones():
    """Every other import of the package's modules is at module top (issue 39, item 4)."""
    _, inner = import_graphs()
    local = {m: t for m, t in inner.items() if t and m not in ("mjxrestore", "mjxrestore.cli")}
    assert local == LOCAL_IMPORTS


if __name__ == "__main__":  # the cycles that remain, for a report
    top, inner = import_graphs()
    print("module level:", cycles(top) or "none")
    for c in cycles(_union(top, inner)):
        print("with imports inside functions:", " ".join(c))
