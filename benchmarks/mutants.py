"""Mutation testing of `pbd_vs_fem/comparisons`: how many one-token changes
to the code the tests fail to notice.

Each mutant changes one thing in one function of the package: an
arithmetic operator (+ -, * /, ** *), a comparison (< <=, > >=, == !=,
< >), a sign (-x -> x), a number (n -> n + 1; x -> 2 x, 0.0 -> 1.0), a
boolean operator (and or), or a min/max-like call (min max, argmin argmax,
any all). The mutated module is written into a scratch copy of the tree (a
git revision's, so that the tests of another revision can be scored on the
same footing).

Which tests run for a mutant is measured, not listed: the whole suite runs
once, unmutated, in the scratch tree with a call tracer (``--map-workers``
pytest-xdist processes), which records for every test the functions of the
package that its call and its fixtures execute, its duration and whether it
passes. A mutant in function F then runs only the passing tests that
executed F, fastest first and as many as fit in ``--budget`` seconds of
their unmutated time (at least one; the end-to-end report and CLI tests,
tens of seconds each, mostly fall outside it), with ``-x``, in a process forked from one that has already
imported numpy, SciPy, scikit-fem, matplotlib and the engines (the mutated
package itself is imported afresh in each fork); a mutant whose tests all
pass *survives*, and one that no test executes survives as "not run". A
run longer than ``--timeout-factor`` times the tests' unmutated duration
plus ``--timeout-floor`` seconds counts as killed (a mutant that hangs a
loop is noticed). Tests that start a subprocess are not seen by the tracer.

Mutants are enumerated in a fixed order; ``--sample N`` draws about N of
them, stratified by module (each module in proportion to its mutant count,
at least one), with a seeded generator per module, so that two revisions
whose module is unchanged draw the same mutants of it::

    # the package-wide count (run from the repository root)
    python benchmarks/mutants.py --sample 60 --seed 0 --rev b1e1a11 --json before.json
    python benchmarks/mutants.py --sample 60 --seed 0 --json after.json    # the work tree

It prints one line per mutant (killed / SURVIVED, where, what), a table of
survivors per module and the survivor count scaled to the whole package
(the stratified estimate); ``--list`` only enumerates; ``--modules`` and
``--functions`` narrow the population. The map run costs about twice one
suite run; each mutant costs its selected tests' time plus about a second.
"""

from __future__ import annotations

import argparse
import ast
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import json
import math
from dataclasses import dataclass
from typing import Optional
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "pbd_vs_fem/comparisons"
#: Modules left out of the population (no behaviour of their own).
SKIP = ("__init__.py",)

_BIN = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.Pow: ast.Mult,
        ast.FloorDiv: ast.Mult}
_CMP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq, ast.NotEq: ast.Eq,
        ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn, ast.NotIn: ast.In}
_CALL = {"min": "max", "max": "min", "argmin": "argmax", "argmax": "argmin", "any": "all", "all": "any",
         "nanmin": "nanmax", "nanmax": "nanmin"}


@dataclass(frozen=True)
class Mutant:
    module: str  # file name under PACKAGE
    function: str  # qualified name of the enclosing function
    index: int  # index of the mutated node in ast.walk order of the module
    kind: str
    line: int
    what: str

    @property
    def label(self) -> str:
        return f"{self.module}:{self.line} {self.function}: {self.what}"


def _functions(tree):
    """(qualified name, node) of every function, methods included."""
    out = []

    def visit(node, prefix):
        for ch in ast.iter_child_nodes(node):
            if isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out.append((prefix + ch.name, ch))
                visit(ch, prefix + ch.name + ".")
            elif isinstance(ch, ast.ClassDef):
                visit(ch, prefix + ch.name + ".")

    visit(tree, "")
    return out


def _docstring_nodes(tree) -> set:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Module)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                ids.add(id(first.value))
    return ids


