"""Benchmark of the elastic rule on the neo-Hookean energy (prints figures;
asserts nothing).

At N sites (a square of the square lattice, left column held, right column
pulled by 20 % of the side in `STEPS_PULL` steps):
- the step: seconds per Jacobi step of the neo-Hookean rule (its per-site
  Newton) beside the linear elastic rule's step on the same body;
- the exact equilibrium: Newton with load stepping on the whole lattice
  (MKL PARDISO's Cholesky where MKL loads, else SuperLU), beside the
  linear rule's equilibrium (one solve);
and neo-Hookean FEM (P1) on about the same number of unknowns (`--fem`).

Run: python benchmarks/bench_neohookean.py [--sites N ...] [--fem]
On a shared machine the figures are upper bounds; say the load beside them.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import build_model, equilibrium
from pbd_vs_fem.pbd.engine import Bonds, Engine

STEPS_PULL = 20
STEPS_TIMED = 3


def case(n: int, model: str) -> Case:
    side = float(round(math.sqrt(n)) - 1)
    return Case(
        f"neo_bench_{n}", "square pulled by 20 %", Rectangle(side, side), Lattice("square"),
        rule=Rule("elastic", model=model), steps=STEPS_PULL,
        leaders=(LeaderRegion("held", Box(xmax=0.0)),
                 LeaderRegion("pulled", Box(xmin=side), Program((0.2 * side / STEPS_PULL, 0.0), STEPS_PULL))),
    )


def time_steps(model) -> float:
    eng = Engine(model, backend="scipy")
    bonds = Bonds.of(model)
    u = np.zeros((2, model.n_sites))
    out = np.empty_like(u)
    best = math.inf
    for t in range(1, STEPS_TIMED + 1):
        t0 = time.perf_counter()
        eng.advance(u, out, t, bonds)
        best = min(best, time.perf_counter() - t0)
        u, out = out, u
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sites", type=int, nargs="+", default=[100_000])
    ap.add_argument("--fem", action="store_true", help="also neo-Hookean FEM (P1) on about the same unknowns")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}")
    for n in args.sites:
        for model in ("linear", "neo-hookean"):
            t0 = time.perf_counter()
            m = build_model(case(n, model))
            built = time.perf_counter() - t0
            step = time_steps(m)
            t0 = time.perf_counter()
            equilibrium(m)
            eq = time.perf_counter() - t0
            print(f"{m.n_sites:>9} sites  {model:<12} model {built:6.2f} s  step {step:8.4f} s  "
                  f"equilibrium {eq:7.2f} s")
        if args.fem:
            from pbd_vs_fem.fem import solve_case

            side = float(round(math.sqrt(n)) - 1)
            t0 = time.perf_counter()
            sol = solve_case(case(n, "linear").with_fem(model="neo-hookean", order=1, h=1.0))
            print(f"{sol.n_dofs:>9} dofs   neo-Hookean FEM P1 h = 1 (side {side:g}) {time.perf_counter() - t0:7.2f} s")


if __name__ == "__main__":
    main()
