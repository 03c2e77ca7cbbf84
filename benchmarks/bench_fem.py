"""FEM timings (printed, no asserts): python benchmarks/bench_fem.py [--quick]

1. Linear elasticity, P1 and P2, about 1e4, 1e5 and 1e6 DOFs: gmsh meshing,
   assembly (spaces and K) and solve, for the direct (SuperLU) and the AMG
   (pyamg smoothed aggregation + CG, rigid-body near-nullspace) paths.
   A 400 x 100 strip, one end held, the other pulled and sheared.
2. Neo-Hookean ASTM D638 Type I (the catalogue's specimen) to the paper's
   stretch: 150 steps of 2.5 units, 375 units in all.
3. Interpolation at 1e5 points.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from pbd_vs_fem.case import Case, FEMSettings, LeaderRegion, Program
from pbd_vs_fem.fem import solve_case
from pbd_vs_fem.fem.assembly import make_space
from pbd_vs_fem.fem.linear import stiffness_parts
from pbd_vs_fem.fem.material import lame_parameters
from pbd_vs_fem.fem.mesh import mesh_shape
from pbd_vs_fem.fem.problem import leader_dofs
from pbd_vs_fem.fem.solvers import Factorised, rigid_body_modes
from pbd_vs_fem.geometry import ASTMD638, Box, Rectangle

#: SuperLU beyond this many DOFs is hopeless here (minutes, many GiB of fill)
DIRECT_MAX = 300_000


def strip_case() -> Case:
    return Case(
        name="strip", description="400 x 100 strip", shape=Rectangle(400.0, 100.0), steps=1,
        leaders=(LeaderRegion("left", Box(xmax=0.0), Program()),
                 LeaderRegion("right", Box(xmin=400.0), Program(velocity=(4.0, 2.0), ramp_steps=1))),
    )


def h_for(dofs: int, order: int, area: float = 4e4) -> float:
    # about 1.155 area / h^2 vertices on a Frontal-Delaunay mesh; P2 has ~4x the DOFs
    return math.sqrt(2 * 1.155 * area * (4 if order == 2 else 1) / dofs)


def bench_linear(order: int, dofs: int) -> None:
    case = strip_case()
    h = h_for(dofs, order)
    t0 = time.perf_counter()
    sm = mesh_shape(case.shape, h, {r.name: r.region for r in case.leaders})
    t_mesh = time.perf_counter() - t0
    t0 = time.perf_counter()
    space = make_space(sm.mesh, order)
    lam, mu = lame_parameters(1.0, 0.3, "stress")
    K = stiffness_parts(space).combine(lam, mu)
    t_asm = time.perf_counter() - t0
    fixed, region = leader_dofs(space, [(r.name, r.region) for r in case.leaders])
    d = case.leader_displacements(1)
    free = np.setdiff1d(np.arange(space.n_dofs), fixed)
    uD = d[region, fixed % 2]
    t0 = time.perf_counter()
    Kff = K[free][:, free]
    b = -(K[free][:, fixed] @ uD)
    B = rigid_body_modes(space.doflocs)[free]
    t_cond = time.perf_counter() - t0
    line = f"P{order} {space.n_dofs:>8d} DOFs  mesh {t_mesh:6.2f} s  assembly {t_asm:6.2f} s  condense {t_cond:5.2f} s"
    ref = None
    for method in ("direct", "amg"):
        if method == "direct" and space.n_dofs > DIRECT_MAX:
            line += "  direct: skipped (SuperLU fill makes it hopeless at this size)"
            continue
        t0 = time.perf_counter()
        solver = Factorised(Kff, method, B)
        t_setup = time.perf_counter() - t0
        t0 = time.perf_counter()
        x = solver.solve(b)
        t_solve = time.perf_counter() - t0
        extra = f", {solver.iterations[-1]} CG its" if method == "amg" else ""
        dev = "" if ref is None else f", |du|/|u| vs direct {np.linalg.norm(x - ref) / np.linalg.norm(ref):.1e}"
        ref = x if ref is None else ref
        total = t_asm + t_cond + t_setup + t_solve
        line += f"  {method}: setup {t_setup:6.2f} s solve {t_solve:6.2f} s{extra}{dev} (assembly+solve {total:6.2f} s)"
    print(line, flush=True)


def astm_case() -> Case:
    s = ASTMD638("I", scale=30 / 19)
    gl, gr = s.grips()
    return Case(name="astm", description="ASTM D638 Type I", shape=s, steps=150,
                leaders=(LeaderRegion("left grip", gl, Program()),
                         LeaderRegion("right grip", gr, Program(velocity=(2.5, 0.0), ramp_steps=150))),
                fem=FEMSettings(model="neo-hookean"))


def bench_neohookean(order: int, h: float, plane: str = "stress") -> None:
    case = astm_case()
    t0 = time.perf_counter()
    sol = solve_case(case, model="neo-hookean", order=order, h=h, plane=plane)
    wall = time.perf_counter() - t0
    its = sum(len(r) for r in sol.newton_history)
    print(f"neo-Hookean ASTM P{order} h={h:g} plane {plane}: {sol.n_dofs} DOFs, 375 units in "
          f"{len(sol.newton_history)} load steps, {its} Newton iterations, assembly+solve {sol.seconds:.2f} s "
          f"(with meshing {wall:.2f} s); right grip force {sol.reactions['right grip'][0]:.4g} (E = 1)",
          flush=True)


def bench_interpolation(n: int = 100_000) -> None:
    case = astm_case()
    sol = solve_case(case, model="linear", order=2, h=1.0)
    s = case.shape
    rng = np.random.default_rng(0)
    x0, y0, x1, y1 = s.bounds
    p = np.column_stack([rng.uniform(x0, x1, 3 * n), rng.uniform(y0, y1, 3 * n)])
    p = p[s.contains(p)][:n]
    t0 = time.perf_counter()
    sol.locator._build()
    t_loc = time.perf_counter() - t0
    t0 = time.perf_counter()
    u = sol.displacement_at(p)
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    sol.displacement_at(p)
    t_again = time.perf_counter() - t0
    print(f"interpolation: {len(p)} points, P2 mesh of {sol.mesh.nelements} triangles: TriFinder build {t_loc:.3f} s, "
          f"locate + matrix + evaluate {t_first:.3f} s, same points again {t_again:.4f} s; max |u| {np.abs(u).max():.4g}",
          flush=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the 1e6-DOF runs")
    args = ap.parse_args(argv)
    print("== linear elasticity, strip 400 x 100, plane stress nu = 0.3 ==")
    for order in (1, 2):
        for dofs in (10_000, 100_000) + (() if args.quick else (1_000_000,)):
            bench_linear(order, dofs)
    print("== neo-Hookean ASTM D638 Type I (W0 = 30), right grip pulled 375 units ==")
    for order, h in ((1, 1.0), (2, 2.0), (2, 1.0)):
        bench_neohookean(order, h)
    bench_neohookean(2, 1.0, "strain")
    print("== interpolation ==")
    bench_interpolation()


if __name__ == "__main__":
    main()