def _mutations(node):
    """The (kind, description) mutations of one node."""
    if isinstance(node, ast.BinOp) and type(node.op) in _BIN:
        yield "binop", f"{type(node.op).__name__} -> {_BIN[type(node.op)].__name__}"
    elif isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _CMP:
        yield "compare", f"{type(node.ops[0]).__name__} -> {_CMP[type(node.ops[0])].__name__}"
        if type(node.ops[0]) in (ast.Lt, ast.Gt):
            yield "compare-flip", f"{type(node.ops[0]).__name__} -> {'Gt' if isinstance(node.ops[0], ast.Lt) else 'Lt'}"
    elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        yield "sign", "-x -> x"
    elif isinstance(node, ast.Constant) and type(node.value) in (int, float):
        yield "number", f"{node.value!r} -> {_new_number(node.value)!r}"
    elif isinstance(node, ast.BoolOp):
        yield "boolop", f"{type(node.op).__name__} -> {'Or' if isinstance(node.op, ast.And) else 'And'}"
    elif isinstance(node, ast.Call):
        name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", None)
        if name in _CALL:
            yield "call", f"{name} -> {_CALL[name]}"


def _new_number(v):
    if isinstance(v, int):
        return v + 1
    return 1.0 if v == 0 else 2.0 * v


def enumerate_mutants(source: str, module: str) -> list[Mutant]:
    tree = ast.parse(source)
    skip = _docstring_nodes(tree)
    index = {id(n): i for i, n in enumerate(ast.walk(tree))}
    out = []
    seen = set()
    for fname, fnode in _functions(tree):
        for node in ast.walk(fnode):
            if id(node) in skip or (id(node), fname) in seen:
                continue
            # annotations and default arguments are not behaviour of the body
            for kind, what in _mutations(node):
                out.append(Mutant(module, fname, index[id(node)], kind, getattr(node, "lineno", 0), what))
            seen.add((id(node), fname))
    # a nested function's nodes also lie in its parent: keep the innermost name
    best = {}
    for m in out:
        key = (m.index, m.kind)
        if key not in best or len(m.function) > len(best[key].function):
            best[key] = m
    return sorted(best.values(), key=lambda m: (m.module, m.index, m.kind))


def apply(source: str, mutant: Mutant) -> str:
    tree = ast.parse(source)
    node = list(ast.walk(tree))[mutant.index]
    if mutant.kind == "binop":
        node.op = _BIN[type(node.op)]()
    elif mutant.kind == "compare":
        node.ops = [_CMP[type(node.ops[0])]()]
    elif mutant.kind == "compare-flip":
        node.ops = [ast.Gt() if isinstance(node.ops[0], ast.Lt) else ast.Lt()]
    elif mutant.kind == "sign":
        node.op = ast.UAdd()
    elif mutant.kind == "number":
        node.value = _new_number(node.value)
    elif mutant.kind == "boolop":
        node.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
    elif mutant.kind == "call":
        if isinstance(node.func, ast.Attribute):
            node.func.attr = _CALL[node.func.attr]
        else:
            node.func.id = _CALL[node.func.id]
    else:  # pragma: no cover
        raise ValueError(f"unknown mutation kind {mutant.kind!r}")
    return ast.unparse(ast.fix_missing_locations(tree)) + "\n"


def _tree(rev, dest: Path) -> None:
    """The source tree (package, tests, docs, README) at `rev` (None: the work tree)."""
    if rev is None:
        for name in ("pbd_vs_fem", "tests", "docs", "README.md", "pyproject.toml"):
            src = ROOT / name
            if src.is_dir():
                shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            elif src.exists():
                shutil.copy2(src, dest / name)
        return
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)


def _exit_on_term(signum, frame):  # pragma: no cover - a stopped run cleans its scratch tree
    raise SystemExit(128 + signum)


