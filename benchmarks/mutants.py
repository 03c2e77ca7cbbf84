"""Mutation testing of `pbd_vs_fem/comparisons`: how many one-token changes
to the code the tests fail to notice.

Each mutant changes one thing in one function of the package: an
arithmetic operator (+ -, * /, ** *), a comparison (< <=, > >=, == !=,
< >), a sign (-x -> x), a number (n -> n + 1; x -> 2 x, 0.0 -> 1.0), a
boolean operator (and or), or a min/max-like call (min max, argmin argmax,
any all). The mutated module is written into a scratch copy of the tree (a
git revision's, so that the tests of another revision can be scored on the
same footing), and the tests that exercise that module run with ``-x``; a
mutant whose tests all pass *survives*. A test run longer than
``--timeout`` counts as killed (a mutant that hangs a loop is noticed).

Mutants are enumerated in a fixed order and sampled with a fixed seed, so
two revisions with the same functions draw comparable samples::

    python benchmarks/mutants.py --sample 40 --seed 0            # the work tree
    python benchmarks/mutants.py --sample 40 --seed 0 --rev main # another revision

It prints one line per mutant (killed / SURVIVED, where, what) and a
summary; ``--list`` only enumerates; ``--check`` first runs each sampled
module's tests unmutated (they must pass, or every mutant would look
killed: run the suite before scoring a tree). A mutant of a module with no
test file in the tree survives. The run time is about the sample size
times one pytest start plus the module's tests (seconds each on an idle
machine, ten times that on a loaded one); bound it with ``--sample`` and
``--timeout``.
"""

from __future__ import annotations

import argparse
import ast
import copy
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "pbd_vs_fem/comparisons"
#: Figures and the report layout are checked by the CLI tests only; their
#: mutants say little about the numbers. Left out by default.
SKIP = ("__init__.py", "plots.py", "report.py")
#: The tests that exercise each module (test files under tests/comparisons
#: unless a path is given; missing files are ignored).
TESTS = {
    "baselines.py": ["test_regression.py"],
    "calibration.py": ["test_calibration_numbers.py", "test_compare.py", "test_patterns.py"],
    "compare.py": ["test_compare.py", "test_energy_scale.py"],
    "cost.py": ["test_cost.py"],
    "energy.py": ["test_estimators.py", "test_energy_scale.py", "test_calibration_numbers.py"],
    "engines.py": ["test_compare.py", "test_cost.py"],
    "fields.py": ["test_estimators.py", "test_relaxation.py"],
    "fit.py": ["test_estimators.py", "test_compare.py"],
    "history.py": ["test_estimators.py", "test_compare.py"],
    "metrics.py": ["test_estimators.py", "test_compare.py"],
    "numbers.py": ["tests/test_readme_numbers.py"],
    "patterns.py": ["test_patterns.py"],
    "relaxation.py": ["test_relaxation.py"],
    "solve.py": ["test_solve.py", "test_cost.py", "test_relaxation.py"],
    "continuum.py": ["test_continuum.py"],
    "stencil.py": ["test_stencil.py"],
}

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


def _tests_for(module: str, tree: Path) -> list[str]:
    out = []
    for t in TESTS.get(module, ["."]):
        p = tree / (t if t.startswith("tests/") else f"tests/comparisons/{t}")
        if p.exists():
            out.append(str(p.relative_to(tree)))
    return out


def run_tests(tree: Path, tests: list[str], timeout: float) -> tuple[str, float]:
    if not tests:  # no test file of this module exists in the tree
        return "no tests", 0.0
    env = dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-p", "no:randomly", *tests]
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.perf_counter() - t0
    status = {0: "passed", 1: "failed", 5: "no tests"}.get(r.returncode, f"error {r.returncode}")
    return status, time.perf_counter() - t0


def _exit_on_term(signum, frame):  # pragma: no cover - a stopped run cleans its scratch tree
    raise SystemExit(128 + signum)


def main(argv=None) -> int:
    signal.signal(signal.SIGTERM, _exit_on_term)
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rev", default=None, help="git revision to score (default: the work tree)")
    p.add_argument("--sample", type=int, default=40, help="mutants to run (0: all)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--modules", nargs="*", default=None, help="module file names (default: all but SKIP)")
    p.add_argument("--functions", nargs="*", default=None,
                   help="only mutants inside these functions (qualified names, e.g. FEMCost.seconds_to)")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds per test run; longer counts as killed")
    p.add_argument("--list", action="store_true", help="only enumerate the mutants")
    p.add_argument("--check", action="store_true", help="first run each module's tests unmutated (they must pass)")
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
        population = len(mutants)
        if args.sample and args.sample < population:
            mutants = sorted(random.Random(args.seed).sample(mutants, args.sample),
                             key=lambda m: (m.module, m.index, m.kind))
        print(f"{population} mutants in {len(sources)} modules of {PACKAGE} "
              f"({args.rev or 'work tree'}); running {len(mutants)} (seed {args.seed})", flush=True)
        if args.list:
            for m in mutants:
                print("  " + m.label)
            return 0
        # the unmutated tree must pass, or every mutant would look killed
        for n in sorted({m.module for m in mutants}) if args.check else ():
            status, sec = run_tests(tree, _tests_for(n, tree), args.timeout)
            if status != "passed":
                print(f"the unmutated tests of {n} do not pass ({status}); fix them first", file=sys.stderr)
                return 2
        survivors, t0 = [], time.perf_counter()
        for i, m in enumerate(mutants, 1):
            path = pkg / m.module
            try:
                path.write_text(apply(sources[m.module], m), encoding="utf-8")
                status, sec = run_tests(tree, _tests_for(m.module, tree), args.timeout)
            finally:
                path.write_text(sources[m.module], encoding="utf-8")
            alive = status in ("passed", "no tests")
            if alive:
                survivors.append(m)
            print(f"[{i}/{len(mutants)}] {'SURVIVED' if alive else 'killed  '} {m.label} ({status}, {sec:.0f} s)",
                  flush=True)
        n = len(mutants)
        print(f"\n{len(survivors)} of {n} sampled mutants survived ({100 * len(survivors) / max(n, 1):.0f} %), "
              f"{n - len(survivors)} killed; {population} mutants in all; {time.perf_counter() - t0:.0f} s")
        for m in survivors:
            print("  survivor: " + m.label)
    return 0


if __name__ == "__main__":
    sys.exit(main())
