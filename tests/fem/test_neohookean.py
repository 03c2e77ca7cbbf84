"""Compressible neo-Hookean: consistency, exact homogeneous states, Newton."""

import numpy as np
import pytest
from scipy.optimize import brentq

from pbd_vs_fem.fem import linear as lin
from pbd_vs_fem.fem import neohookean as nh
from pbd_vs_fem.fem import solve_case
from pbd_vs_fem.fem.assembly import make_space
from pbd_vs_fem.fem.material import lame_parameters, neo_hookean_constants

from fem_cases import distorted_square, rectangle_case


@pytest.mark.parametrize("condense", [False, True])
def test_stress_and_tangent_are_derivatives(condense):
    rng = np.random.default_rng(0)
    H = 0.3 * rng.normal(size=(2, 2, 7))
    mat = nh.NeoHookean(0.8, 0.5, condense)
    W, P, A, _ = nh.response(mat, H)
    e = 1e-6
    for k in range(2):
        for L in range(2):
            d = np.zeros((2, 2, 1))
            d[k, L] = e
            Wp, Pp, _, _ = nh.response(mat, H + d)
            Wm, Pm, _, _ = nh.response(mat, H - d)
            assert np.allclose((Wp - Wm) / (2 * e), P[k, L], atol=1e-8)
            assert np.allclose((Pp - Pm) / (2 * e), A[:, :, k, L], atol=1e-7)


def test_small_strain_stress_has_no_cancellation():
    H = 1e-9 * np.array([[1.0, 0.3], [-0.2, 0.5]])[:, :, None]
    for c in (False, True):
        mat = nh.NeoHookean(0.8, 0.5, c)
        P = nh.response(mat, H)[1][..., 0]
        A = nh.response(mat, np.zeros((2, 2, 1)))[2][..., 0]
        assert np.allclose(P, np.einsum("ijkl,kl->ij", A, H[..., 0]), rtol=1e-7, atol=0)


def test_plane_stress_stretch_zeroes_out_of_plane_stress():
    lam, mu = 1.3, 0.7
    J2 = np.array([0.3, 0.9, 1.0, 2.0, 9.0])
    l3 = np.exp(nh.out_of_plane_stretch(np.log(J2), lam, mu))
    assert np.allclose(mu * (l3**2 - 1) + lam * np.log(J2 * l3), 0, atol=1e-13)
    assert l3[2] == 1.0


@pytest.mark.parametrize("plane", ["stress", "strain"])
def test_tangent_at_identity_is_linear_elasticity(plane):
    from pbd_vs_fem.fem.material import lame_parameters

    lam, mu, c = neo_hookean_constants(1.0, 0.3, plane)
    A = nh.response(nh.NeoHookean(lam, mu, c), np.zeros((2, 2, 1)))[2][..., 0]
    l2, m2 = lame_parameters(1.0, 0.3, plane)
    I = np.eye(2)
    C = l2 * np.einsum("ij,kl->ijkl", I, I) + m2 * (np.einsum("ik,jl->ijkl", I, I) + np.einsum("il,jk->ijkl", I, I))
    assert np.allclose(A, C, atol=1e-14)


def _roller_stretch(plane, stretch, nu=0.3, E=2.0, order=2):
    """Unit square stretched to `stretch` in x with roller ends (x = 0 and
    x = 1 move only along x, y = 0 only along x)."""
    m = distorted_square(3, amplitude=0.2, seed=1)
    space = make_space(m, order, intorder=4)
    vb = space.vector
    left = vb.get_dofs(lambda x: np.isclose(x[0], 0)).all(["u^1"])
    right = vb.get_dofs(lambda x: np.isclose(x[0], 1)).all(["u^1"])
    bottom = vb.get_dofs(lambda x: np.isclose(x[1], 0)).all(["u^2"])
    fixed = np.unique(np.concatenate([left, right, bottom]))
    values = np.where(np.isin(fixed, right), stretch - 1.0, 0.0)
    lam, mu, c = neo_hookean_constants(E, nu, plane)
    mat = nh.NeoHookean(lam, mu, c)
    res = nh.solve(space, mat, fixed, values)
    F = np.eye(2).reshape(2, 2, 1, 1) + space.gradient(res.u)
    _, P, _, _ = nh.response(mat, F - np.eye(2).reshape(2, 2, 1, 1), tangent=False)
    from pbd_vs_fem.fem.problem import _internal

    r = _internal(space, P)
    return res, F, r[right].sum(), lam, mu


