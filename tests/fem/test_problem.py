"""Solving cases: Dirichlet data from leader regions, outputs, parameters."""

import numpy as np
import pytest

from pbd_vs_fem.fem import FEMSolution, LinearCaseSolver, solve_case

from fem_cases import rectangle_case


def _expected_fixed(sol, case):
    loc = sol.basis.doflocs.T
    owner = np.full(sol.n_dofs, -1)
    for k, r in enumerate(case.leaders):
        owner[(owner < 0) & r.region.contains(loc)] = k
    return owner


@pytest.mark.parametrize("order", [1, 2])
def test_astm_constrained_dofs_get_exactly_the_grip_displacement(astm, order):
    sol = solve_case(astm.with_fem(model="linear", order=order, h=3.0))
    assert isinstance(sol, FEMSolution) and sol.n_dofs == len(sol.u)
    owner = _expected_fixed(sol, astm)
    assert np.array_equal(np.flatnonzero(owner >= 0), sol.fixed_dofs)
    d = astm.leader_displacements(astm.steps)
    assert np.allclose(d, [[0, 0], [375, 0]])
    fixed = sol.fixed_dofs
    assert np.array_equal(sol.u[fixed], d[owner[fixed], fixed % 2])
    # grips balance each other; the pulled one is pulled
    assert sol.reactions["right"][0] > 0
    assert np.allclose(sol.reactions["left"] + sol.reactions["right"], 0, atol=1e-8 * sol.reactions["right"][0])
    # the free part moves between the grips
    free = np.setdiff1d(np.arange(sol.n_dofs), fixed)
    ux = sol.u[free[free % 2 == 0]]
    assert ux.min() > -1e-9 and ux.max() < 375 + 1e-9


def test_rectangle_leader_boxes_and_p2_edge_dofs(rect):
    sol = solve_case(rect.with_fem(order=2, h=1.0))
    owner = _expected_fixed(sol, rect)
    fixed = sol.fixed_dofs
    assert np.array_equal(np.flatnonzero(owner >= 0), fixed)
    d = rect.leader_displacements(rect.steps)
    assert np.allclose(d[1], [2.0, 1.0])
    assert np.array_equal(sol.u[fixed], d[owner[fixed], fixed % 2])
    n_vertex_dofs = 2 * sol.mesh.nvertices
    assert np.any(fixed >= n_vertex_dofs)  # edge-midpoint DOFs are constrained too
    # the right box covers only part of the right edge: the rest is free
    loc = sol.basis.doflocs.T
    right_edge = np.isclose(loc[:, 0], 20.0)
    assert np.any(right_edge & (owner < 0)) and np.any(right_edge & (owner == 1))


def test_default_load_is_the_last_step(rect):
    a = solve_case(rect.with_fem(h=2.0))
    b = solve_case(rect.with_fem(h=2.0), leader_displacements=rect.leader_displacements(rect.steps))
    c = solve_case(rect.with_fem(h=2.0), leader_displacements=rect.leader_displacements(5))
    assert np.array_equal(a.u, b.u)
    assert np.allclose(c.u, 0.5 * a.u)  # linear: half the load, half the field


@pytest.mark.parametrize("model", ["linear", "neo-hookean"])
def test_displacement_independent_of_E(rect, model):
    a = solve_case(rect.with_fem(model=model, h=2.0, order=1), E=1.0)
    b = solve_case(rect.with_fem(model=model, h=2.0, order=1), E=7.0)
    assert np.allclose(a.u, b.u, rtol=0, atol=1e-9 * np.abs(a.u).max())
    assert b.strain_energy == pytest.approx(7 * a.strain_energy, rel=1e-8)
    assert np.allclose(b.reactions["right"], 7 * a.reactions["right"], rtol=1e-8)


def test_every_setting_changes_the_result(rect):
    base = dict(model="linear", nu=0.3, order=2, h=2.0, plane="stress")
    ref = solve_case(rect.with_fem(**base))
    changes = dict(model="neo-hookean", nu=0.1, order=1, h=1.5, plane="strain")
    for key, value in changes.items():
        other = solve_case(rect.with_fem(**{**base, key: value}))
        pts = np.array([[10.0, 5.0], [15.0, 9.0]])
        assert not np.allclose(other.displacement_at(pts), ref.displacement_at(pts), rtol=1e-6, atol=0), key
        assert getattr(other, key) == value


