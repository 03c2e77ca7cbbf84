"""The package's import graph, read from its source: folders as floors, no circles.

Every import counts, those inside functions included. The floors, from the
bottom: the case schema and what both engines share (`pbd_vs_fem/*.py`, and
`pbd_vs_fem/fast/` where it exists), the two engines `pbd/` and `fem/` (which
never import each other), the comparison measures, studies and outputs
(`comparisons/measures`, `studies`, `outputs`), and the CLI on top. A module
may import only from its own floor or below.

An import inside a function is allowed only for an optional dependency or a
measured start-up cost, and says so on its line with a ``# lazy:`` comment.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pbd_vs_fem"
NAME = "pbd_vs_fem"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _absolute(mod: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = mod.split(".") if is_package else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(mod: str, path: Path, known: set[str]):
    """(target module, line number, inside a function, source line) of each own import."""
    tree = ast.parse(path.read_text(), str(path))
    lines = path.read_text().splitlines()
    is_package = path.name == "__init__.py"
    found = []

    def resolve(name: str) -> str | None:
        while name and name not in known:
            name = name.rpartition(".")[0]
        return name or None

    def visit(node, in_function: bool):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                names = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = _absolute(mod, is_package, child)
                names = [f"{base}.{a.name}" for a in child.names]
            else:
                visit(child, inner)
                continue
            for name in names:
                if name.split(".")[0] != NAME:
                    if in_function:
                        found.append((None, child.lineno, True, lines[child.lineno - 1]))
                    continue
                target = resolve(name)
                if target and target != mod:
                    found.append((target, child.lineno, in_function, lines[child.lineno - 1]))

    visit(tree, False)
    return found


def floor(mod: str) -> tuple[int, str]:
    """(height, room) of a module: the room tells apart the two engines on one floor."""
    parts = mod.split(".")
    sub = parts[1] if len(parts) > 1 else ""
    if sub == "cli":
        return 5, "cli"
    if sub == "comparisons":
        layer = parts[2] if len(parts) > 2 else ""
        return {"measures": (2, "measures"), "studies": (3, "studies"), "outputs": (4, "outputs")}.get(
            layer, (2, "comparisons")
        )
    if sub in ("pbd", "fem"):
        return 1, sub
    return 0, "bottom"


@pytest.fixture(scope="module")
def graph():
    mods = modules()
    known = set(mods)
    return {m: imports(m, p, known) for m, p in mods.items()}


def test_the_reader_sees_the_package(graph):
    assert f"{NAME}.pbd" in graph and f"{NAME}.fem" in graph and f"{NAME}.comparisons" in graph
    # the reader resolves relative imports: the pbd package imports its engine
    targets = {t for t, *_ in graph[f"{NAME}.pbd"]}
    assert any(t.startswith(f"{NAME}.pbd.") for t in targets)


def _cycle(graph) -> list[str] | None:
    edges = {m: sorted({t for t, *_ in imps if t}) for m, imps in graph.items()}
    colour: dict[str, int] = {}
    stack: list[str] = []

    def dfs(m):
        colour[m] = 1
        stack.append(m)
        for t in edges.get(m, ()):
            if colour.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in colour:
                found = dfs(t)
                if found:
                    return found
        colour[m] = 2
        stack.pop()
        return None

    for m in sorted(edges):
        if m not in colour:
            found = dfs(m)
            if found:
                return found
    return None


def test_the_cycle_finder_finds_a_cycle():
    fake = {"a": [("b", 1, False, "")], "b": [("c", 1, True, "")], "c": [("a", 1, False, "")], "d": []}
    assert _cycle(fake) == ["a", "b", "c", "a"]
    assert _cycle({"a": [("b", 1, False, "")], "b": []}) is None


def _parent_package(mod: str, target: str) -> bool:
    # a module's own package __init__ (a package's face re-exporting it) is no arrow back up
    return mod.startswith(target + ".")


def test_no_import_circle(graph):
    edges = {m: [i for i in imps if i[0] and not _parent_package(m, i[0])] for m, imps in graph.items()}
    assert _cycle(edges) is None, " -> ".join(_cycle(edges))


def test_every_import_stands_on_its_floor_or_below(graph):
    wrong = []
    for mod, imps in graph.items():
        height, room = floor(mod)
        for target, line, _inner, _src in imps:
            if target is None or _parent_package(mod, target):
                continue
            t_height, t_room = floor(target)
            if t_height > height or (t_height == height == 1 and t_room != room):
                wrong.append(f"{mod}:{line} imports {target}")
    assert not wrong, "\n".join(wrong)


def test_imports_inside_functions_are_few_and_say_why(graph):
    inner = {(mod, line): src.strip() for mod, imps in graph.items() for _t, line, fn, src in imps if fn}
    unmarked = [f"{mod}:{line}: {src}" for (mod, line), src in sorted(inner.items()) if "# lazy:" not in src]
    assert not unmarked, "\n".join(unmarked)
    # 9 today, each in one place: matplotlib (figures.headless, two lines:
    # the backend is chosen between them), the optional dependencies (numba:
    # pbd/fast.compiled and fem/fast.compiled; pypardiso, gmsh, dask), the
    # CLI's studies (cli/common.work) and pyamg for the PBD fixed point;
    # the cap keeps new ones honest
    assert len(inner) <= 8, sorted(inner)