# ------------------------------------------------------------ the map ---
_PLUGIN = r'''
"""Records, per test, the functions of the mutated package it executes."""
import json, os, sys, threading, time
import pytest

_PKG = os.path.join(os.environ["MUTANTS_TREE"], "pbd_vs_fem", "comparisons") + os.sep
_stack = [set()]
_fixtures = {}   # fixture key -> [functions, seconds]
_nodes = {}


def _name(code):
    parts = [p for p in code.co_qualname.split(".") if p != "<locals>"]
    while parts and parts[-1].startswith("<"):   # comprehensions, lambdas: their function
        parts.pop()
    return ".".join(parts)


def _tracer(frame, event, arg):
    code = frame.f_code
    if code.co_filename.startswith(_PKG):
        _stack[-1].add(code.co_filename[len(_PKG):] + ":" + _name(code))
    return None


def _key(fd):
    return f"{fd.baseid}::{fd.argname}"


@pytest.hookimpl(wrapper=True)
def pytest_fixture_setup(fixturedef, request):
    entry = _fixtures.setdefault(_key(fixturedef), [set(), 0.0])
    _stack.append(entry[0])
    t0 = time.perf_counter()
    try:
        return (yield)
    finally:
        entry[1] += time.perf_counter() - t0
        _stack.pop()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    s = set()
    _stack.append(s)
    t0 = time.perf_counter()
    try:
        return (yield)
    finally:
        _stack.pop()
        rec = _nodes.setdefault(item.nodeid, {})
        rec["functions"] = s
        rec["seconds"] = time.perf_counter() - t0
        defs = getattr(item, "_fixtureinfo", None)
        rec["fixtures"] = sorted({_key(fd) for fds in (defs.name2fixturedefs.values() if defs else ())
                                  for fd in fds})


def pytest_runtest_logreport(report):
    rec = _nodes.setdefault(report.nodeid, {})
    rec["passed"] = rec.get("passed", True) and report.outcome == "passed"


def pytest_sessionstart(session):
    sys.settrace(_tracer)
    threading.settrace(_tracer)


def pytest_sessionfinish(session):
    sys.settrace(None)
    out = os.environ["MUTANTS_MAP"] + "." + os.environ.get("PYTEST_XDIST_WORKER", "main") + ".json"
    fixtures = {k: {"functions": sorted(v[0]), "seconds": v[1]} for k, v in _fixtures.items()}
    nodes = {k: dict(v, functions=sorted(v["functions"])) if "functions" in v else v for k, v in _nodes.items()}
    with open(out, "w") as f:
        json.dump({"fixtures": fixtures, "nodes": nodes}, f)
'''


@dataclass
class TestMap:
    """For every function of the package (``module.py:qualname``), the
    passing tests that execute it and their unmutated seconds."""

    tests: dict  # function -> list of node ids
    seconds: dict  # node id -> seconds of its call
    fixtures: dict  # node id -> fixture keys
    fixture_seconds: dict  # fixture key -> seconds
    n_nodes: int
    n_failing: int

    def select(self, mutant: Mutant, budget: float = math.inf) -> tuple[list[str], int]:
        """The tests that execute the mutant's function, fastest first, as
        many as fit in `budget` seconds of unmutated time (at least one);
        and how many executing tests there are in all."""
        nodes = self.tests.get(f"{mutant.module}:{mutant.function}", [])
        out = []
        for n in nodes:
            if out and self.budget(out + [n]) > budget:
                break
            out.append(n)
        return out, len(nodes)

    def budget(self, nodes: list[str]) -> float:
        """Unmutated seconds of these tests, their fixtures included."""
        fx = {k for n in nodes for k in self.fixtures.get(n, ())}
        return sum(self.seconds.get(n, 0.0) for n in nodes) + sum(self.fixture_seconds.get(k, 0.0) for k in fx)