def test_linear_case_solver_matches_solve_case(rect):
    solver = LinearCaseSolver(rect.with_fem(nu=0.25, order=2, h=2.0, plane="strain"))
    for step in (3, 10):
        d = rect.leader_displacements(step)
        a = solver.solve(d)
        b = solve_case(rect.with_fem(model="linear", nu=0.25, order=2, h=2.0, plane="strain"), leader_displacements=d)
        assert np.allclose(a.u, b.u, atol=1e-10)
        assert a.strain_energy == pytest.approx(b.strain_energy, rel=1e-9)
        for name in b.reactions:
            assert np.allclose(a.reactions[name], b.reactions[name], atol=1e-9)
    other_nu = LinearCaseSolver(rect.with_fem(nu=0.45, order=2, h=2.0, plane="strain")).solve(d)
    assert not np.allclose(other_nu.u, a.u)
    assert np.array_equal(solver.solve(np.zeros((2, 2))).u, np.zeros(solver.n_dofs))


def test_displacement_at_and_outside_policy(astm):
    sol = solve_case(astm.with_fem(h=3.0, order=2))
    pts = np.array([[0.0, 0.0], [astm.shape.dim("L0"), 15.0]])
    assert np.allclose(sol.displacement_at(pts), [[0, 0], [375, 0]], atol=1e-9)
    with pytest.raises(ValueError, match="1 of 2 points lie outside the body"):
        sol.displacement_at(np.array([[130.0, 15.0], [130.0, 29.0]]))
    snapped = sol.displacement_at(np.array([[130.0, 29.0]]), outside="nearest")
    assert np.all(np.isfinite(snapped))


def test_stress_and_energy_density_projections(astm):
    sol = solve_case(astm.with_fem(h=2.0, order=2))
    s = sol.stress_at_nodes()
    w = sol.strain_energy_density()
    assert s.shape == (sol.mesh.nvertices, 3) and w.shape == (sol.mesh.nvertices,)
    # at the centre of the gauge the bar is in uniaxial tension F / W
    x = sol.mesh.p
    centre = np.argmin(np.hypot(x[0] - 0.5 * astm.shape.dim("L0"), x[1] - 15.0))
    sxx = sol.reactions["right"][0] / astm.shape.dim("W")
    assert s[centre, 0] == pytest.approx(sxx, rel=0.02)
    assert abs(s[centre, 1]) < 0.02 * sxx
    # an L2 projection onto P1 keeps the integral: total energy recovered
    import skfem

    b1 = skfem.Basis(sol.mesh, skfem.ElementTriP1())
    ones = skfem.asm(skfem.LinearForm(lambda v, _: v), b1)
    assert ones @ w == pytest.approx(sol.strain_energy, rel=1e-8)


@pytest.mark.parametrize("settings, match", [
    (dict(model="hyperelastic"), "accepted: linear, neo-hookean"),
    (dict(nu=1.0), r"fem.nu must be in \(-1, 1\), got 1\.0"),
    (dict(nu=0.6, plane="strain"), r"accepted for plane strain: fem.nu in \(-1, 0\.5\)"),
    (dict(plane="membrane"), "accepted: stress, strain"),
    (dict(order=3), "order must be 1 or 2, got 3"),
    (dict(h=-1.0), "fem.h must be a positive number, got -1.0"),
])
def test_bad_setting_is_refused_by_the_schema_before_any_solve(rect, settings, match):
    with pytest.raises(ValueError, match=match):
        rect.with_fem(**settings)


@pytest.mark.parametrize("kwargs, match", [
    (dict(leader_displacements=np.zeros(2)), r"shape \(2, 2\) for 2 leader regions, got \(2,\)"),
    (dict(leader_displacements=np.full((2, 2), np.nan)), "finite"),
    (dict(method="cholmod"), "accepted: auto, direct, amg"),
])
def test_bad_solve_argument_raises_clear_value_error(rect, kwargs, match):
    with pytest.raises(ValueError, match=match):
        solve_case(rect.with_fem(h=2.0), **kwargs)


def test_every_fem_model_of_the_schema_has_a_solve():
    from pbd_vs_fem.case import FEM_MODELS
    from pbd_vs_fem.fem import problem

    assert set(problem._MODEL_SOLVES) == set(FEM_MODELS)


def test_region_outside_the_shape_is_an_error():
    from dataclasses import replace

    from pbd_vs_fem.case import LeaderRegion
    from pbd_vs_fem.geometry import Box

    case = rectangle_case()
    bad = replace(case, leaders=(case.leaders[0], LeaderRegion("away", Box(xmin=30.0))))
    with pytest.raises(ValueError, match="leader region 'away'.*contains no mesh DOF"):
        solve_case(bad.with_fem(h=2.0))


