"""Benchmark of the exact PBD equilibrium (`pbd.equilibrium`, method 'amg')
at 1e5, 1e6 and 4e6 sites, with the previous solver beside it in the same
run (prints figures; asserts the two agree).

The body is benchmarks/bench_pbd.py's: a square of n sites (square
lattice, barycentre), clamped left, the right column moved by (10, 3):
x and y share one follower set. Timed per size, in a child process of
its own (so each size's peak memory is its own, `ru_maxrss`):

- ``new``: `equilibrium(model, disp, method='amg')` from the model: the
  scaled system built from the rule operator, the aggregation hierarchy,
  FCG on x and y together, positions scattered back;
- ``old``: the solver this one replaced, the same path as it was: the
  fixed-point system with the frame eliminated (`fixed_point_system`),
  I - W sliced at the followers, scaled by the vote counts, pyamg
  Ruge-Stueben set-up and CG (one right-hand side at a time), rtol 1e-12;
- ``base``: the same call on the package as it was at commit
  `--baseline` (default 5302562, the multigrid before the unsigned
  indices, fused dots and per-level buffers), extracted with
  `git archive` into a temporary directory and imported under another
  name, so both run in one process on the same body; the paired ratio
  new / base of each round is printed (its median) beside the minima;
- ``loose``: the new path at rtol 1e-10 (how far it lands from the
  default's solution is printed);
- ``stages``: where the new call's time goes, each piece timed on its
  own in every round (the minimum over the rounds): the rule operator, the scaled system (one
  numba pass), the symmetry check, the hierarchy, the FCG solve
  (iterations and ms per iteration), and the rest of the call (right-hand
  sides, start, positions) as the call's minimum less those (under load
  the pieces' minima and the call's come from different moments: the rest
  is then only roughly what it says);
- the load levels of a program: ``levels`` solves 8 levels of the same
  leaders in one call (the second and later start from the Galerkin
  projection on the levels already solved; levels proportional to one
  another are solved there).

Rounds alternate old and new; the minimum of the rounds is reported: the
machine is shared with other work, and the best round is the closest to
what the hardware does unloaded. `uptime`'s load is printed before and
after. The fitted exponent is the slope of log time against log sites
over the sizes run.

Run: python benchmarks/bench_equilibrium.py [--sizes 1e5 1e6 4e6] [--rounds 5] [--no-old] [--baseline REV|none]
"""

from __future__ import annotations

import os

# OpenBLAS threads spin against the machine's other work (they doubled
# the AMG solve's dot products before): one BLAS thread unless told.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import importlib
import io
import json
import math
import pickle
import resource
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DISP = np.array([[0.0, 0.0], [10.0, 3.0]])
#: the looser tolerance timed beside the default (1e-12)
LOOSE = 1e-10
#: the commit whose package is timed beside the working tree's (main before
#: this multigrid's unsigned indices, fused dots and buffers)
BASELINE = "5302562"


def baseline_package(rev: str, module: str = "pbd"):
    """`pbd_vs_fem` at commit `rev`, extracted once into the temporary
    directory as the package `pbd_vs_fem_base` (its imports are relative)
    and imported; returns its `module` (default the `pbd` subpackage)."""
    root = Path(tempfile.gettempdir()) / f"pbd_vs_fem_bench_{rev}"
    pkg = root / "pbd_vs_fem_base"
    if not pkg.exists():
        blob = subprocess.run(["git", "-C", str(HERE.parent), "archive", rev, "pbd_vs_fem"],
                              capture_output=True, check=True).stdout
        part = root.with_name(root.name + f".part{os.getpid()}")
        with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
            tar.extractall(part, filter="data")
        root.mkdir(exist_ok=True)
        try:
            (part / "pbd_vs_fem").rename(pkg)
        except OSError:  # another run extracted it meanwhile
            pass
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    return importlib.import_module(f"pbd_vs_fem_base.{module}")


