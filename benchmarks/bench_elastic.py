"""Benchmark of the elastic rule (prints figures; asserts nothing).

- the elastic step at ~1e6 sites (square lattice) against the barycentre
  step on the same model: time per step, their ratio, and the bytes each
  step must move against the measured memory-copy bandwidth (roofline
  ratio = measured time / (bytes / bandwidth));
- the set-up: triangulation + P1 stiffness + step operator (`--setup`:
  only that, numpy against the compiled assembly, paired, at each of
  `--setup-sites`);
- `--spectrum`: the block-Jacobi spectrum per lattice, nu and plane (the
  convergence condition lambda_max(D^-1 K_ff) < 2 / omega);
- the exact equilibrium (MKL PARDISO's Cholesky where MKL loads, else sparse
  LU, on the 2 n_followers unknowns) against
  FEM's linear solve (P1, `LinearCaseSolver`) on about the same number of
  unknowns.

Run: python benchmarks/bench_elastic.py [--sites N] [--eq-sites M]
Timings are the best of a few batches, the implementations' batches taken
in turn; on a shared machine they are upper bounds of what the hardware
does unloaded.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.fast.pardiso import pardiso_available
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import build_model, equilibrium, rules
from pbd_vs_fem.pbd.engine import Bonds, Engine, _disp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_pbd  # noqa: E402  (the copy-bandwidth probe, one definition)

BATCHES = 3


def copy_bandwidth() -> float:
    """The copy bandwidth, measured as bench_pbd measures it."""
    return bench_pbd.copy_bandwidth()


def case(n: int, rule: Rule) -> Case:
    side = float(round(math.sqrt(n)) - 1)  # whole: the right grip holds the last column
    return Case(
        "bench_elastic", "benchmark", Rectangle(side, side), Lattice("square"), rule=rule,
        leaders=(LeaderRegion("left", Box(xmax=0.4)), LeaderRegion("right", Box(xmin=side - 0.6), Program((0.1, 0), 10**6))),
        steps=10**6,
    )


def time_interleaved(models, n_steps: int, rounds: int = 7) -> list[float]:
    """Best seconds/step of each (model, backend) in `models`, their batches
    taken in turn (the machine is shared: side by side, not one after the
    other)."""
    state = []
    for model, backend in models:
        eng = Engine(model, backend=backend)
        bonds = Bonds.of(model)
        u = _disp(model, model.reference)
        out = np.empty_like(u)
        eng.advance(u, out, 1, bonds)
        state.append([eng, u, out, bonds])
    best = [math.inf] * len(models)
    for _ in range(rounds):
        for i, st in enumerate(state):
            eng, u, out, bonds = st
            t0 = time.perf_counter()
            for t in range(2, 2 + n_steps):
                eng.advance(u, out, t, bonds)
                u, out = out, u
            best[i] = min(best[i], (time.perf_counter() - t0) / n_steps)
            st[1], st[2] = u, out
    return best


def step_bytes(A, n_out: int, n_in: int) -> int:
    """Bytes one sparse product must move: data (8) + index (4) per nonzero,
    the row pointer, the input vector read once and the output written."""
    return A.nnz * (8 + A.indices.itemsize) + A.indptr.nbytes + 8 * (n_in + n_out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sites", type=float, default=1e6)
    ap.add_argument("--eq-sites", type=float, default=2.5e5)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--spectrum", action="store_true", help="only print the Jacobi spectrum table")
    ap.add_argument("--setup", action="store_true", help="only time the set-up, numpy against compiled")
    ap.add_argument("--setup-sites", type=float, nargs="+", default=[1e5, 1e6])
    args = ap.parse_args(argv)
    if args.spectrum:
        spectrum_table()
        return
    if args.setup:
        for n in args.setup_sites:
            setup_table(int(n))
        return
    bw = copy_bandwidth()
    print(f"copy bandwidth: {bw / 1e9:.2f} GB/s (np.copyto, read + write)")

    n = int(args.sites)
    t0 = time.perf_counter()
    mb = build_model(case(n, Rule()))
    tb = time.perf_counter() - t0
    me = build_model(case(n, Rule("elastic")))
    t0 = time.perf_counter()
    st = rules.elastic_stiffness(me)
    t_stiff = time.perf_counter() - t0
    t0 = time.perf_counter()
    eng = Engine(me, backend="numba")
    t_op = time.perf_counter() - t0
    print(f"\n{mb.n_sites} sites ({mb.n_body} body); model build {tb:.1f} s; elastic triangulation + stiffness "
          f"{t_stiff:.1f} s ({len(st.triangulation.triangles)} triangles), step operator {t_op:.1f} s")
    sb, se, se_sp, sb_sp = time_interleaved(
        [(mb, "numba"), (me, "numba"), (me, "scipy"), (mb, "scipy")], args.steps)
    W = Engine(mb, backend="scipy").W
    bb = 2 * step_bytes(W, mb.n_body, mb.n_sites)  # one product per coordinate
    be = step_bytes(eng.A, 2 * me.n_body, 2 * me.n_sites)
    k = eng.kernel
    # the fused kernel moves the blocks' columns (4 B), the row pointer, u in
    # (16 B/site) and out (16 B/site), the leader mask, the source, and
    # either each row's block class (4 B) or its 2 x 2 blocks (32 B a block)
    bk = k.bcol.nbytes + k.bptr.nbytes + 32 * me.n_sites + me.n_body + k.src.nbytes
    if k.classes is None:
        bk += k.blk.nbytes
        how = "blocks read per row"
    else:
        bk += k.classes[0].nbytes
        how = f"{len(k.classes[1]) - 1} block classes"
    print(f"barycentre step: numba {sb * 1e3:.1f} ms, scipy {sb_sp * 1e3:.1f} ms; scipy moves {bb / 1e6:.0f} MB")
    print(f"elastic step:    numba {se * 1e3:.1f} ms ({how}; {bk / 1e6:.0f} MB, roofline {bk / bw * 1e3:.1f} ms, "
          f"ratio {se / (bk / bw):.2f}); scipy {se_sp * 1e3:.1f} ms ({be / 1e6:.0f} MB, "
          f"{eng.A.nnz / me.n_body:.1f} nonzeros per site, ratio {se_sp / (be / bw):.2f} of its own bytes)")
    print(f"elastic / barycentre (numba): {se / sb:.2f} x the time; elastic scipy / numba: {se_sp / se:.2f}")
    if args.eq_sites <= 0:
        return

    m = int(args.eq_sites)
    model = build_model(case(m, Rule("elastic")))
    rules.elastic_stiffness(model)
    t0 = time.perf_counter()
    equilibrium(model)
    t_eq = time.perf_counter() - t0
    unknowns = 2 * len(model.follower)
    how = "PARDISO's Cholesky" if pardiso_available() else "sparse LU"
    print(f"\nelastic equilibrium: {unknowns} unknowns, {t_eq:.1f} s (stiffness cached; {how})")
    from pbd_vs_fem.fem.problem import LinearCaseSolver

    c = model.case
    side = c.shape.bounds[2]
    h = side / math.sqrt(m / 1.15)  # Triangle's quality meshes hold ~1.15 h^-2 nodes per unit area
    for _ in range(2):
        t0 = time.perf_counter()
        solver = LinearCaseSolver(c.with_fem(nu=0.3, order=1, h=h, plane="stress"))
        sol = solver.solve(c.leader_displacements(c.steps))
        t_fem = time.perf_counter() - t0
        dofs = solver.n_dofs
        if abs(dofs / unknowns - 1) < 0.15:
            break
        h *= math.sqrt(dofs / unknowns)
    print(f"FEM P1 linear solve (mesh + assembly + solve): {dofs} DOFs, {t_fem:.1f} s; "
          f"elastic equilibrium / FEM = {t_eq / t_fem:.2f}")
    del sol


def setup_table(n: int, rounds: int = 3) -> None:
    """Triangulation, stiffness and step operator of the elastic rule on
    ~n sites: numpy against the compiled assembly (`fast.elastic_assembly`,
    compiled and cached beforehand), their rounds taken in turn; wall and
    CPU seconds, best of `rounds`."""
    from pbd_vs_fem.pbd import elastic as el

    m = build_model(case(n, Rule("elastic")))
    el.stiffness(m, 0.3, "stress", compiled=True)  # the compiled passes loaded
    best = {}
    for _ in range(rounds):
        for compiled in (False, True):
            parts = []
            for part in ("triangulation", "stiffness", "operator"):
                w, c = time.perf_counter(), time.process_time()
                if part == "triangulation":
                    el.triangulate(m)
                elif part == "stiffness":
                    st = el.stiffness(m, 0.3, "stress", compiled=compiled)
                else:
                    el.step_operator(st, m.n_sites, 1.0, compiled=compiled)
                parts.append((time.perf_counter() - w, time.process_time() - c))
            old = best.get(compiled)
            best[compiled] = parts if old is None else [min(a, b) for a, b in zip(old, parts)]
    print(f"\n{m.n_sites} sites, load {os.getloadavg()[0]:.1f}; seconds wall (CPU), best of {rounds}; "
          "the stiffness includes its triangulation")
    for compiled, parts in best.items():
        cells = "  ".join(f"{name} {w:6.2f} ({c:.2f})" for name, (w, c) in zip(("triangulation", "stiffness", "operator"), parts))
        print(f"  {'compiled' if compiled else 'numpy':9s} {cells}")


def spectrum_table(nus=(-0.9, 0.0, 0.3, 0.45, 0.49), L=16.0, H=8.0):
    """lambda_max of D^-1 K_ff and the spectral radius of the plain (omega = 1)
    and default-damped step, per lattice, nu and plane, on an L x H body
    clamped over a band of 0.5 at each end (lambda_min is a property of the
    body's size: ~ (a / L)^2)."""
    from pbd_vs_fem.pbd import elastic as el

    om = rules.ELASTIC_DAMPING
    print(f"\n{L:g} x {H:g} body, ends clamped; rho(omega) = max(|1 - omega l_min|, |1 - omega l_max|)")
    print(f"{'lattice':22s} {'plane':6s} {'nu':>6s} {'l_min':>8s} {'l_max':>7s} {'rho(1)':>7s} {f'rho({om:g})':>9s}")
    for kind in ("square", "hexagonal", "centred_rectangular", "rectangular", "oblique", "honeycomb"):
        for plane in ("stress", "strain"):
            for nu in nus:
                c = Case("s", "s", Rectangle(L + 0.5 if kind == "honeycomb" else L, H), Lattice(kind),
                         rule=Rule("elastic", nu=nu, plane=plane),
                         leaders=(LeaderRegion("l", Box(xmax=0.5)), LeaderRegion("r", Box(xmin=L - 0.5))))
                m = build_model(c)
                lo, hi = el.jacobi_spectrum(rules.elastic_stiffness(m), m.follower)
                r1 = max(abs(1 - lo), abs(1 - hi))
                rd = max(abs(1 - om * lo), abs(1 - om * hi))
                print(f"{kind:22s} {plane:6s} {nu:6.2f} {lo:8.5f} {hi:7.4f} {r1:7.4f} {rd:9.5f}")


if __name__ == "__main__":
    main()