@pytest.mark.parametrize("plane", ["stress", "strain"])
def test_uniaxial_stretch_matches_analytic(plane):
    stretch = 1.8
    res, F, reaction, lam, mu = _roller_stretch(plane, stretch)
    # lateral stretch l2 from P22 = 0; in plane stress l3 = l2 by symmetry
    power = 2 if plane == "stress" else 1
    g = lambda l2: mu * l2**2 + lam * np.log(stretch * l2**power) - mu  # noqa: E731
    l2 = brentq(g, 1e-3, 1.0)
    J = stretch * l2**power
    P11 = mu * stretch + (lam * np.log(J) - mu) / stretch
    assert np.allclose(F[0, 0], stretch, atol=1e-9)
    assert np.allclose(F[1, 1], l2, atol=1e-9)
    assert np.allclose(F[0, 1], 0, atol=1e-9) and np.allclose(F[1, 0], 0, atol=1e-9)
    assert reaction == pytest.approx(P11 * 1.0, rel=1e-9)  # height 1
    assert len(res.history) >= 2  # it needed load steps


@pytest.mark.parametrize("plane", ["stress", "strain"])
def test_dead_traction_gives_analytic_nominal_stress(plane):
    """Rollers on x = 0 and y = 0, nominal traction T on x = 1: P11 = T, P22 = 0."""
    from pbd_vs_fem.fem.assembly import traction

    T = 0.4
    m = distorted_square(3, amplitude=0.2, seed=4)
    space = make_space(m, 2, intorder=4)
    vb = space.vector
    left = vb.get_dofs(lambda x: np.isclose(x[0], 0)).all(["u^1"])
    bottom = vb.get_dofs(lambda x: np.isclose(x[1], 0)).all(["u^2"])
    fixed = np.union1d(left, bottom)
    f = traction(space, m.facets_satisfying(lambda x: np.isclose(x[0], 1)), (T, 0.0))
    lam, mu, c = neo_hookean_constants(1.0, 0.3, plane)
    mat = nh.NeoHookean(lam, mu, c)
    res = nh.solve(space, mat, fixed, np.zeros(len(fixed)), f)
    H = space.gradient(res.u)
    _, P, _, _ = nh.response(mat, H, tangent=False)
    assert np.allclose(P[0, 0], T, atol=1e-9) and np.allclose(P[1, 1], 0, atol=1e-9)
    assert np.allclose(P[0, 1], 0, atol=1e-9) and np.allclose(P[1, 0], 0, atol=1e-9)
    assert np.all(H[0, 0] > 0.2)  # a finite stretch, not a small-strain check


def test_newton_converges_quadratically():
    res, *_ = _roller_stretch("stress", 1.8)
    checked = 0
    for r in res.history:
        r = np.asarray(r)
        floor = 1e-11 * r[0]
        for k in range(1, len(r) - 1):
            if r[k + 1] > floor and r[k] < 0.1 * r[k - 1]:
                # convergence order estimated from three successive residuals
                p = np.log(r[k + 1] / r[k]) / np.log(r[k] / r[k - 1])
                assert p > 1.7
                checked += 1
    assert checked >= 1


def test_rigid_rotation_has_zero_energy():
    m = distorted_square(4, amplitude=0.2, seed=2)
    space = make_space(m, 2, intorder=4)
    th = np.radians(60)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    x = space.doflocs
    rot = (x @ (R - np.eye(2)).T)[np.arange(len(x)), np.arange(len(x)) % 2]
    fixed = space.vector.get_dofs().all()
    lam, mu, c = neo_hookean_constants(1.0, 0.3, "stress")
    mat = nh.NeoHookean(lam, mu, c)
    res = nh.solve(space, mat, fixed, rot[fixed])
    assert np.max(np.abs(res.u - rot)) < 1e-10
    W = nh.energy_density(mat, space, res.u)
    assert abs(np.sum(W * space.dx)) < 1e-12
    # the linear model, by contrast, stores energy in the same rotation: its
    # strain is sym(R - I) = (cos th - 1) I, of energy density
    # E (cos th - 1)^2 / (1 - nu) in plane stress (E = 1, nu = 0.3)
    lam_l, mu_l = lame_parameters(1.0, 0.3, "stress")
    W_lin = np.sum(lin.energy_density(lin.strain(space, rot), lam_l, mu_l) * space.dx)
    area = np.sum(space.dx)
    assert W_lin == pytest.approx((np.cos(th) - 1.0) ** 2 / (1 - 0.3) * area, rel=1e-10)


