"""The elastic rule on the neo-Hookean energy converges to neo-Hookean FEM
under refinement of the lattice: a strip on lattice rows, clamped at both
edge columns and pulled by half its length (nominal strain 0.5), at
a, a/2, a/4 against a fine P2 solution at the coarse lattice's sites."""

import numpy as np

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.fem import solve_case
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import build_model, equilibrium

L, H, PULL = 8.0, 2.0, 4.0


def strip(a: float) -> Case:
    return Case(
        "neo_strip", "clamped strip on lattice rows", Rectangle(L, H), Lattice("square", a=a),
        rule=Rule("elastic", model="neo-hookean"), steps=1,
        leaders=(LeaderRegion("held", Box(xmax=0.0)),
                 LeaderRegion("pulled", Box(xmin=L), Program((PULL, 0.0), 1))),
    )


def test_refinement_against_neo_hookean_fem_at_a_finite_pull():
    coarse = build_model(strip(0.5))
    p0 = coarse.reference[: coarse.n_body]
    fem = solve_case(strip(0.5).with_fem(model="neo-hookean", order=2, h=0.125))
    u_fem = fem.displacement_at(p0)
    errors = []
    for a in (0.5, 0.25, 0.125):
        m = build_model(strip(a))
        x = equilibrium(m)
        ref = m.reference[: m.n_body]
        # the coarse lattice's sites are sites of every finer one
        at = {tuple(np.round(q / 0.125).astype(int)): i for i, q in enumerate(ref)}
        idx = np.array([at[tuple(np.round(q / 0.125).astype(int))] for q in p0])
        u = x[idx] - ref[idx]
        errors.append(np.sqrt(((u - u_fem) ** 2).sum(axis=1).mean()) / PULL)
    order = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # measured (FEM at h = 0.0625 the same to 3e-6): RMS / pull 7.6e-4,
    # 2.4e-4, 7.3e-5: orders 1.63, 1.75, towards 2 (the clamps' corners
    # are singular points of the field, which slows the approach)
    assert errors[0] < 2e-3 and errors[-1] < 1e-4
    assert order[1] > order[0] > 1.5