def build_map(tree: Path, workers: int, paths=("tests",), cache: Optional[Path] = None) -> TestMap:
    """Run the whole suite once, unmutated, with the call tracer (or read
    the record that `cache` holds; a new record is written there)."""
    if cache is not None and cache.exists():
        d = json.loads(cache.read_text())
        print(f"map: read from {cache}", flush=True)
        return _map_from(d["fixtures"], d["nodes"])
    plug = tree / "_mutants_plugin"
    plug.mkdir()
    (plug / "mutants_map_plugin.py").write_text(_PLUGIN, encoding="utf-8")
    stem = tree / "_mutants_map"
    env = dict(os.environ, PYTHONPATH=f"{tree}{os.pathsep}{plug}", MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1",
               MUTANTS_TREE=str(tree), MUTANTS_MAP=str(stem))
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "mutants_map_plugin", *paths]
    if workers > 1:
        cmd[3:3] = ["-n", str(workers)]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    tail = r.stdout.strip().splitlines()[-1:] if r.stdout.strip() else ["(no output)"]
    print(f"map: suite run with the tracer in {time.perf_counter() - t0:.0f} s: {tail[0]}", flush=True)
    fixtures, nodes = {}, {}
    for f in sorted(tree.glob("_mutants_map.*.json")):
        d = json.loads(f.read_text())
        for k, v in d["fixtures"].items():  # a fixture set up in two workers: union, longer time
            old = fixtures.setdefault(k, {"functions": [], "seconds": 0.0})
            old["functions"] = sorted(set(old["functions"]) | set(v["functions"]))
            old["seconds"] = max(old["seconds"], v["seconds"])
        for k, v in d["nodes"].items():  # the xdist controller holds the outcomes only
            nodes.setdefault(k, {}).update(v)
    if not nodes:
        raise SystemExit(f"the map run recorded no test (exit {r.returncode}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    if cache is not None:
        cache.write_text(json.dumps({"fixtures": fixtures, "nodes": nodes}), encoding="utf-8")
    return _map_from(fixtures, nodes)


def _map_from(fixtures: dict, nodes: dict) -> TestMap:
    tests: dict[str, list[str]] = {}
    passing = {n: v for n, v in nodes.items() if v.get("passed") and "functions" in v and "fixtures" in v}
    for n, v in passing.items():
        funcs = set(v["functions"])
        for k in v["fixtures"]:
            funcs |= set(fixtures.get(k, {}).get("functions", ()))
        for fn in funcs:
            tests.setdefault(fn, []).append(n)
    seconds = {n: v["seconds"] for n, v in passing.items()}
    tmap = TestMap(tests, seconds, {n: v["fixtures"] for n, v in passing.items()},
                   {k: v["seconds"] for k, v in fixtures.items()}, len(nodes), len(nodes) - len(passing))
    for fn in tests:  # the quick tests first (fixtures included): with -x a killed mutant stops early
        tests[fn].sort(key=lambda n: (tmap.budget([n]), n))
    return tmap


# ------------------------------------------------------------ running ---
def _preload(tree: Path) -> None:
    """Import what every mutant's tests need, except the mutated package."""
    sys.dont_write_bytecode = True  # a same-size mutant in the same second must not hit a stale .pyc
    os.environ.update(PYTHONPATH=str(tree), MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1", PBD_VS_FEM_CACHE="off")
    sys.path.insert(0, str(tree))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401
    import numpy  # noqa: F401
    import pytest  # noqa: F401
    import scipy.optimize  # noqa: F401
    import scipy.sparse.linalg  # noqa: F401
    import scipy.spatial  # noqa: F401
    import skfem  # noqa: F401

    for name in ("pbd_vs_fem.case", "pbd_vs_fem.geometry", "pbd_vs_fem.casefile", "pbd_vs_fem.catalogue",
                 "pbd_vs_fem.pbd", "pbd_vs_fem.fem"):
        __import__(name)
    loaded = [m for m in sys.modules if m.startswith("pbd_vs_fem.comparisons")]
    for m in loaded:  # imported by one of the above: each fork must read the mutated file
        del sys.modules[m]
    mod = sys.modules["pbd_vs_fem"]
    if hasattr(mod, "comparisons"):
        delattr(mod, "comparisons")


def run_forked(tree: Path, nodes: list[str], timeout: float) -> tuple[str, float]:
    """Run these tests in a fork of this (preloaded) process."""
    if not nodes:
        return "not run", 0.0
    t0 = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        rc = 99
        try:
            os.setpgid(0, 0)
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.dup2(null, 2)
            os.chdir(tree)
            import pytest

            rc = int(pytest.main(["-x", "-q", "-p", "no:cacheprovider", "-p", "no:randomly", *nodes]))
        finally:
            os._exit(rc)
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.perf_counter() - t0 > timeout:
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.waitpid(pid, 0)
            return "timeout", time.perf_counter() - t0
        time.sleep(0.05)
    rc = os.waitstatus_to_exitcode(status)
    return {0: "passed", 1: "failed", 5: "no tests"}.get(rc, f"error {rc}"), time.perf_counter() - t0


def stratified(mutants: list[Mutant], size: int, seed: int) -> list[Mutant]:
    """About `size` mutants, each module in proportion to its count (at least one)."""
    by = {}
    for m in mutants:
        by.setdefault(m.module, []).append(m)
    out = []
    for mod, ms in sorted(by.items()):
        n = min(len(ms), max(1, round(size * len(ms) / len(mutants))))
        out += random.Random(f"{seed}:{mod}").sample(ms, n)
    return sorted(out, key=lambda m: (m.module, m.index, m.kind))


def main(argv=None) -> int:
    signal.signal(signal.SIGTERM, _exit_on_term)
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rev", default=None, help="git revision to score (default: the work tree)")
    p.add_argument("--sample", type=int, default=60, help="about this many mutants, stratified by module (0: all)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--modules", nargs="*", default=None, help="module file names (default: all but SKIP)")
    p.add_argument("--functions", nargs="*", default=None,
                   help="only mutants inside these functions (qualified names, e.g. FEMCost.seconds_to)")
    p.add_argument("--map-workers", type=int, default=2, help="pytest-xdist processes for the map run")
    p.add_argument("--map-tests", nargs="*", default=["tests"], help="the tests the map run traces (default: all)")
    p.add_argument("--map-file", type=Path, default=None,
                   help="keep the map run's record here and reuse it when it exists (same revision only)")
    p.add_argument("--budget", type=float, default=20.0,
                   help="seconds of unmutated test time per mutant: its fastest executing tests up to this "
                        "(inf: all of them)")
    p.add_argument("--timeout-factor", type=float, default=4.0)
    p.add_argument("--timeout-floor", type=float, default=30.0)
    p.add_argument("--list", action="store_true", help="only enumerate the mutants")
    p.add_argument("--json", default=None, help="write every mutant's outcome here")
    args = p.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="mutants-") as tmp:
        tree = Path(tmp)
        _tree(args.rev, tree)
        pkg = tree / PACKAGE
        names = args.modules or sorted(f.name for f in pkg.glob("*.py") if f.name not in SKIP)
        sources = {n: (pkg / n).read_text(encoding="utf-8") for n in names if (pkg / n).exists()}
        mutants = [m for n, s in sources.items() for m in enumerate_mutants(s, n)]
        if args.functions:
            mutants = [m for m in mutants if m.function in args.functions
                       or any(m.function.startswith(f + ".") for f in args.functions)]
        population = {}
        for m in mutants:
            population[m.module] = population.get(m.module, 0) + 1
        if args.sample and args.sample < len(mutants):
            mutants = stratified(mutants, args.sample, args.seed)
        print(f"{sum(population.values())} mutants in {len(sources)} modules of {PACKAGE} "
              f"({args.rev or 'work tree'}); running {len(mutants)} (stratified, seed {args.seed})", flush=True)
        if args.list:
            for m in mutants:
                print("  " + m.label)
            return 0
        tmap = build_map(tree, args.map_workers, args.map_tests, args.map_file)
        print(f"map: {tmap.n_nodes} tests, {tmap.n_failing} not passing unmutated (left out), "
              f"{len(tmap.tests)} functions of the package executed", flush=True)
        _preload(tree)
        results, t0 = [], time.perf_counter()
        for i, m in enumerate(mutants, 1):
            nodes, n_all = tmap.select(m, args.budget)
            timeout = args.timeout_factor * tmap.budget(nodes) + args.timeout_floor
            path = pkg / m.module
            try:
                path.write_text(apply(sources[m.module], m), encoding="utf-8")
                status, sec = run_forked(tree, nodes, timeout)
            finally:
                path.write_text(sources[m.module], encoding="utf-8")
            alive = status in ("passed", "no tests", "not run")
            results.append((m, status, alive, len(nodes), sec))
            print(f"[{i}/{len(mutants)}] {'SURVIVED' if alive else 'killed  '} {m.label} "
                  f"({status}, {len(nodes)} of {n_all} tests, {sec:.1f} s)", flush=True)
        print(f"\n{'module':<18} {'mutants':>7} {'sampled':>7} {'survived':>8} {'not run':>7}")
        est = 0.0
        for mod in sorted(population):
            rs = [r for r in results if r[0].module == mod]
            surv = sum(r[2] for r in rs)
            est += surv / len(rs) * population[mod] if rs else 0.0
            print(f"{mod:<18} {population[mod]:>7} {len(rs):>7} {surv:>8} {sum(r[1] == 'not run' for r in rs):>7}")
        n, surv = len(results), sum(r[2] for r in results)
        print(f"\n{surv} of {n} sampled mutants survived ({100 * surv / max(n, 1):.0f} %), "
              f"{sum(r[1] == 'not run' for r in results)} of them executed by no test; scaled to the "
              f"{sum(population.values())} mutants of the package: about {est:.0f} survivors; "
              f"{time.perf_counter() - t0:.0f} s")
        for m, status, alive, k, sec in results:
            if alive:
                print(f"  survivor: {m.label} ({status})")
        if args.json:
            Path(args.json).write_text(json.dumps({
                "rev": args.rev, "seed": args.seed, "sample": args.sample, "population": population,
                "estimate": est, "results": [dict(module=m.module, function=m.function, line=m.line, kind=m.kind,
                                                  what=m.what, index=m.index, status=s, survived=a, tests=k,
                                                  seconds=round(sec, 2)) for m, s, a, k, sec in results]},
                indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
