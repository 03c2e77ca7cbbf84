"""P1 elasticity assembled straight into the condensed system (numba)
against the vectorised assembler and the full-matrix slicing."""

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

pytest.importorskip("numba", reason="the fused P1 kernels are the [fast] extra's (numba)")

from pbd_vs_fem.fem import linear as lin
from pbd_vs_fem.fem import problem as P
from pbd_vs_fem.fem import solvers as S
from pbd_vs_fem.fem.assembly import make_space
from pbd_vs_fem.fem.mesh import mesh_shape


@pytest.fixture
def space(astm):
    return make_space(mesh_shape(astm.shape, 3.0).mesh, 1)


def test_condensed_system_equals_the_sliced_stiffness(space):
    lam, mu = 0.7, 0.3
    n = space.n_dofs
    rng = np.random.default_rng(3)
    fixed = np.sort(rng.choice(n, n // 5, replace=False))  # x alone, y alone and both held somewhere
    values = rng.normal(size=len(fixed))
    c = lin.condensed_p1(space.mesh, lam, mu, fixed, values)
    K = lin.stiffness(space, lam, mu)
    free = np.setdiff1d(np.arange(n), fixed)
    U = sp.triu(K[free][:, free], format="csr")
    U.sort_indices()
    assert np.array_equal(c.free, free)
    assert np.array_equal(c.upper.indptr, U.indptr) and np.array_equal(c.upper.indices, U.indices)
    assert np.abs(c.upper.data - U.data).max() <= 1e-13 * np.abs(U.data).max()
    b = -(K[free][:, fixed] @ values)
    assert np.abs(c.rhs - b).max() <= 1e-13 * np.abs(b).max()


def test_internal_forces_are_k_u_and_vanish_for_rigid_motions(space):
    lam, mu = 0.7, 0.3
    K = lin.stiffness(space, lam, mu)
    u = np.random.default_rng(4).normal(size=space.n_dofs)
    f = lin.internal_forces_p1(space.mesh, lam, mu, u)
    assert np.abs(f - K @ u).max() <= 1e-12 * np.abs(K @ u).max()
    B = S.rigid_body_modes(space.doflocs)
    for k in range(3):
        assert np.abs(lin.internal_forces_p1(space.mesh, lam, mu, B[:, k])).max() <= 1e-12 * np.abs(K.data).max()


@pytest.mark.parametrize("method", ["direct", "amg", "pardiso"])
def test_solve_case_on_the_fused_path_is_the_assembled_solution(astm, method, monkeypatch):
    if method == "pardiso" and not S.pardiso_available():
        pytest.skip("MKL PARDISO (pypardiso) not installed")
    calls = []
    real = lin.condensed_p1
    monkeypatch.setattr(lin, "condensed_p1", lambda *a: calls.append(1) or real(*a))
    roller = dataclasses.replace(astm, leaders=(astm.leaders[0], dataclasses.replace(astm.leaders[1], constrain="x")))
    for case in (astm, roller):
        ref = P.solve_case(case.with_fem(h=3.0, order=1), method="direct")
        monkeypatch.setattr(lin, "FUSED_MIN_DOFS", 0)
        got = P.solve_case(case.with_fem(h=3.0, order=1), method=method)
        monkeypatch.setattr(lin, "FUSED_MIN_DOFS", 10**12)
        assert len(calls) == (1 if case is astm else 2)  # the fused path ran
        tol = 1e-10 if method != "amg" else 1e-6
        assert np.abs(got.u - ref.u).max() <= tol * np.abs(ref.u).max()
        assert got.strain_energy == pytest.approx(ref.strain_energy, rel=tol)
        for name, r in ref.reactions.items():
            assert np.abs(got.reactions[name] - r).max() <= tol * np.abs(r).max()


def test_symmetric_from_upper_is_the_full_matrix_and_keeps_one_pattern(space):
    n = space.n_dofs
    fixed = np.arange(0, n, 7)
    ups = [lin.condensed_p1(space.mesh, a, b, fixed, np.zeros(len(fixed))).upper for a, b in lin.UNIT_PARTS]
    full = lin.symmetric_from_upper(ups)
    free = np.setdiff1d(np.arange(n), fixed)
    for (a, b), F in zip(lin.UNIT_PARTS, full):
        K = lin.stiffness(space, a, b)[free][:, free]
        assert F.has_sorted_indices and abs(F - K).max() <= 1e-13 * abs(K).max()
        assert abs(F - F.T).max() == 0.0
    assert np.array_equal(full[0].indptr, full[1].indptr) and np.array_equal(full[0].indices, full[1].indices)
    assert S.upper_triangle(ups[0]) is ups[0]  # already an upper triangle: not copied
    with pytest.raises(ValueError, match="one pattern"):
        lin.symmetric_from_upper([ups[0], sp.triu(sp.identity(ups[0].shape[0], format="csr"), format="csr")])


@pytest.mark.parametrize("method", ["direct", "amg", "pardiso"])
def test_linear_case_solver_on_the_fused_path_is_the_assembled_one(astm, method, monkeypatch):
    # the unit solutions, reactions and energies of the nu fit's solver, with
    # the condensed parts assembled by the fused kernels, against slicing
    if method == "pardiso" and not S.pardiso_available():
        pytest.skip("MKL PARDISO (pypardiso) not installed")
    roller = dataclasses.replace(astm, leaders=(astm.leaders[0], dataclasses.replace(astm.leaders[1], constrain="x")))
    d = np.array([[0.0, 0.0], [1.5, 0.0]])
    for case in (astm, roller):
        P._condensed.cache_clear()
        P._family.cache_clear()
        ref = [P.LinearCaseSolver(case.with_fem(h=3.0, order=1, nu=nu), method="direct").solve(d) for nu in (0.3, -0.4)]
        monkeypatch.setattr(lin, "FUSED_MIN_DOFS", 0)
        P._condensed.cache_clear()
        P._family.cache_clear()
        solvers = [P.LinearCaseSolver(case.with_fem(h=3.0, order=1, nu=nu), method=method) for nu in (0.3, -0.4)]
        assert P._condensed(solvers[0]._setup).fused
        got = [s.solve(d) for s in solvers]
        monkeypatch.setattr(lin, "FUSED_MIN_DOFS", 10**12)
        P._condensed.cache_clear()
        P._family.cache_clear()
        tol = 1e-10 if method != "amg" else 1e-6
        for g, r in zip(got, ref):
            assert np.abs(g.u - r.u).max() <= tol * np.abs(r.u).max()
            assert g.strain_energy == pytest.approx(r.strain_energy, rel=tol)
            for name, x in r.reactions.items():
                assert np.abs(g.reactions[name] - x).max() <= tol * np.abs(x).max()
