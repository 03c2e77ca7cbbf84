"""Benchmark of the PBD engine (prints figures; asserts nothing).

- time per Jacobi step at 1e4, 1e5, 1e6 sites (square and hexagonal,
  barycentre and distance-weighted);
- the bytes a step must move against the measured memory-copy bandwidth
  (the roofline ratio: measured time / (bytes / bandwidth));
- speed-up over a plain per-site Python loop of the same rule;
- astm_square: `equilibrium` against relaxation to the same tolerance, and
  how far steps 2650 and 10000 are from the exact fixed point.

Run: python benchmarks/bench_pbd.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.geometry import ASTMD638, Box, Rectangle
from pbd_vs_fem.pbd import build_model, equilibrium
from pbd_vs_fem.pbd.engine import Engine, _disp


#: Timings are the best of this many batches: the machine is shared, and the
#: best batch is the closest to what the hardware does unloaded.
BATCHES = 3


def copy_bandwidth(nbytes: int = 256 * 2**20, reps: int = 5) -> float:
    """Bytes per second of np.copyto on a large array (read + write counted)."""
    a = np.ones(nbytes // 8)
    b = np.empty_like(a)
    np.copyto(b, a)
    best = math.inf
    for _ in range(BATCHES):
        t = time.perf_counter()
        for _ in range(reps):
            np.copyto(b, a)
        best = min(best, (time.perf_counter() - t) / reps)
    return 2 * a.nbytes / best


def square_case(n: int, kind: str, rule: str) -> Case:
    """A body of about n sites, clamped left, pulled right."""
    if kind == "square":
        side = math.sqrt(n)
        w = h = side - 1
    else:
        h = math.sqrt(n * math.sqrt(3) / 2)
        w = n / (h / (math.sqrt(3) / 2)) - 1
    return Case(
        f"bench_{kind}", "benchmark", Rectangle(w, h), Lattice(kind), rule=Rule(rule),
        leaders=(LeaderRegion("left", Box(xmax=0.4)), LeaderRegion("right", Box(xmin=w - 0.6), Program((0.1, 0), 10**6))),
        steps=10**6,
    )


def time_steps(model, reps: int) -> float:
    eng = Engine(model)
    u = np.zeros((2, model.n_sites))
    out = np.empty_like(u)
    for t in range(1, 4):
        eng.advance(u, out, t)
        u, out = out, u
    best = math.inf
    t = 4
    for _ in range(BATCHES):
        t0 = time.perf_counter()
        for _ in range(reps):
            eng.advance(u, out, t)
            u, out = out, u
            t += 1
        best = min(best, (time.perf_counter() - t0) / reps)
    return best


def plain_scipy_step(model, reps: int) -> float:
    """The straightforward scipy version: W @ x and W @ y with fresh arrays."""
    eng = Engine(model)
    W = eng.W
    nb = model.n_body
    x = np.zeros(model.n_sites)
    y = np.zeros(model.n_sites)
    lead = model.leader
    fol = model.follower
    F = model.frame_matrix
    best = math.inf
    for _ in range(BATCHES):
        t0 = time.perf_counter()
        for t in range(reps):
            nx, ny = W @ x, W @ y
            x2, y2 = x.copy(), y.copy()
            x2[fol], y2[fol] = nx[fol], ny[fol]
            x2[lead] += 0.1
            x2[nb:], y2[nb:] = F @ x2[:nb], F @ y2[:nb]
            x, y = x2, y2
        best = min(best, (time.perf_counter() - t0) / reps)
    return best


def must_move(model, rule: str) -> int:
    """Bytes a step cannot avoid: read u, write u, read the operator once
    (int32 indptr and indices, float64 data); distance weights also write
    the data once."""
    N, n = model.n_sites, model.n_body
    nnz = model.neighbours.nnz
    b = 2 * 8 * N + 2 * 8 * N + 4 * (n + 1) + 12 * nnz
    if rule == "distance_weighted":
        b += 8 * nnz
    return b


def python_loop_step(model, x, y):
    """A plain per-site loop of the anchored barycentre rule (displacements)."""
    nbh = model.neighbours
    indptr, indices = nbh.indptr.tolist(), nbh.indices.tolist()
    lead = set(model.leader.tolist())
    nx, ny = list(x), list(y)
    for j in range(model.n_body):
        if j in lead:
            continue
        sx = sy = 0.0
        a, b = indptr[j], indptr[j + 1]
        for k in indices[a:b]:
            sx += x[k]
            sy += y[k]
        nx[j], ny[j] = sx / (b - a), sy / (b - a)
    return nx, ny


def bench_steps(bw: float, sizes) -> None:
    print(f"{'lattice':10s} {'rule':18s} {'sites':>9s} {'ms/step':>9s} {'MB/step':>8s} {'roofline':>9s}  plain scipy")
    for n in sizes:
        for kind in ("square", "hexagonal"):
            for rule in ("barycentre", "distance_weighted"):
                m = build_model(square_case(n, kind, rule))
                reps = max(4, int(1e6 / m.n_sites))
                dt = time_steps(m, reps)
                byt = must_move(m, rule)
                ideal = byt / bw
                extra = ""
                if rule == "barycentre":
                    extra = f"{plain_scipy_step(m, reps) / ideal:.2f}x"
                print(
                    f"{kind:10s} {rule:18s} {m.n_sites:9d} {dt * 1e3:9.3f} {byt / 1e6:8.1f} {dt / ideal:8.2f}x  {extra}"
                )


def bench_python_loop() -> None:
    m = build_model(square_case(10_000, "square", "barycentre"))
    x = [0.0] * m.n_sites
    y = [0.0] * m.n_sites
    for j in m.leader:
        x[j] = 1.0
    tp = math.inf
    for _ in range(BATCHES):
        t0 = time.perf_counter()
        python_loop_step(m, x, y)
        tp = min(tp, time.perf_counter() - t0)
    dt = time_steps(m, 200)
    print(f"python per-site loop, {m.n_sites} sites: {tp * 1e3:.1f} ms/step; engine {dt * 1e3:.3f} ms/step; speed-up {tp / dt:.0f}x")


def astm_square(max_steps: int) -> None:
    shape = ASTMD638("I", scale=30 / 19)
    left, right = shape.grips()
    case = Case(
        "astm_square", "benchmark", shape, Lattice("square"),
        leaders=(LeaderRegion("left", left), LeaderRegion("right", right, Program((2.5, 0.0), 150))),
        steps=2650,
    )
    m = build_model(case)
    d = 375.0
    t_eq = math.inf
    for _ in range(BATCHES):
        t0 = time.perf_counter()
        x_eq = equilibrium(m)
        t_eq = min(t_eq, time.perf_counter() - t0)
    t0 = time.perf_counter()
    x_it = equilibrium(m, method="iterative")
    t_it = time.perf_counter() - t0
    print(f"astm_square: {m.n_body} body + {m.n_frame} frame sites")
    print(f"  equilibrium: LU {t_eq * 1e3:.1f} ms, iterative {t_it * 1e3:.1f} ms (they differ by {np.abs(x_eq - x_it).max():.1e})")
    # how exact is the direct solve: one more step from it moves it by
    eng = Engine(m)
    u = _disp(m, x_eq)
    out = np.empty_like(u)
    eng.advance(u, out, case.steps)
    err_eq = np.abs(out - u).max()
    print(f"  one Jacobi step from the LU fixed point moves it by {err_eq:.1e} (of d = {d})")

    ueq = _disp(m, x_eq)
    x0 = m.reference[: m.n_body]
    key = {(round(p[0], 6), round(p[1], 6)): i for i, p in enumerate(x0)}
    my = np.array([key[(round(p[0], 6), round(30.0 - p[1], 6))] for p in x0])
    xc = 0.5 * (x0[:, 0].min() + x0[:, 0].max())
    mx = np.array([key.get((round(2 * xc - p[0], 6), round(p[1], 6)), -1) for p in x0])
    ok = mx >= 0

    def asymmetry(uu):
        """Largest departure from the mirror x -> 2 xc - x (u_x + u_x' = d)."""
        ub = uu[:, : m.n_body]
        return np.abs(ub[0, ok] + ub[0, mx[ok]] - d).max()

    u = np.zeros((2, m.n_sites))
    out = np.empty_like(u)
    tol = max(1e-9 * d, 10 * err_eq)
    t0 = time.perf_counter()
    reached = None
    report = {}
    for t in range(1, max_steps + 1):
        eng.advance(u, out, t)
        u, out = out, u
        if t in (150, 2650, 10000, 100000):
            report[t] = (np.abs(u - ueq).max(), asymmetry(u))
        if t > 150 and t % 100 == 0 and np.abs(u - ueq).max() < tol:
            reached = t
            break
    t_rel = time.perf_counter() - t0
    for t, (e, a) in report.items():
        print(f"  step {t:6d}: max |x - x_fixed| = {e:.3e} ({e / d:.1e} of d); mirror asymmetry {a:.3e}")
    if reached:
        print(
            f"  relaxation reaches {tol:.1e} of the fixed point at step {reached} in {t_rel:.1f} s "
            f"({t_rel / reached * 1e3:.3f} ms/step): equilibrium (LU) is {t_rel / t_eq:.0f}x faster"
        )
    else:
        e = np.abs(u - ueq).max()
        print(f"  relaxation: {max_steps} steps in {t_rel:.1f} s, still {e:.2e} away (tol {tol:.1e}); equilibrium is > {t_rel / t_eq:.0f}x faster")
    ub = ueq[:, : m.n_body]
    print(f"  fixed point y-mirror asymmetry (y -> 30 - y): u_x {np.abs(ub[0] - ub[0, my]).max():.1e}, u_y {np.abs(ub[1] + ub[1, my]).max():.1e}")
    print(
        f"  body sites x in [{x0[:, 0].min():g}, {x0[:, 0].max():g}] (shape length {shape.dim('L0'):.3f}); "
        f"left grip {np.unique(x0[m.leader_region[:m.n_body] == 0, 0]).size} columns, "
        f"right grip {np.unique(x0[m.leader_region[:m.n_body] == 1, 0]).size} columns"
    )
    print(f"  fixed point x-mirror asymmetry about x = {xc:g}: {asymmetry(ueq):.3f} ({asymmetry(ueq) / d:.1e} of d)")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="sizes 1e4 and 1e5 only, shorter relaxation")
    a = p.parse_args(argv)
    bw = copy_bandwidth()
    print(f"memory-copy bandwidth (np.copyto, 256 MiB): {bw / 1e9:.1f} GB/s")
    sizes = (10_000, 100_000) if a.quick else (10_000, 100_000, 1_000_000)
    bench_steps(bw, sizes)
    bench_python_loop()
    astm_square(20_000 if a.quick else 400_000)


if __name__ == "__main__":
    main()