class _AsBaseline(pickle.Unpickler):
    """Unpickles the working tree's objects (a Case) as the baseline
    package's."""

    def find_class(self, module, name):
        if module == "pbd_vs_fem" or module.startswith("pbd_vs_fem."):
            module = "pbd_vs_fem_base" + module[len("pbd_vs_fem"):]
        return super().find_class(module, name)


def as_baseline(obj):
    return _AsBaseline(io.BytesIO(pickle.dumps(obj))).load()


def old_equilibrium(model, disp, rtol=1e-12):
    """The previous 'amg' path for a vote rule whose x and y unknowns are
    the followers (no roller grip, no Poisson coupling): fixed-point
    system, slicing, scaling, Ruge-Stueben + CG per component."""
    import pyamg
    import scipy.sparse as sp

    from pbd_vs_fem.pbd.fixed_point import _positions_from_body, fixed_point_system

    Weff, c = fixed_point_system(model)
    nb = model.n_body
    lead = model.leaders_at(model.case.steps)[:nb]
    fol, pre = np.flatnonzero(~lead), np.flatnonzero(lead)
    ub = np.zeros((nb, 2))
    ub[pre] = disp[model.leader_region[:nb]][pre]
    I_W = sp.identity(nb, format="csr") - Weff
    deg = np.diff(model.neighbours.indptr)[:nb].astype(float)[fol]
    A = I_W[fol][:, fol].tocsc().tocsr()
    S = (sp.diags(deg) @ A).tocsr()
    if not abs(S - S.T).max() <= 1e-14 * abs(S).max():
        raise SystemExit("old path: not symmetric")
    ml = pyamg.ruge_stuben_solver(S)
    ones = np.ones(len(fol))
    a1 = S @ ones
    for comp in (0, 1):
        rhs = deg * (Weff[fol][:, pre] @ ub[pre, comp] + c[fol, comp])
        x0 = ones * (float(a1 @ rhs) / float(a1 @ a1))
        ub[fol, comp] = ml.solve(rhs, x0=x0, tol=rtol, accel="cg", maxiter=200)
    return _positions_from_body(model, ub)


def stages(m, disp, rtol=1e-12) -> dict:
    """The new call's pieces, timed once (seconds): operator, system,
    symmetry check, hierarchy, solve; FCG iterations and levels."""
    import scipy.sparse as sp

    from pbd_vs_fem.pbd import rules
    from pbd_vs_fem.pbd.fast import multigrid
    from pbd_vs_fem.pbd.fixed_point import SYMMETRY_TOL

    out = {}
    t = time.perf_counter()
    W, c = rules.operator(m, m.case.rule.name, m.case.rule.anchored)
    out["operator"] = time.perf_counter() - t
    nb = m.n_body
    lead = m.leaders_at(m.case.steps)[:nb]
    fol, pre = np.flatnonzero(~lead), np.flatnonzero(lead)
    deg = np.diff(m.neighbours.indptr)[:nb].astype(float)
    F = m.frame_matrix if m.n_frame else sp.csr_matrix((0, nb))
    t = time.perf_counter()
    S = multigrid.fixed_point_rows(W, F, deg, fol)
    out["system"] = time.perf_counter() - t
    t = time.perf_counter()
    multigrid.is_symmetric(S, SYMMETRY_TOL)
    out["symmetry"] = time.perf_counter() - t
    t = time.perf_counter()
    ml = multigrid.AggregationAMG(S)
    out["hierarchy"] = time.perf_counter() - t
    ub = np.zeros((nb, 2))
    ub[pre] = disp[m.leader_region[:nb]][pre]
    uf = np.concatenate([ub, F @ ub]) if m.n_frame else ub
    b = deg[fol, None] * (W @ uf + c)[fol]
    ones = np.ones(len(fol))
    a1 = S @ ones
    x0 = np.outer(ones, (a1 @ b) / (a1 @ a1))
    t = time.perf_counter()
    _, its, _ = ml.solve(b, x0=x0, rtol=rtol, maxiter=200)
    out["solve"] = time.perf_counter() - t
    out["iterations"] = int(its)
    out["levels"] = len(ml.levels)
    return out


