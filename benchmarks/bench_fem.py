"""FEM timings and memory (printed, no asserts):

    python benchmarks/bench_fem.py [--quick] [--sizes N ...] [--rounds R] [--gmsh-large] [--amg-large] [--more]
                                  [--meshing-only] [--twins]

One run prints, for the catalogue's ASTM D638 Type I dog-bone (W0 = 30,
grips embedded as mesh lines) at about 1e5 and 1e6 P1 DOFs:

1. meshing: the default mesher ("triangle": points placed by
   fem.placement, Triangle's constrained Delaunay triangulation), Triangle's
   quality refinement alone ("triangle-refine", the default before) and gmsh
   (when installed; at 1e6 only with --gmsh-large, it takes about a minute),
   the rounds alternated: vertices, seconds, the minimum angle, the 1st
   percentile of the triangles' smallest angles and the worst radius ratio
   2 r_in / R_circ; then the same quality measures for every distinct mesh
   of the catalogue (the boxes as written and as compare_case clamps them,
   on the shape and on the union of lattice cells), the three side by side;
2. linear P1 plane-stress elasticity (nu = 0.3, left grip held, right grip
   pulled): the project's path at scale (the condensed system assembled
   directly by the numba kernel, MKL PARDISO's Cholesky, with MKL_NUM_THREADS
   1 and 2), AMG-CG (at 1e6 only with --amg-large) and SuperLU where it fits,
   each as mesh, assembly, setup (factorisation or hierarchy), solve, and
   mesh + assembly + solve cold, with the peak memory per DOF of that cold run
   (a child process: peak RSS less the RSS after imports, over the DOFs);
3. NGSolve beside it in the same run, when its environment exists
   (benchmarks/peers/README.md): assembly + sparse Cholesky on the
   project's mesh, and netgen mesh + assembly + solve, with its B/DOF;
4. the FEM rows at the largest size, the project's fastest beside NGSolve.

Every time is the minimum over R rounds (default 3; at most 2 at 1e6 for
the children), the contenders' rounds interleaved: the machine may be
loaded by other work, and the minimum is the least disturbed round. --more
adds the P2, neo-Hookean and interpolation timings. --twins prints only
the fast paths against their plain twins (`twins`), at 1e6 by default.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NGSOLVE_PYTHON = "/tmp/ngsolve-venv/bin/python"
D = 2.0  # the right grip's displacement


def astm():
    from pbd_vs_fem.geometry import ASTMD638

    s = ASTMD638("I", scale=30 / 19)
    return s, s.grips()


def h_for(dofs: int, order: int = 1) -> float:
    """Mesh size for about `dofs` vector DOFs (about 1.155 area / h^2 vertices)."""
    s, _ = astm()
    return math.sqrt(2 * 1.155 * s.area * (4 if order == 2 else 1) / dofs)


def rss_mb() -> float:
    import resource

    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def peak_mb() -> float:
    """This process's peak RSS (VmHWM: unlike ru_maxrss it is not inherited
    from the parent's size at fork)."""
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM")) / 1024


# ------------------------------------------------------------- children

