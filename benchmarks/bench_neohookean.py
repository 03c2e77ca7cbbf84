"""Benchmark of the elastic rule on the neo-Hookean energy (prints figures;
asserts nothing).

At N sites (a square of the square lattice, left column held, right column
pulled by 20 % of the side in `STEPS_PULL` steps):
- the step: seconds per Jacobi step of the neo-Hookean rule (its per-site
  Newton) beside the linear elastic rule's step on the same body, timed
  mid-pull (after `STEPS_BEFORE` untimed steps: the pull has reached that
  many layers of followers, so the Newton has work at each of them);
- the exact equilibrium: Newton with load stepping on the whole lattice
  (MKL PARDISO's Cholesky where MKL loads, else SuperLU), beside the
  linear rule's equilibrium (one solve);
- neo-Hookean FEM (P1, `fem.solve_case`) on about the same number of
  unknowns (h chosen so that its DOFs are within 15 % of the rule's
  2 n_followers), with `--fem`.

Run: python benchmarks/bench_neohookean.py [--sites N ...] [--fem]
Times are wall seconds (and CPU seconds of this process); on a shared
machine they are upper bounds; the load average is printed beside them.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.fem import solve_case
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import build_model, equilibrium
from pbd_vs_fem.pbd.engine import Bonds, Engine

STEPS_PULL = 20
STEPS_BEFORE = 10
STEPS_TIMED = 3


def case(n: int, model: str) -> Case:
    side = float(round(math.sqrt(n)) - 1)
    return Case(
        f"neo_bench_{n}", "square pulled by 20 %", Rectangle(side, side), Lattice("square"),
        rule=Rule("elastic", model=model), steps=STEPS_PULL,
        leaders=(LeaderRegion("held", Box(xmax=0.0)),
                 LeaderRegion("pulled", Box(xmin=side), Program((0.2 * side / STEPS_PULL, 0.0), STEPS_PULL))),
    )


def clock():
    return time.perf_counter(), time.process_time()


def since(start) -> tuple[float, float]:
    w, c = clock()
    return w - start[0], c - start[1]


def time_steps(model) -> tuple[float, float]:
    """Best (wall, CPU) seconds of one step over `STEPS_TIMED` steps taken
    after `STEPS_BEFORE` untimed ones."""
    eng = Engine(model, backend="scipy")
    bonds = Bonds.of(model)
    u = np.zeros((2, model.n_sites))
    out = np.empty_like(u)
    best = (math.inf, math.inf)
    for t in range(1, STEPS_BEFORE + STEPS_TIMED + 1):
        t0 = clock()
        eng.advance(u, out, t, bonds)
        if t > STEPS_BEFORE:
            best = min(best, since(t0))
        u, out = out, u
    return best


def fem_on_unknowns(n: int, unknowns: int):
    """Neo-Hookean FEM (P1) on the benchmark's square with about `unknowns`
    DOFs: (dofs, wall, CPU) of the solve (mesh + assembly + Newton)."""
    c = case(n, "linear")
    h = 1.0
    for _ in range(3):
        t0 = clock()
        sol = solve_case(c.with_fem(model="neo-hookean", order=1, h=h))
        wall, cpu = since(t0)
        if abs(sol.n_dofs / unknowns - 1) < 0.15:
            break
        h *= math.sqrt(sol.n_dofs / unknowns)
    return sol.n_dofs, wall, cpu


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sites", type=float, nargs="+", default=[1e5])
    ap.add_argument("--fem", action="store_true", help="also neo-Hookean FEM (P1) on about the same unknowns")
    ap.add_argument("--no-equilibrium", action="store_true", help="time the steps only")
    args = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.1f}; seconds wall (CPU)")
    for n in map(int, args.sites):
        for model in ("linear", "neo-hookean"):
            t0 = clock()
            m = build_model(case(n, model))
            built = since(t0)[0]
            sw, sc = time_steps(m)
            line = (f"{m.n_sites:>9} sites  {model:<12} model {built:6.2f}  step {sw:8.4f} ({sc:.4f})")
            if not args.no_equilibrium:
                t0 = clock()
                equilibrium(m)
                ew, ec = since(t0)
                line += f"  equilibrium {ew:7.2f} ({ec:.2f}), {2 * len(m.follower)} unknowns"
            print(line, f" [load {os.getloadavg()[0]:.1f}]", flush=True)
        if args.fem:
            dofs, fw, fc = fem_on_unknowns(n, 2 * len(m.follower))
            print(f"{dofs:>9} dofs   neo-Hookean FEM P1 solve {fw:7.2f} ({fc:.2f})  [load {os.getloadavg()[0]:.1f}]",
                  flush=True)


if __name__ == "__main__":
    main()