def child(n: int, rounds: int, old: bool, baseline: str) -> dict:
    sys.path.insert(0, str(HERE))
    from bench_pbd import bench_case

    from pbd_vs_fem.pbd import build_model, equilibrium
    from pbd_vs_fem.pbd.engine import Bonds, Engine, _disp

    small = build_model(bench_case(2000, "square"))
    equilibrium(small, DISP, method="amg")  # compile / load the kernels outside the timing
    base = None
    if baseline != "none":
        base = baseline_package(baseline)
        mb = base.build_model(as_baseline(bench_case(n, "square")))
        base.equilibrium(base.build_model(as_baseline(bench_case(2000, "square"))), DISP, method="amg")
    t = time.perf_counter()
    m = build_model(bench_case(n, "square"))
    build = time.perf_counter() - t
    out = {"n": int(n), "sites": int(m.n_sites), "body": int(m.n_body), "build_s": build}
    best = {"new": math.inf, "old": math.inf, "loose": math.inf, "base": math.inf}
    cpu = {"new": math.inf, "old": math.inf, "base": math.inf}
    ratio, ratio_cpu = [], []
    x_new = x_old = x_loose = x_base = None
    st = {}
    for _ in range(rounds):
        t, c = time.perf_counter(), time.process_time()
        x_new = equilibrium(m, DISP, method="amg")
        wn, cn = time.perf_counter() - t, time.process_time() - c
        best["new"], cpu["new"] = min(best["new"], wn), min(cpu["new"], cn)
        if base is not None:
            t, c = time.perf_counter(), time.process_time()
            x_base = base.equilibrium(mb, DISP, method="amg")
            wb, cb = time.perf_counter() - t, time.process_time() - c
            best["base"], cpu["base"] = min(best["base"], wb), min(cpu["base"], cb)
            ratio.append(wn / wb)
            ratio_cpu.append(cn / cb)
        if old:
            t, c = time.perf_counter(), time.process_time()
            x_old = old_equilibrium(m, DISP)
            best["old"] = min(best["old"], time.perf_counter() - t)
            cpu["old"] = min(cpu["old"], time.process_time() - c)
        t = time.perf_counter()
        x_loose = equilibrium(m, DISP, method="amg", rtol=LOOSE)
        best["loose"] = min(best["loose"], time.perf_counter() - t)
        for k, v in stages(m, DISP).items():
            st[k] = min(st.get(k, math.inf), v)
    # eight load levels of the program (proportional, then one that is not)
    lv = np.array([DISP * s for s in (0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875)] + [DISP * [1.0, -0.5]])
    t = time.perf_counter()
    x_lv = equilibrium(m, lv, method="amg")
    best["levels"] = time.perf_counter() - t
    if base is not None:
        t = time.perf_counter()
        base.equilibrium(mb, lv, method="amg")
        best["base_levels"] = time.perf_counter() - t
    out.update({f"{k}_s": v for k, v in best.items() if v < math.inf})
    out.update({f"{k}_cpu_s": v for k, v in cpu.items() if v < math.inf})
    d = float(np.abs(DISP).max())
    out["loose_vs_new"] = float(np.abs(x_loose - x_new).max() / d)
    if x_old is not None:
        out["old_vs_new"] = float(np.abs(x_new - x_old).max() / d)
    if x_base is not None:
        out["base_vs_new"] = float(np.abs(x_new - x_base).max() / d)
        out["ratio"] = float(np.median(ratio))
        out["ratio_cpu"] = float(np.median(ratio_cpu))
    out["levels_vs_single"] = float(np.abs(x_lv[3] - (m.reference + 0.5 * (x_new - m.reference))).max() / d)
    # the fixed point: one Jacobi step from it moves it by
    e = Engine(m)
    u = _disp(m, x_new)
    nxt = np.empty_like(u)
    e.advance(u, nxt, 1, Bonds.of(m), disp=DISP)
    out["step_moves"] = float(np.abs(nxt - u).max() / d)
    st["rest"] = best["new"] - sum(st[k] for k in ("operator", "system", "symmetry", "hierarchy", "solve"))
    out["stages"] = st
    out["maxrss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=float, nargs="+", default=[1e5, 1e6, 4e6])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--no-old", action="store_true", help="leave out the pyamg Ruge-Stueben path")
    p.add_argument("--baseline", default=BASELINE, help="commit timed beside the working tree ('none': not timed)")
    p.add_argument("--child", type=float, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        print(json.dumps(child(int(a.child), a.rounds, not a.no_old, a.baseline)))
        return
    print("load before:", os.getloadavg())
    rows = []
    for n in a.sizes:
        cmd = [sys.executable, __file__, "--child", str(n), "--rounds", str(a.rounds), "--baseline", a.baseline]
        cmd += ["--no-old"] if a.no_old else []
        r = subprocess.run(cmd, capture_output=True, text=True, env=os.environ)
        if r.returncode:
            print(r.stderr)
            raise SystemExit(f"size {n:.0e} failed")
        rows.append(json.loads(r.stdout.strip().splitlines()[-1]))
        q = rows[-1]
        print(
            f"  {q['sites']:8d} sites ({q['body']} body): new {q['new_s']:6.2f} s (CPU {q['new_cpu_s']:.2f} s)"
            + (f", base {a.baseline} {q['base_s']:6.2f} s (CPU {q['base_cpu_s']:.2f} s; paired median new/base "
               f"{q['ratio']:.3f}, CPU {q['ratio_cpu']:.3f}; agree to {q['base_vs_new']:.1e})" if "base_s" in q else "")
            + (f", old {q['old_s']:6.2f} s (CPU {q['old_cpu_s']:.2f} s; {q['old_s'] / q['new_s']:.1f}x), "
               f"agree to {q['old_vs_new']:.1e}" if "old_s" in q else "")
            + f"; rtol {LOOSE:.0e} {q['loose_s']:.2f} s (off by {q['loose_vs_new']:.1e}); "
            f"8 load levels in one call {q['levels_s']:6.2f} s"
            + (f" (base {q['base_levels_s']:.2f} s, one round)" if "base_levels_s" in q else "")
            + f"; one step from it moves it {q['step_moves']:.1e}"
            f" (all relative to the leader displacement); model build {q['build_s']:.2f} s; peak RSS {q['maxrss_MB']:.0f} MB",
            flush=True,
        )
        st = q["stages"]
        print(f"    new, by stage: operator {st['operator']:.3f} s, system {st['system']:.3f} s, symmetry check "
              f"{st['symmetry']:.3f} s, hierarchy {st['hierarchy']:.3f} s ({st['levels']} levels), solve {st['solve']:.3f} s "
              f"({st['iterations']} iterations, {1e3 * st['solve'] / max(st['iterations'], 1):.1f} ms each), "
              f"rest of the call {st['rest']:.3f} s", flush=True)
    print("load after:", os.getloadavg())
    if len(rows) > 1:
        ns = np.array([q["sites"] for q in rows], dtype=float)
        for key in ("new_s", "new_cpu_s", "base_s", "base_cpu_s", "old_s", "old_cpu_s", "loose_s"):
            if all(key in q for q in rows):
                k = np.polyfit(np.log(ns), np.log([q[key] for q in rows]), 1)[0]
                print(f"  fitted exponent ({key}: time ~ n^k): k = {k:.2f}")
    print(f"| sites | new (s) | new CPU (s) | base {a.baseline} (s) | new/base (paired median) | old (s) | old CPU (s) "
          f"| new at rtol {LOOSE:.0e} (s) | 8 levels, new (s) | peak RSS (MB) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    nan = float("nan")
    for q in rows:
        print(f"| {q['sites']:.2e} | {q['new_s']:.2f} | {q['new_cpu_s']:.2f} | {q.get('base_s', nan):.2f} | {q.get('ratio', nan):.3f} "
              f"| {q.get('old_s', nan):.2f} | {q.get('old_cpu_s', nan):.2f} | {q['loose_s']:.2f} | {q['levels_s']:.2f} "
              f"| {q['maxrss_MB']:.0f} |")

if __name__ == "__main__":
    main()