def child_solve(h: float, method: str, mesh_out: str | None) -> dict:
    """Mesh + assembly + solve, cold, in this (fresh) process."""
    from pbd_vs_fem.fem.assembly import make_space
    from pbd_vs_fem.fem.linear import stiffness
    from pbd_vs_fem.fem.material import lame_parameters
    from pbd_vs_fem.fem.mesh import mesh_shape
    from pbd_vs_fem.fem.problem import leader_dofs
    from pbd_vs_fem.fem.solvers import Factorised, rigid_body_modes

    import pyamg  # noqa: F401  (imported before the baseline RSS, as NGSolve's modules are)
    import scipy.sparse.linalg  # noqa: F401

    if method == "pardiso":
        from pbd_vs_fem.fem.fast import p1_assembly  # noqa: F401  (numba and the kernels load before the baseline RSS)
        import scipy.sparse as sp

        from pbd_vs_fem.fem.solvers import Pardiso
        from pbd_vs_fem.fem.linear import condensed_p1
        Pardiso(sp.identity(2, format="csr")).solve(np.ones(2))  # MKL's libraries mapped, as NGSolve's are
        tiny = type("Mesh", (), {"p": np.array([[0.0, 1, 0, 1], [0, 0, 1, 1]]), "t": np.array([[0, 1], [1, 3], [2, 2]])})
        condensed_p1(tiny, 1.0, 1.0, np.array([0, 1]), np.zeros(2))  # numba's cached kernels loaded, as an import
    base = rss_mb()
    s, (gl, gr) = astm()
    out = {}
    t0 = time.perf_counter()
    sm = mesh_shape(s, h, {"l": gl, "r": gr})
    out["mesh_s"] = time.perf_counter() - t0
    out["vertices"], out["min_angle"] = int(sm.mesh.nvertices), float(sm.min_angle)
    if method == "pardiso":
        return _child_fused(s, gl, gr, sm, out, base, mesh_out)
    t0 = time.perf_counter()
    space = make_space(sm.mesh, 1)
    lam, mu = lame_parameters(1.0, 0.3, "stress")
    K = stiffness(space, lam, mu)  # one material: one matrix (not the two parts a nu fit keeps)
    fixed, region = leader_dofs(space, [("l", gl), ("r", gr)])
    free = np.setdiff1d(np.arange(space.n_dofs), fixed)
    uD = np.where((region == 1) & (fixed % 2 == 0), D, 0.0)
    Kff = K[free][:, free]
    b = -(K[free][:, fixed] @ uD)
    B = rigid_body_modes(space.doflocs)[free]
    del K
    out["assembly_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    solver = Factorised(Kff, method, B)
    out["setup_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    x = solver.solve(b)
    out["solve_s"] = time.perf_counter() - t0
    out["iterations"] = int(solver.iterations[-1]) if solver.iterations else 0
    u = np.zeros(space.n_dofs)
    u[fixed], u[free] = uD, x
    loc = space.doflocs[0::2]
    probe = np.array([0.5 * s.dim("L0"), 0.5 * s.dim("W0") + 0.25 * s.dim("W")])
    k = int(np.argmin(np.hypot(*(loc - probe).T)))
    out["probe_u"], out["probe_xy"] = u[2 * k: 2 * k + 2].tolist(), loc[k].tolist()
    out["ndof"] = int(space.n_dofs)
    out["peak_mb"], out["base_mb"] = peak_mb(), base
    if mesh_out:
        np.savez(mesh_out, p=sm.mesh.p, t=sm.mesh.t,
                 spec=json.dumps({"grip_left": gl.xmax, "grip_right": gr.xmin, "d": D, "probe": probe.tolist()}))
    return out


def _probe(s):
    return np.array([0.5 * s.dim("L0"), 0.5 * s.dim("W0") + 0.25 * s.dim("W")])


def _child_fused(s, gl, gr, sm, out, base, mesh_out) -> dict:
    """The project's path at scale: the condensed P1 system assembled
    directly (numba) and factorised by PARDISO."""
    from pbd_vs_fem.fem.linear import condensed_p1
    from pbd_vs_fem.fem.material import lame_parameters
    from pbd_vs_fem.fem.problem import leader_dofs_at
    from pbd_vs_fem.fem.solvers import Pardiso

    mesh = sm.mesh
    t0 = time.perf_counter()
    lam, mu = lame_parameters(1.0, 0.3, "stress")
    loc = np.repeat(mesh.p.T, 2, axis=0)
    fixed, region = leader_dofs_at(loc, [("l", gl), ("r", gr)])
    del loc
    uD = np.where((region == 1) & (fixed % 2 == 0), D, 0.0)
    c = condensed_p1(mesh, lam, mu, fixed, uD)
    out["assembly_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    chol = Pardiso(c.upper)
    out["setup_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    x = chol.solve(c.rhs)
    out["solve_s"] = time.perf_counter() - t0
    out["iterations"] = 0
    n = 2 * mesh.nvertices
    u = np.zeros(n)
    u[fixed], u[c.free] = uD, x
    loc = mesh.p.T
    probe = _probe(s)
    k = int(np.argmin(np.hypot(*(loc - probe).T)))
    out["probe_u"], out["probe_xy"] = u[2 * k: 2 * k + 2].tolist(), loc[k].tolist()
    out["ndof"] = int(n)
    out["mkl_threads"] = os.environ.get("MKL_NUM_THREADS") or f"{chol.threads} by load"
    out["peak_mb"], out["base_mb"] = peak_mb(), base
    if mesh_out:
        np.savez(mesh_out, p=mesh.p, t=mesh.t,
                 spec=json.dumps({"grip_left": gl.xmax, "grip_right": gr.xmin, "d": D, "probe": probe.tolist()}))
    return out


def run_child(args: list[str], python: str = sys.executable, cwd=None, env_extra=None, env_drop=()) -> dict:
    env = dict(os.environ, PBD_VS_FEM_CACHE="off", PYTHONPATH=str(ROOT), **(env_extra or {}))
    for k in env_drop:
        env.pop(k, None)
    r = subprocess.run([python, *args], capture_output=True, text=True, env=env, cwd=cwd)
    if r.returncode != 0:
        raise RuntimeError(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit {r.returncode}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def best_of(rounds: int, f):
    """Run f() `rounds` times; each key of the result dicts at its minimum
    where it is a time (``*_s``), else the first round's value."""
    res = [f() for _ in range(max(1, rounds))]
    out = dict(res[0])
    for k in out:
        if k.endswith("_s"):
            out[k] = min(r[k] for r in res)
    return out


def bdof(r: dict) -> float:
    return (r["peak_mb"] - r["base_mb"]) * 2**20 / r["ndof"]


# ------------------------------------------------------------- sections

def base_mesh_module(rev: str):
    """`pbd_vs_fem` as committed at `rev` (`bench_equilibrium.baseline_package`):
    its `fem.mesh` and `geometry` modules."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_equilibrium import baseline_package

    return baseline_package(rev, "fem.mesh"), baseline_package(rev, "geometry")


def meshing(sizes, rounds: int, gmsh_large: bool, baseline: str | None = None) -> None:
    """The dog-bone meshed by the default mesher ("triangle": points placed,
    Triangle's constrained Delaunay triangulation), by Triangle's quality
    refinement alone ("triangle-refine", the default before), by gmsh and,
    with `baseline`, by the default mesher as committed there
    ("triangle@REV"); the rounds alternate the meshers (paired ratios)."""
    from pbd_vs_fem.fem import mesh as M

    s, (gl, gr) = astm()
    builders = {}
    if baseline:
        BM, BG = base_mesh_module(baseline)
        bs = BG.ASTMD638("I", scale=30 / 19)
        bgl, bgr = bs.grips()
        builders[f"triangle@{baseline}"] = (BM, lambda h: BM._build(bs, h, (("l", bgl), ("r", bgr)), "triangle"))
    rows = {}
    print("== meshing the ASTM D638 Type I dog-bone, grips embedded (mesh_shape's whole work; minimum of rounds, "
          "the meshers alternated) ==")
    print(f"  {'mesher':17s} {'method':8s} {'target DOFs':>11s} {'h':>7s} {'vertices':>9s} {'P1 DOFs':>9s} "
          f"{'seconds':>8s} {'min angle':>9s} {'angle 1%':>8s} {'2r/R min':>8s}  rounds")
    try:
        import gmsh  # noqa: F401
        meshers = ("triangle", "triangle-refine", "gmsh")
    except ImportError:
        meshers = ("triangle", "triangle-refine")
        print("  (gmsh not installed: pip install .[gmsh] to set it beside Triangle)")
    meshers = meshers + tuple(builders)
    if builders:  # the baseline's numba kernels compile (or load) before the timed rounds
        for BM, build in builders.values():
            build(h_for(1000))
    for dofs in sizes:
        h = h_for(dofs)
        run = [m for m in meshers if not (m == "gmsh" and dofs > 200_000 and not gmsh_large)]
        times = {m: [] for m in run}
        out = {}
        for r in range(rounds):
            for mesher in run:
                if mesher == "gmsh" and dofs > 200_000 and r > 0:
                    continue  # about a minute a round
                M._mesh_cached.cache_clear()
                t0 = time.perf_counter()
                if mesher in builders:
                    out[mesher] = builders[mesher][1](h)
                else:
                    out[mesher] = M._build(s, h, (("l", gl), ("r", gr)), mesher)
                times[mesher].append(time.perf_counter() - t0)
        for mesher in run:
            sm = out[mesher]
            m = sm.mesh
            q = M.angle_quality(m.p, m.t)
            rows[(mesher, dofs)] = (min(times[mesher]), 2 * m.nvertices, sm.min_angle, q)
            print(f"  {mesher:17s} {sm.method:8s} {dofs:11.0e} {h:7.4f} {m.nvertices:9d} {2 * m.nvertices:9d} "
                  f"{min(times[mesher]):8.2f} {sm.min_angle:9.2f} {q['angle_p1']:8.2f} {q['radius_ratio']:8.3f}  "
                  f"{len(times[mesher])}", flush=True)
        if "gmsh" not in run:
            print(f"  {'gmsh':17s} {'':8s} {dofs:11.0e} {h:7.4f}  skipped (about a minute; --gmsh-large runs it)")
        for other in ("triangle-refine", *builders):
            ratio = np.median(np.array(times["triangle"]) / np.array(times[other]))
            print(f"  triangle / {other} time, median of the {rounds} paired rounds: {ratio:.2f}", flush=True)
    return rows


def _fmt_project(name, r):
    sv = r["setup_s"] + r["solve_s"]
    note = f"{r['iterations']} CG its; " if r.get("iterations") else ""
    if "by load" in str(r.get("mkl_threads", "")):
        note += f"{r['mkl_threads']} (first round); "
    return (f"  {name:34s} {r['ndof']:9d} {r['mesh_s']:7.2f} {r['assembly_s']:7.2f} {r['setup_s']:8.2f} "
            f"{r['solve_s']:8.2f} {r['assembly_s'] + sv:9.2f} {r['mesh_s'] + r['assembly_s'] + sv:7.2f} "
            f"{bdof(r):7.0f}  {note}u at {np.round(r['probe_xy'], 2).tolist()}: "
            f"{np.round(r['probe_u'], 6).tolist()}; min angle {r['min_angle']:.1f}")


def catalogue_quality() -> None:
    """Every distinct mesh of the catalogue (shape, leader regions and h:
    the boxes as written, and the meshes compare_case builds: the clamped
    boxes and the union of lattice cells), meshed by the default mesher, by
    Triangle's refinement alone and by gmsh: minimum angle, 1st percentile
    of the triangles' smallest angles, worst radius ratio 2 r_in / R_circ,
    and whether the default is at least the other on all three."""
    from pbd_vs_fem.fem import mesh as M

    try:
        import gmsh  # noqa: F401
        meshers = ("triangle", "triangle-refine", "gmsh")
    except ImportError:
        meshers = ("triangle", "triangle-refine")
    print("== mesh quality on the catalogue's meshes (min angle / 1st percentile of the smallest angles / "
          "worst 2r/R; vertices; seconds) ==")
    from mesh_quality_study import distinct_meshes  # benchmarks/, beside this script

    def at_least(a, b):
        return all(a[k] >= b[k] - 1e-9 for k in ("min_angle", "angle_p1", "radius_ratio"))

    tally = {m: 0 for m in meshers[1:]}
    n = 0
    table = []
    for name, shape, boxes, h in distinct_meshes(("box", "compare")):
        cells, q = [], {}
        for mesher in meshers:
            M._mesh_cached.cache_clear()
            t0 = time.perf_counter()
            sm = M._build(shape, h, boxes, mesher)
            dt = time.perf_counter() - t0
            m = sm.mesh
            q[mesher] = M.angle_quality(m.p, m.t)
            label = f"{mesher} ({sm.method})" if mesher == "triangle" else mesher
            if mesher == "triangle":
                method = sm.method
            cells.append(f"{label} {q[mesher]['min_angle']:6.2f} / {q[mesher]['angle_p1']:6.2f} / "
                         f"{q[mesher]['radius_ratio']:.4f}; {m.nvertices:5d} v {dt:5.2f} s")
        n += 1
        verdict = []
        for other in meshers[1:]:
            ok = at_least(q["triangle"], q[other])
            tally[other] += ok
            verdict.append(f">= {other}: {'yes' if ok else 'no'}")
        print(f"  {name:40s} h {h:<4g} " + "  |  ".join(cells) + "  |  " + ", ".join(verdict), flush=True)
        table.append((name, h, method, q))
    print("  the default at least the other on all three measures: "
          + ", ".join(f"{other} {k} of {n}" for other, k in tally.items()))
    if "gmsh" in meshers:
        print("\n| mesh | h | method | min angle (ours / gmsh) | 1 % quantile (ours / gmsh) | worst 2r/R (ours / gmsh) | all >= |")
        print("|---|---|---|---|---|---|---|")
        for name, h, method, q in table:
            a, g = q["triangle"], q["gmsh"]
            print(f"| {name} | {h:g} | {method} | {a['min_angle']:.2f} / {g['min_angle']:.2f} | "
                  f"{a['angle_p1']:.2f} / {g['angle_p1']:.2f} | {a['radius_ratio']:.4f} / {g['radius_ratio']:.4f} | "
                  f"{'yes' if at_least(a, g) else 'no'} |")


def linear(sizes, rounds: int, ngsolve_python: str, amg_large: bool = False) -> dict:
    """Every contender's cold run, the rounds interleaved (project, NGSolve,
    project, ...) so that a change of the machine's load falls on all."""
    print("== linear P1 plane stress, ASTM dog-bone, left grip held, right grip pulled: cold runs in child "
          "processes (minimum of rounds, interleaved) ==")
    have_ng = Path(ngsolve_python).exists()
    print(f"  {'who':34s} {'DOFs':>9s} {'mesh s':>7s} {'asm s':>7s} {'setup s':>8s} {'solve s':>8s} "
          f"{'asm+solve':>9s} {'total':>7s} {'B/DOF':>7s}  notes")
    from pbd_vs_fem.fem.solvers import pardiso_available

    rows = {}
    peer = str(ROOT / "benchmarks" / "peers" / "ngsolve_peer.py")
    for dofs in sizes:
        h = h_for(dofs)
        n = rounds if dofs <= 200_000 else max(1, min(rounds, 2))
        with tempfile.TemporaryDirectory() as tmp:
            mesh_file = os.path.join(tmp, "mesh.npz")
            spec_file = os.path.join(tmp, "spec.json")
            refine = 2 if dofs > 200_000 else 0  # netgen's own mesher at 1e6 takes minutes here: 4 h, refined twice
            who = []  # (name, kind, thunk)
            if pardiso_available():
                # the project's own choice (fast.pardiso.pardiso_threads: every core), then 2 and 1 imposed
                who.append(("project PARDISO, every core", "project",
                            lambda: run_child([__file__, "--child", str(h), "pardiso", mesh_file],
                                              env_drop=("MKL_NUM_THREADS",))))
                for th in ("2", "1"):
                    who.append((f"project PARDISO, {th} thread{'s' if th != '1' else ''}", "project",
                                lambda th=th: run_child([__file__, "--child", str(h), "pardiso", mesh_file],
                                                        env_extra={"MKL_NUM_THREADS": th})))
            else:
                print("  project PARDISO: skipped, pypardiso (MKL) not installed")
            if dofs <= 200_000 or amg_large:
                who.append(("project pyamg SA + CG", "project",
                            lambda: run_child([__file__, "--child", str(h), "amg", mesh_file])))
            else:
                print(f"  {'project pyamg SA + CG':34s} {dofs:9.0e}  skipped (about 25 s; --amg-large runs it)")
            if dofs <= 300_000:
                who.append(("project SuperLU", "project", lambda: run_child([__file__, "--child", str(h), "direct",
                                                                            mesh_file])))
            if have_ng:
                who.append(("NGSolve, same mesh, Cholesky", "same",
                            lambda: run_child([peer, "same", mesh_file], python=ngsolve_python, cwd=tmp)))
                who.append(("NGSolve, netgen mesh, Cholesky", "netgen",
                            lambda: run_child([peer, "netgen", spec_file], python=ngsolve_python, cwd=tmp)))
            else:
                print(f"  NGSolve: skipped, no {ngsolve_python} (benchmarks/peers/README.md creates it)")
            res = {name: [] for name, _, _ in who}
            for rnd in range(n):
                for name, kind, thunk in who:
                    if kind == "netgen" and not Path(spec_file).exists():
                        spec = {"segments": _segments_spec(), "h": h, "refine": refine}
                        spec.update(json.loads(str(np.load(mesh_file)["spec"])))
                        Path(spec_file).write_text(json.dumps(spec))
                    try:
                        res[name].append(thunk())
                    except RuntimeError as e:
                        print(f"  {name} failed: {e}")
            for name, kind, _ in who:
                if not res[name]:
                    continue
                r = dict(res[name][0])
                for k in r:
                    if k.endswith("_s"):
                        r[k] = min(x[k] for x in res[name])
                if kind == "project":
                    sv = r["setup_s"] + r["solve_s"]
                    rows[(name, dofs)] = (r["ndof"], r["assembly_s"] + sv, r["mesh_s"] + r["assembly_s"] + sv, bdof(r))
                    print(_fmt_project(name, r) + f"; {len(res[name])} rounds", flush=True)
                else:
                    sv = r["dirichlet_s"] + r["solve_s"]
                    mesh_s = r.get("mesh_s", float("nan"))
                    rows[(name, dofs)] = (r["ndof"], r["assembly_s"] + sv, mesh_s + r["assembly_s"] + sv, bdof(r))
                    extra = (f"import {r['import_s']:.2f} s" if kind == "same"
                             else f"netgen maxh = h 2^{refine}, refined {refine}x")
                    ms = "-" if kind == "same" else f"{mesh_s:.2f}"
                    tot = "-" if kind == "same" else f"{mesh_s + r['assembly_s'] + sv:.2f}"
                    print(f"  {name:34s} {r['ndof']:9d} {ms:>7s} {r['assembly_s']:7.2f} {r['dirichlet_s']:8.2f} "
                          f"{r['solve_s']:8.2f} {r['assembly_s'] + sv:9.2f} {tot:>7s} {bdof(r):7.0f}  {extra}; "
                          f"u at {np.round(r['probe_xy'], 2).tolist()}: {np.round(r['probe_u'], 6).tolist()}; "
                          f"{len(res[name])} rounds", flush=True)
    print("  (PARDISO rows: the condensed system assembled directly (numba) and MKL PARDISO's Cholesky; "
          "setup: AMG hierarchy or factorisation (PARDISO: analysis + factorisation), and for NGSolve the "
          "Dirichlet DOF marking; B/DOF: peak RSS less the RSS after imports, over the DOFs)")
    return rows


def summary(mesh_rows: dict, lin_rows: dict, dofs: int) -> None:
    """The issue's FEM rows at `dofs`, project beside the best peer of this run."""
    def f(x):
        return "-" if x is None or not math.isfinite(x) else f"{x:.2f} s"

    print(f"== the FEM rows at {dofs:.0e} P1 DOFs (this run) ==")
    m = {k[0]: v for k, v in mesh_rows.items() if k[1] == dofs}
    if "triangle" in m:
        def qual(r):
            return f"min angle {r[2]:.1f}, 1% {r[3]['angle_p1']:.1f}, 2r/R {r[3]['radius_ratio']:.3f}"
        peer = f"gmsh {f(m['gmsh'][0])}, {qual(m['gmsh'])}" if "gmsh" in m else "gmsh not run"
        print(f"  mesh (Triangle)          {f(m['triangle'][0]):>9s}, {qual(m['triangle'])}   | {peer}")
        if "triangle-refine" in m:
            print(f"  mesh (Triangle, refined) {f(m['triangle-refine'][0]):>9s}, {qual(m['triangle-refine'])}")
    L = {k[0]: v for k, v in lin_rows.items() if k[1] == dofs}
    mine = {k: v for k, v in L.items() if k.startswith("project")}
    same, netgen = L.get("NGSolve, same mesh, Cholesky"), L.get("NGSolve, netgen mesh, Cholesky")
    if mine:
        name = min(mine, key=lambda k: mine[k][1])  # the faster of the project's solvers here
        proj = mine[name]
        print(f"  assembly + solve         {f(proj[1]):>9s}   | NGSolve same mesh {f(same[1]) if same else 'not run'}"
              f"   ({name[len('project '):]})")
        print(f"  mesh + assembly + solve  {f(proj[2]):>9s}   | NGSolve netgen {f(netgen[2]) if netgen else 'not run'}")
        peers = " / ".join(f"{v[3]:.0f}" for v in (same, netgen) if v)
        print(f"  peak B/DOF               {proj[3]:9.0f}   | NGSolve {peers or 'not run'} (same mesh / netgen)")


def _segments_spec() -> list[dict]:
    """The dog-bone's boundary for netgen: lines, and arcs as rational splines
    through the intersection of the end tangents."""
    s, _ = astm()
    out = []
    for seg in s.boundary():
        if seg.kind == "line":
            out.append({"kind": "line", "start": list(seg.start)})
        else:
            c = np.asarray(seg.centre)
            a, b = np.asarray(seg.start), np.asarray(seg.end)
            m = 0.5 * (a + b)
            r = np.linalg.norm(a - c)
            half = np.linalg.norm(b - a) / 2
            d = r * r / math.sqrt(r * r - half * half)  # centre to the tangents' intersection
            ctrl = c + (m - c) / np.linalg.norm(m - c) * d
            out.append({"kind": "arc", "start": list(seg.start), "control": ctrl.tolist()})
    return out


def more() -> None:
    from pbd_vs_fem.case import Case, FEMSettings, LeaderRegion, Program
    from pbd_vs_fem.fem import solve_case

    s, (gl, gr) = astm()
    case = Case(name="astm", description="ASTM D638 Type I", shape=s, steps=150,
                leaders=(LeaderRegion("left grip", gl, Program()),
                         LeaderRegion("right grip", gr, Program(velocity=(2.5, 0.0), ramp_steps=150))),
                fem=FEMSettings(model="neo-hookean"))
    print("== neo-Hookean ASTM D638 Type I (W0 = 30), right grip pulled 375 units ==")
    for order, h in ((1, 1.0), (2, 2.0), (2, 1.0)):
        t0 = time.perf_counter()
        sol = solve_case(case.with_fem(model="neo-hookean", order=order, h=h))
        wall = time.perf_counter() - t0
        its = sum(len(r) for r in sol.newton_history)
        print(f"  P{order} h={h:g}: {sol.n_dofs} DOFs, {len(sol.newton_history)} load steps, {its} Newton iterations, "
              f"assembly+solve {sol.seconds:.2f} s (with meshing {wall:.2f} s)", flush=True)
    sol = solve_case(case.with_fem(model="linear", order=2, h=1.0))
    rng = np.random.default_rng(0)
    x0, y0, x1, y1 = s.bounds
    p = np.column_stack([rng.uniform(x0, x1, 300_000), rng.uniform(y0, y1, 300_000)])
    p = p[s.contains(p)][:100_000]
    t0 = time.perf_counter()
    sol.displacement_at(p)
    t1 = time.perf_counter()
    sol.displacement_at(p)
    print(f"== interpolation: {len(p)} points on P2 ({sol.mesh.nelements} triangles): first {t1 - t0:.3f} s, "
          f"again {time.perf_counter() - t1:.4f} s")


def twins(sizes, rounds: int) -> None:
    """Each fast path against its plain twin, paired and alternated in one
    process (the least of `rounds`): the fused P1 assembly (numba) against
    `linear.stiffness` sliced, each followed by the same solve; PARDISO
    against the plain solver `auto` takes without it (SuperLU up to
    DIRECT_LIMIT free DOFs, AMG-CG above); the star searches of a cold
    astm_square mesh, compiled against plain Python (children, the numba
    one hidden in the other)."""
    import scipy.sparse as sp  # noqa: F401

    from pbd_vs_fem.fem import linear as lin
    from pbd_vs_fem.fem.assembly import make_space
    from pbd_vs_fem.fem.material import lame_parameters
    from pbd_vs_fem.fem.mesh import mesh_shape
    from pbd_vs_fem.fem.problem import leader_dofs
    from pbd_vs_fem.fem.solvers import DIRECT_LIMIT, Factorised, pardiso_available, rigid_body_modes

    lam, mu = lame_parameters(1.0, 0.3, "stress")
    s, (gl, gr) = astm()
    for dofs in sizes:
        sm = mesh_shape(s, h_for(dofs), {"l": gl, "r": gr})
        space = make_space(sm.mesh, 1)
        fixed, region = leader_dofs(space, [("l", gl), ("r", gr)])
        vals = np.where((region == 1) & (fixed % 2 == 0), D, 0.0)
        n = space.n_dofs
        free = np.setdiff1d(np.arange(n), fixed)
        plain_method = "direct" if len(free) <= DIRECT_LIMIT else "amg"

        def fused(method="pardiso"):
            t0 = time.perf_counter()
            c = lin.condensed_p1(sm.mesh, lam, mu, fixed, vals)
            t1 = time.perf_counter()
            x = Factorised(c.upper, method, None if method != "amg" else rigid_body_modes(space.doflocs)[c.free],
                           upper=True).solve(c.rhs)
            return t1 - t0, time.perf_counter() - t1, x

        def plain(method="pardiso"):
            t0 = time.perf_counter()
            K = lin.stiffness(make_space(sm.mesh, 1), lam, mu)
            Kff, b = K[free][:, free], -(K[free][:, fixed] @ vals)
            del K
            t1 = time.perf_counter()
            x = Factorised(Kff, method, rigid_body_modes(space.doflocs)[free] if method == "amg" else None).solve(b)
            return t1 - t0, time.perf_counter() - t1, x

        fused()  # numba's kernels loaded
        rows = {}
        contenders = [("fused + pardiso", fused), ("plain + pardiso", plain)] if pardiso_available() else []
        contenders += [(f"plain + {plain_method}", lambda: plain(plain_method))]
        for _ in range(rounds):
            for name, f in contenders:
                a, b, x = f()
                best = rows.get(name, (math.inf, math.inf, math.inf, x))
                rows[name] = (min(best[0], a), min(best[1], b), min(best[2], a + b), x)
        ref = rows[contenders[0][0]][3]
        print(f"\nfast paths and their plain twins, P1 at {n} DOFs (least of {rounds}, alternated)")
        print(f"{'path':<22}{'assembly s':>12}{'solve s':>10}{'total s':>10}{'|x - first| / |x|':>20}")
        for name, (a, b, t, x) in rows.items():
            print(f"{name:<22}{a:>12.2f}{b:>10.2f}{t:>10.2f}{np.abs(x - ref).max() / np.abs(ref).max():>20.1e}")
    child = ("import os, sys, time; os.environ['PBD_VS_FEM_CACHE'] = 'off'\n"
             "if sys.argv[1] == 'plain': sys.modules['numba'] = None\n"
             "from pbd_vs_fem.catalogue import get_case\nfrom pbd_vs_fem.fem.mesh import mesh_shape\n"
             "c = get_case('astm_square'); t = time.perf_counter()\n"
             "m = mesh_shape(c.shape, c.fem.h, {r.name: r.region for r in c.leaders})\n"
             "print(time.perf_counter() - t, m.mesh.nvertices, m.min_angle)")
    best = {}
    for _ in range(rounds):
        for variant in ("compiled", "plain"):
            out = subprocess.run([sys.executable, "-c", child, variant], capture_output=True, text=True,
                                 cwd=ROOT, check=True).stdout.split()
            best[variant] = min(best.get(variant, math.inf), float(out[0]))
            print(f"  cold astm_square mesh, star searches {variant}: {float(out[0]):.2f} s, "
                  f"{out[1]} vertices, smallest angle {float(out[2]):.4f}")
    print(f"cold astm_square mesh: compiled {best['compiled']:.2f} s, plain {best['plain']:.2f} s "
          f"(least of {rounds})")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1e5 DOFs only")
    ap.add_argument("--sizes", type=float, nargs="+", help="target P1 DOFs (default 1e5 1e6)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--gmsh-large", action="store_true", help="also mesh 1e6 DOFs with gmsh")
    ap.add_argument("--more", action="store_true", help="also P2 neo-Hookean and interpolation")
    ap.add_argument("--no-meshing", action="store_true", help="skip the meshing table")
    ap.add_argument("--meshing-only", action="store_true", help="only the meshing and mesh quality tables")
    ap.add_argument("--mesh-baseline", default=None, metavar="REV",
                    help="also time the default mesher as committed at REV, rounds alternated")
    ap.add_argument("--amg-large", action="store_true", help="also time the AMG path at 1e6 DOFs (about 25 s a round)")
    ap.add_argument("--twins", action="store_true",
                    help="only the fast paths against their plain twins (at --sizes, default 1e6)")
    ap.add_argument("--ngsolve-python", default=NGSOLVE_PYTHON)
    ap.add_argument("--child", nargs=3, metavar=("H", "METHOD", "MESH_OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    os.environ["PBD_VS_FEM_CACHE"] = "off"  # time meshing, not the disk cache
    if args.child:
        h, method, mesh_out = args.child
        print(json.dumps(child_solve(float(h), method, mesh_out)))
        return
    with open("/proc/loadavg") as f:
        print(f"load average at start: {f.read().split()[0]} on {os.cpu_count()} cores")
    sizes = (100_000,) if args.quick else (100_000, 1_000_000)
    if args.sizes:
        sizes = tuple(int(x) for x in args.sizes)
    if args.twins:
        twins(tuple(int(x) for x in args.sizes) if args.sizes else (1_000_000,), min(args.rounds, 2))
        return
    mesh_rows = meshing(sizes, args.rounds, args.gmsh_large, args.mesh_baseline) if not args.no_meshing else {}
    if not args.no_meshing:
        catalogue_quality()
    if args.meshing_only:
        with open("/proc/loadavg") as f:
            print(f"load average at end: {f.read().split()[0]}")
        return
    lin_rows = linear(sizes, args.rounds, args.ngsolve_python, args.amg_large)
    summary(mesh_rows, lin_rows, max(sizes))
    if args.more:
        more()
    with open("/proc/loadavg") as f:
        print(f"load average at end: {f.read().split()[0]}")


if __name__ == "__main__":
    main()
