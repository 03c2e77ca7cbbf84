"""The elastic rule on the neo-Hookean energy converges to neo-Hookean FEM
under refinement of the lattice: a strip on lattice rows, clamped at both
edge columns and pulled by half its length (nominal strain 0.5), at
a, a/2, a/4 against a fine P2 solution at the coarse lattice's sites. On
the paper's dog-bone at the paper's pull it necks as neo-Hookean FEM does."""

import json
from pathlib import Path

import numpy as np
import pytest

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.comparisons.measures import lateral as lt
from pbd_vs_fem.fem import solve_case
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import FRAME, build_model, equilibrium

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
    # 2.4e-4, 7.3e-5 (and 2.1e-5 at a/8): orders 1.63, 1.75 (1.78), rising
    # towards 2 (the clamps' corners are singular points of the field,
    # which slows the approach)
    assert errors[0] < 2e-3 and errors[-1] < 1e-4
    assert order[1] > order[0] > 1.5


def _neck_ratio(name: str) -> float:
    """The exact equilibrium's gauge width at mid-span, deformed over
    reference (the column nearest the gauge centre, as `compare` takes it)."""
    case = get_case(name)
    m = build_model(case)
    x = equilibrium(m)
    ref = m.reference
    centre = 0.5 * (case.gauge.xmin + case.gauge.xmax)
    body = np.flatnonzero(m.kind != FRAME)
    col = body[lt.mid_span_column(ref[body], centre, 0, float(case.lattice.a))]
    lo, hi = col[0], col[-1]
    return lt.neck_ratio(ref[lo], ref[hi], x[lo] - ref[lo], x[hi] - ref[hi])


def test_astm_square_neo_hookean_necks_as_neo_hookean_fem_and_the_linear_rule_as_linear_fem():
    published = json.loads((Path(__file__).parents[2] / "docs" / "numbers.json").read_text())
    neo_fem = published["astm_neo_hookean.neck_ratio_fem"]["value"]  # 0.663
    lin_fem = published["astm.neck_ratio_fem"]["value"]  # 0.326
    # measured: 0.664 and 0.329 (the lattice's inset width 20 against the outline's 20.53)
    assert _neck_ratio("astm_square_neo_hookean") == pytest.approx(neo_fem, abs=0.01)
    assert _neck_ratio("astm_square_elastic") == pytest.approx(lin_fem, abs=0.01)