def test_plane_stress_above_half_is_plane_strain_with_nu_over_one_plus_nu(rect):
    nu = 0.7
    a = solve_case(rect.with_fem(nu=nu, plane="stress", h=2.0))
    b = solve_case(rect.with_fem(nu=nu / (1 + nu), plane="strain", h=2.0))
    assert np.allclose(a.u, b.u, atol=1e-10 * np.abs(a.u).max())


def test_amg_path_agrees_with_direct(astm):
    a = solve_case(astm.with_fem(h=3.0, order=2), method="direct")
    b = solve_case(astm.with_fem(h=3.0, order=2), method="amg")
    assert np.allclose(a.u, b.u, atol=1e-6 * 375)
    s = LinearCaseSolver(astm.with_fem(nu=0.3, order=2, h=3.0), method="amg")
    assert s.method == "amg"
    assert np.allclose(s.solve(astm.leader_displacements(150)).u, a.u, atol=1e-6 * 375)


def test_amg_hierarchy_is_reused_across_poisson_ratios(astm):
    """A nu fit on the AMG path builds one hierarchy; every other nu is CG
    preconditioned by it and still agrees with a direct solve at that nu."""
    from pbd_vs_fem.fem import problem as P

    P._family.cache_clear()
    d = astm.leader_displacements(150)
    first = LinearCaseSolver(astm.with_fem(nu=0.3, order=1, h=3.0), method="amg")
    fam = P._family(first._setup, "amg")
    for nu in (0.1, -0.4, 0.45):
        s = LinearCaseSolver(astm.with_fem(nu=nu, order=1, h=3.0), method="amg")
        ref = solve_case(astm.with_fem(nu=nu, order=1, h=3.0), method="direct", leader_displacements=d)
        assert np.allclose(s.solve(d).u, ref.u, atol=1e-6 * 375)
        assert s.solve(d).strain_energy == pytest.approx(ref.strain_energy, rel=1e-7)
    assert fam.solves == 4 and fam.hierarchies == 1


def test_with_matrix_is_for_amg_only(rect):
    from pbd_vs_fem.fem.solvers import Factorised

    import scipy.sparse as sp
    with pytest.raises(ValueError, match="with_matrix needs the 'amg' method"):
        Factorised(sp.identity(3, format="csr"), "direct").with_matrix(sp.identity(3, format="csr"))


def test_one_material_stiffness_equals_the_parts_combined(astm):
    from pbd_vs_fem.fem.assembly import make_space
    from pbd_vs_fem.fem.linear import stiffness, stiffness_parts
    from pbd_vs_fem.fem.mesh import mesh_shape

    for order in (1, 2):
        space = make_space(mesh_shape(astm.shape, 4.0).mesh, order)
        a = stiffness(space, 0.7, 0.3)
        b = stiffness_parts(space).combine(0.7, 0.3)
        assert np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)
        assert np.allclose(a.data, b.data, rtol=1e-13, atol=1e-13 * np.abs(b.data).max())


def test_direct_family_orders_once_and_solves_as_a_fresh_factorisation(astm):
    """The direct path of a nu fit finds the fill-reducing order once; every
    later material factorised in that order solves as SuperLU does afresh."""
    from pbd_vs_fem.fem import problem as P
    from pbd_vs_fem.fem.material import lame_parameters
    from pbd_vs_fem.fem.solvers import Factorised

    setup = P._setup(astm.with_fem(h=3.0, order=2))
    fam = P.NuFamily(setup, "direct")
    c = fam.c
    for nu in (0.3, -0.6, 0.0, 0.95):
        lam, mu = lame_parameters(1.0, nu, "stress")
        X = fam.unit_solutions(lam, mu)
        ref = Factorised(c.Kff(lam, mu), "direct").solve(c.rhs_of(lam, mu))
        assert np.abs(X - ref).max() <= 1e-11 * np.abs(ref).max()
        assert np.abs(c.Kff(lam, mu) @ X - c.rhs_of(lam, mu)).max() <= 1e-10 * np.abs(c.rhs_of(lam, mu)).max()
    assert fam._ordered.orderings == 1 and fam._ordered._q is not None


def test_ordered_family_needs_one_pattern():
    import scipy.sparse as sp

    from pbd_vs_fem.fem.solvers import OrderedFamily

    with pytest.raises(ValueError, match="one sparsity pattern"):
        OrderedFamily(sp.identity(3, format="csr"), sp.csr_matrix(np.ones((3, 3))))
