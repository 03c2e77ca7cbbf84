"""The multigrid fixed point against the direct one (SuperLU)."""

import dataclasses

import numpy as np
import pytest

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Neighbours, Program, Rule
from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import build_model, equilibrium
from pbd_vs_fem.pbd import fixed_point

#: AMG stops at a relative residual of 1e-12 (the default rtol); on these
#: systems that leaves the positions within 1e-9 of the largest leader
#: displacement of the direct solve.
AGREE = 1e-9


@pytest.mark.parametrize("name", ["astm_square", "astm_square_rectangle", "astm_square_poisson", "astm_rect_centred_cn5"])
def test_amg_matches_lu(name):
    case = CASES[name]
    m = build_model(case)
    d = case.max_leader_displacement()
    x_lu = equilibrium(m, method="lu")
    x_amg = equilibrium(m, method="amg")
    err = np.abs(x_amg - x_lu).max()
    assert err < AGREE * d, err


def test_auto_uses_amg_above_the_limit(monkeypatch):
    m = build_model(CASES["astm_square"])
    calls = []
    real = fixed_point._fixed_point_solver
    monkeypatch.setattr(fixed_point, "_fixed_point_solver", lambda method, *a: calls.append(method) or real(method, *a))
    monkeypatch.setattr(fixed_point, "LU_LIMIT", 10)
    x = equilibrium(m)
    assert calls == ["amg"] and np.abs(x - equilibrium(m, method="lu")).max() < AGREE * 375


@pytest.mark.parametrize("kind", ["square", "hexagonal", "honeycomb"])
def test_amg_rigid_translation_is_exact(kind):
    d = (0.7, -0.4)
    c = Case(
        "rigid", "d", Rectangle(12, 8), Lattice(kind), neighbours=Neighbours(),
        leaders=(LeaderRegion("left", Box(xmax=0.1), Program(d, 1)), LeaderRegion("right", Box(xmin=11.1), Program(d, 1))),
        steps=1,
    )
    m = build_model(c)
    assert np.abs(equilibrium(m, method="amg") - (m.reference + d)).max() < 1e-12


def test_amg_linear_field_of_the_clamped_strip():
    d, L = 2.0, 40.0
    c = Case(
        "strip", "d", Rectangle(L, 6), Lattice("square"), rule=Rule(),
        leaders=(LeaderRegion("left", Box(xmax=0)), LeaderRegion("right", Box(xmin=L), Program((d, 0), 1))),
        steps=1,
    )
    m = build_model(c)
    u = equilibrium(m, method="amg") - m.reference
    nb = m.n_body
    assert np.abs(u[:nb, 0] - d * m.reference[:nb, 0] / L).max() < 1e-10 * d
    assert np.abs(u[:, 1]).max() == 0.0  # no y data: the y solve is skipped, exactly zero


def test_amg_poisson_held_at_one_end_matches_lu():
    c = Case(
        "split", "d", Rectangle(10, 4), Lattice("square"),
        leaders=(LeaderRegion("left", Box(xmax=0), Program((1.0, 0), 1)),), steps=1,
    )
    # a Poisson coupling on a body held at one end only still has a unique fixed point
    m = build_model(dataclasses.replace(c, rule=Rule("poisson", K=0.1)))
    x = equilibrium(m, method="amg")
    assert np.abs(x - equilibrium(m, method="lu")).max() < AGREE


def test_symmetric_systems_take_conjugate_gradients():
    """First-shell square and honeycomb neighbourhoods scale to a graph
    Laplacian (aggregation multigrid, or pyamg's smoothed aggregation, and
    CG on it); a second shell's frame makes the system unsymmetric
    (Ruge-Stueben + BiCGSTAB); both match LU."""
    seen = {}
    real = fixed_point._fixed_point_solver

    def spy(*a):
        f = real(*a)
        seen[name] = f.symmetric
        return f

    for name in ("shear_square", "shear_honeycomb", "shear_square_poisson_2g"):
        m = build_model(CASES[name])
        fixed_point._fixed_point_solver = spy
        try:
            x = equilibrium(m, method="amg")
        finally:
            fixed_point._fixed_point_solver = real
        assert np.abs(x - equilibrium(m, method="lu")).max() < AGREE * CASES[name].max_leader_displacement()
    assert seen == {"shear_square": True, "shear_honeycomb": True, "shear_square_poisson_2g": False}
