"""Bulk constants of the rules from their stencils: exact values."""

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Neighbours, Rule
from pbd_vs_fem.comparisons.measures import stencil as st
from pbd_vs_fem.comparisons.measures.energy import total_pe1
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import build_model, equilibrium, pe1

ISO_M1 = {"C11": 1.0, "C22": 1.0, "C12": -1.0, "C66": 1.0, "C16": 0.0, "C26": 0.0}


def bulk(lattice, neighbours=Neighbours(), rule=Rule(), side=12.0):
    return st.bulk_tensor(build_model(st.probe_case(lattice, neighbours, rule, side)))


@pytest.mark.parametrize("lattice", ["square", "hexagonal", "honeycomb"])
@pytest.mark.parametrize("second_shell", [False, True])
@pytest.mark.parametrize("anchored", [True, False])
def test_square_hexagonal_honeycomb_barycentre_is_elastic_with_lambda_minus_mu(lattice, second_shell, anchored):
    b = bulk(Lattice(lattice), Neighbours(second_shell=second_shell), Rule(anchored=anchored))
    assert b.elastic_distance < 1e-12
    assert b.C == pytest.approx(ISO_M1, abs=1e-12)
    # 2D ratio lambda / (lambda + 2 mu) with lambda = -mu: -1; no plane-strain value (lambda + mu = 0)
    assert b.nu_bulk == pytest.approx(-1.0, abs=1e-12) and math.isnan(b.nu_plane_strain)
    assert b.anisotropy < 1e-12 and b.reciprocity == 0 and b.flags == ""


def test_rectangular_lattice_distance_is_exact():
    a, bb = 1.0, 1.5
    b = bulk(Lattice("rectangular", a=a, b=bb))
    assert b.elastic_distance == pytest.approx(abs(bb**2 - a**2) / (2 * math.sqrt(a**4 + bb**4)), rel=1e-12)
    assert b.C["C11"] == pytest.approx(a**2 / bb**2) and b.C["C22"] == pytest.approx(1.0)
    assert b.C["C66"] == pytest.approx((a**2 + bb**2) / (2 * bb**2)) and b.C["C12"] == pytest.approx(-b.C["C66"])
    assert "not elastic" in b.flags and b.anisotropy > 0.1


def test_navier_map_by_hand():
    D = (st.navier_matrix() @ np.arange(1.0, 7.0)).reshape(2, 2, 3)
    assert np.array_equal(D[0, 0], [1, 4, 10]) and np.array_equal(D[1, 1], [4, 2, 12])
    assert np.array_equal(D[0, 1], [5, 6, 7]) and np.array_equal(D[1, 0], D[0, 1])
    C, dist = st.fit_elastic(D)
    assert np.allclose(C, [1, 2, 3, 4, 5, 6]) and dist < 1e-14


def test_asymmetric_neighbourhood_flags_its_first_order_term_and_the_literal_drift():
    b = bulk(Lattice("square"), Neighbours(k=3), Rule(anchored=False))
    assert b.first_order == pytest.approx(1 / 3) and "first-order" in b.flags and "constant source" in b.flags
    assert "constant source" not in bulk(Lattice("square"), Neighbours(k=3)).flags


def test_poisson_rule_is_flagged_not_reciprocal_and_not_translation_invariant():
    K = 0.01
    b = bulk(Lattice("square"), rule=Rule("poisson", K=K))
    assert "not reciprocal" in b.flags and "rigid translation" in b.flags and "site-dependent" in b.flags
    # M0[y, x] = K da_j: largest at the interior sites farthest from the mid-line
    m = build_model(st.probe_case(Lattice("square"), rule=Rule("poisson", K=K), side=12.0))
    inner = st.interior_sites(m)
    assert b.zeroth_order == pytest.approx(K * np.abs(m.da[inner]).max(), rel=1e-12)
    assert b.reciprocity > 0
    # the equilibrium is not invariant under a rigid translation of the setup:
    # pulling the right grip by +d, or the left by -d, differ by more than a translation
    for rule, invariant in ((Rule(), True), (Rule("poisson", K=K), False)):
        d = 0.3
        shifts = []
        for disp in ([[0, 0], [d, 0]], [[-d, 0], [0, 0]]):
            case = Case(name="t", description="t", shape=Rectangle(10, 4), rule=rule, steps=1,
                        leaders=(LeaderRegion("l", Box(xmax=0)), LeaderRegion("r", Box(xmin=10))))
            mm = build_model(case)
            shifts.append(equilibrium(mm, np.array(disp, float)) - mm.reference)
        gap = np.abs(shifts[0] - (shifts[1] + [d, 0])).max()
        assert (gap < 1e-12) if invariant else (gap > 1e-3 * d)