@pytest.mark.parametrize("plane", ["stress", "strain"])
def test_small_strain_limit_is_linear(plane):
    case = rectangle_case()
    d = 1e-7 * np.array([[0.0, 0.0], [2.0, 1.0]])
    a = solve_case(case.with_fem(model="linear", plane=plane, nu=0.3, h=2.0, order=2), leader_displacements=d)
    b = solve_case(case.with_fem(model="neo-hookean", plane=plane, nu=0.3, h=2.0, order=2), leader_displacements=d)
    assert np.linalg.norm(a.u - b.u) <= 1e-6 * np.linalg.norm(a.u)
    assert b.strain_energy == pytest.approx(a.strain_energy, rel=1e-6)
    for name in a.reactions:
        assert np.allclose(b.reactions[name], a.reactions[name], rtol=1e-6, atol=1e-6 * np.abs(a.reactions[name]).max())


def test_unreachable_load_raises_with_fraction():
    case = rectangle_case()
    # pushing the right grip through the held one must invert elements
    d = np.array([[0.0, 0.0], [-25.0, 0.0]])
    with pytest.raises(nh.LoadError, match=r"reached load fraction 0\.\d+"):
        solve_case(case.with_fem(model="neo-hookean", h=2.5, order=1), leader_displacements=d)


def test_astm_reaches_paper_stretch(astm):
    sol = solve_case(astm.with_fem(model="neo-hookean", order=1, h=3.0))
    assert sol.load_fractions[-1] == 1.0
    assert np.allclose(sol.u[sol.fixed_dofs[sol.fixed_dofs % 2 == 0]].max(), 375.0)
    Fr = sol.reactions["right"][0]
    assert Fr > 0 and sol.reactions["left"][0] == pytest.approx(-Fr, rel=1e-8)
    assert sol.strain_energy > 0
    # the neo-Hookean bar is softer than the linear one at a stretch of ~3
    lin = solve_case(astm.with_fem(model="linear", order=1, h=3.0))
    assert Fr < lin.reactions["right"][0]


def test_a_warm_start_from_another_nu_gives_the_cold_solution_in_fewer_iterations():
    case = rectangle_case().with_fem(model="neo-hookean", h=2.5, order=1)
    d = case.leader_displacements(case.steps)
    first = solve_case(case.with_fem(nu=0.3), leader_displacements=d)
    cold = solve_case(case.with_fem(nu=0.1), leader_displacements=d)
    warm = solve_case(case.with_fem(nu=0.1), leader_displacements=d, start=first)
    np.testing.assert_allclose(warm.u, cold.u, rtol=0, atol=1e-8 * np.abs(cold.u).max())
    assert warm.strain_energy == pytest.approx(cold.strain_energy, rel=1e-8)
    assert sum(map(len, warm.newton_history)) < sum(map(len, cold.newton_history))
    # and from a smaller load of the same nu
    half = solve_case(case, leader_displacements=0.5 * d)
    again = solve_case(case, leader_displacements=d, start=half)
    ref = solve_case(case, leader_displacements=d)
    np.testing.assert_allclose(again.u, ref.u, rtol=0, atol=1e-8 * np.abs(ref.u).max())


def test_a_start_on_another_mesh_is_refused():
    case = rectangle_case().with_fem(model="neo-hookean", h=2.5, order=1)
    other = solve_case(case.with_fem(h=3.0))
    with pytest.raises(ValueError, match="start must be a solution on this case's mesh"):
        solve_case(case, start=other)


def test_the_tangent_solver_analyses_one_pattern_once():
    from pbd_vs_fem.fem.solvers import pardiso_available

    if not pardiso_available():
        pytest.skip("PARDISO (the [fast] extra) is not installed: every tangent is factorised afresh")
    space = make_space(distorted_square(6), 1)
    K = lin.stiffness(space, *lame_parameters(1.0, 0.3))
    free = np.arange(6, space.n_dofs)
    A = K[free][:, free].tocsr()
    ts = nh.TangentSolver("pardiso")
    b = np.ones(len(free))
    x1 = ts.solve(A, b)
    x2 = ts.solve((2.0 * A).tocsr(), b)
    assert ts.analyses == 1
    np.testing.assert_allclose(x2, 0.5 * x1, rtol=1e-10)
    np.testing.assert_allclose(A @ x1, b, atol=1e-10)


def test_a_start_on_the_same_mesh_rebuilt_is_accepted():
    from pbd_vs_fem.fem import problem as P
    from pbd_vs_fem.fem.mesh import _mesh_cached

    case = rectangle_case().with_fem(model="neo-hookean", h=2.5, order=1)
    first = solve_case(case)
    P._setup_cached.cache_clear()
    _mesh_cached.cache_clear()
    again = solve_case(case.with_fem(nu=0.2), start=first)  # a new mesh object of the same mesh
    assert again.mesh is not first.mesh and again.load_fractions[-1] == 1.0
    with pytest.raises(ValueError, match="start must be a solution on this case's mesh"):
        solve_case(case.with_fem(order=2), start=first)  # the same mesh, another order