def test_pseudo_energy_stiffness_and_its_finite_row_bias():
    m = build_model(st.probe_case(Lattice("square"), side=12.0))
    pe = st.pseudo_energy_stiffness(m)
    assert pe == pytest.approx({"C11": 4.0, "C22": 4.0, "C12": 0.0, "C66": 0.0, "C16": 0.0, "C26": 0.0}, abs=1e-12)
    # total PE1 of an affine eps_xx on a W x H body: 1/2 C11 eps^2 W H (1 + a/W)(1 + a/H)
    W, H, eps = 10.0, 6.0, 1e-3
    case = Case(name="t", description="t", shape=Rectangle(W, H), steps=1, leaders=(LeaderRegion("l", Box(xmax=0)),))
    mm = build_model(case)
    x = mm.reference * [1 + eps, 1.0]
    total = total_pe1(pe1(mm, x), mm.kind)
    assert total == pytest.approx(0.5 * 4.0 * eps**2 * W * H * (1 + 1 / W) * (1 + 1 / H), rel=1e-10)
    # hexagonal: PE1 is a central-force (Cauchy) solid, lambda = mu (2D ratio 1/3), unlike the rule's -1
    hx = st.pseudo_energy_stiffness(build_model(st.probe_case(Lattice("hexagonal"), side=12.0)))
    assert hx["C11"] == pytest.approx(9 / math.sqrt(3)) and hx["C12"] == pytest.approx(hx["C11"] / 3)
    assert hx["C66"] == pytest.approx(hx["C11"] / 3)


def reproduction_error(model, field) -> float:
    """How well the rule's equilibrium reproduces a given field.

    The field (a function of reference points (M, 2) -> (M, 2)) is imposed
    on every body site whose stencil reaches beyond the followers (the
    leaders, and the sites next to the frame or a leader); the rule's
    equilibrium is solved for the rest. Returns the largest error there
    over the field's largest value. For a field that solves the nearest
    Navier problem of a rule at elastic distance 0 this is the lattice's
    truncation error: O((a / L)^2) for a centrosymmetric stencil.
    """
    A, c = st.stacked_operator(model)
    n, N = model.n_body, model.n_sites
    ref = np.asarray(model.reference, dtype=float)
    inner = np.zeros(n, dtype=bool)
    inner[st.interior_sites(model)] = True
    exact = np.asarray(field(ref), dtype=float)
    u = np.concatenate([exact[:, 0], exact[:, 1]])
    body_rows = np.concatenate([np.arange(n), N + np.arange(n)])
    free = np.concatenate([inner, inner])
    unk = body_rows[free]
    known = np.setdiff1d(np.arange(2 * N), unk)
    Ar = A.tocsr()
    rows = np.flatnonzero(free)  # rows of A of the free unknowns
    Aff = Ar[rows][:, unk]
    rhs = Ar[rows][:, known] @ u[known] + c[rows]
    sol = spla.spsolve((sp.identity(len(unk), format="csc") - Aff).tocsc(), rhs)
    return float(np.abs(sol - u[unk]).max() / np.abs(exact).max())


def _harmonic(L):
    def f(p):
        X, Y = p[:, 0] / L, p[:, 1] / L
        return np.stack([np.exp(X) * np.sin(Y), np.cosh(Y) * np.cos(X)], axis=1)
    return f


@pytest.mark.parametrize("lattice, sides, order", [("square", (16.0, 32.0, 64.0), 2.0), ("hexagonal", (16.0, 32.0, 64.0), 4.0)])
def test_navier_solution_is_reproduced_at_second_order(lattice, sides, order):
    # at elastic distance 0 with lambda = -mu the Navier operator is mu times
    # the Laplacian per component: a harmonic field solves it. The square
    # stencil's truncation, a^2/12 (u_xxxx + u_yyyy), is O(a^2); the
    # hexagonal one's, a^2/16 Laplacian^2 u + O(a^4), vanishes on harmonic
    # fields, so there the order is 4.
    errs = [reproduction_error(build_model(st.probe_case(Lattice(lattice), side=L)), _harmonic(L)) for L in sides]
    orders = np.log2(np.array(errs[:-1]) / errs[1:])
    assert orders[-1] == pytest.approx(order, abs=0.25), (errs, orders)
    assert orders[-1] > orders[0] - 0.05  # approaching the order from the pre-asymptotic side


def test_pseudo_energy_stiffness_of_the_oblique_lattice_is_its_bond_sum():
    """C^PE_ijlm = 2 / A sum over the six nearest bonds e of e_i e_j e_l e_m / |e|^2
    (A the cell area): on the oblique lattice no component vanishes by symmetry."""
    a, b, t = 1.0, 1.2, math.radians(75.0)
    a1, a2 = np.array([a, 0.0]), b * np.array([math.cos(t), math.sin(t)])
    bonds = np.array([a1, -a1, a2, -a2, a2 - a1, a1 - a2])
    T = 2.0 / (a * b * math.sin(t)) * np.einsum("k,ki,kj,kl,km->ijlm", 1.0 / np.sum(bonds**2, axis=1),
                                                bonds, bonds, bonds, bonds)
    want = {"C11": T[0, 0, 0, 0], "C22": T[1, 1, 1, 1], "C12": T[0, 0, 1, 1], "C66": T[0, 1, 0, 1],
            "C16": T[0, 0, 0, 1], "C26": T[1, 1, 0, 1]}
    assert min(abs(v) for v in want.values()) > 0.05
    got = st.pseudo_energy_stiffness(build_model(st.probe_case(Lattice("oblique", a=a, b=b, angle=75.0), side=12.0)))
    assert got == pytest.approx(want, rel=1e-12)
