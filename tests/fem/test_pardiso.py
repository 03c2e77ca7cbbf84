"""The PARDISO path (MKL sparse Cholesky) against SuperLU, the reference."""

import numpy as np
import pytest
import scipy.sparse as sp

from pbd_vs_fem.fast import pardiso as PD
from pbd_vs_fem.fem import solvers as S
from pbd_vs_fem.fem.problem import LinearCaseSolver, solve_case

needs_mkl = pytest.mark.skipif(not S.pardiso_available(), reason="MKL PARDISO (pypardiso) not installed")


def _condensed(astm, h=3.0, order=1):
    from pbd_vs_fem.fem import problem as P

    return P._condensed(P._setup(astm.with_fem(h=h, order=order)))


@needs_mkl
def test_pardiso_solves_as_superlu_on_a_fem_matrix(astm):
    from pbd_vs_fem.fem.material import lame_parameters

    c = _condensed(astm, order=2)
    lam, mu = lame_parameters(1.0, 0.3, "stress")
    K, b = c.Kff(lam, mu), c.rhs_of(lam, mu)
    ref = S.Factorised(K, "direct").solve(b)
    f = S.Factorised(K, "pardiso")
    assert f.method == "pardiso"
    X = f.solve(b)  # several right-hand sides at once
    assert X.shape == b.shape
    assert np.abs(X - ref).max() <= 1e-10 * np.abs(ref).max()
    x1 = f.solve(b[:, 0])  # and one
    assert np.abs(x1 - ref[:, 0]).max() <= 1e-10 * np.abs(ref).max()
    assert np.abs(K @ X - b).max() <= 1e-10 * np.abs(b).max()


@needs_mkl
def test_indefinite_matrix_is_refused_by_cholesky_and_solved_by_the_lu_fallback():
    A = sp.csr_matrix(np.array([[2.0, 0.1, 0.0], [0.1, -1.0, 0.3], [0.0, 0.3, 3.0]]))
    with pytest.raises(S.NotPositiveDefinite):
        S.Pardiso(S.upper_triangle(A))
    f = S.Factorised(A, "auto")
    assert f.method == "direct"
    x = f.solve(np.array([1.0, 2.0, 3.0]))
    assert np.allclose(A @ x, [1.0, 2.0, 3.0], rtol=1e-13)


@needs_mkl
def test_pardiso_takes_the_upper_triangle_only():
    """The lower triangle given to PARDISO is never read: the upper alone
    defines the symmetric matrix."""
    rng = np.random.default_rng(1)
    M = rng.normal(size=(6, 6))
    A = sp.csr_matrix(M @ M.T + 6 * np.eye(6))
    b = rng.normal(size=6)
    x = S.Pardiso(S.upper_triangle(A)).solve(b)
    assert np.allclose(A @ x, b, rtol=1e-12, atol=1e-12)


@needs_mkl
def test_pardiso_holds_the_prescribed_dofs_and_agrees_with_direct(astm):
    a = solve_case(astm.with_fem(h=3.0), method="direct")
    b = solve_case(astm.with_fem(h=3.0), method="pardiso")
    d = astm.leader_displacements(astm.steps)
    s = LinearCaseSolver(astm.with_fem(nu=0.3, h=3.0), method="auto")
    assert s.method == "pardiso"
    from pbd_vs_fem.fem import problem as P

    setup = P._setup(astm.with_fem(h=3.0, order=1))
    want = d[setup.region_of, setup.fixed % 2]
    for sol in (b, s.solve(d)):
        assert np.array_equal(sol.u[setup.fixed], want)  # exactly, not to a tolerance
        assert np.abs(sol.u - a.u).max() <= 1e-10 * np.abs(a.u).max()
    assert b.strain_energy == pytest.approx(a.strain_energy, rel=1e-12)


@needs_mkl
def test_pardiso_family_analyses_once_and_solves_as_a_fresh_superlu(astm):
    """The nu fit's family: one analysis for every material, each solution
    as a fresh SuperLU factorisation gives it; a replaced factorisation
    refuses to solve."""
    from pbd_vs_fem.fem import problem as P
    from pbd_vs_fem.fem.material import lame_parameters

    fam = P.NuFamily(P._setup(astm.with_fem(h=3.0, order=2)), "auto")
    assert fam.method == "pardiso"
    c = fam.c
    for nu in (0.3, -0.6, 0.0, 0.95):
        lam, mu = lame_parameters(1.0, nu, "stress")
        X = fam.unit_solutions(lam, mu)
        ref = S.Factorised(c.Kff(lam, mu), "direct").solve(c.rhs_of(lam, mu))
        assert np.abs(X - ref).max() <= 1e-10 * np.abs(ref).max()
    assert isinstance(fam._ordered, S.PardisoFamily) and fam._ordered.orderings == 1
    first = fam._ordered.factorise(1.0, 1.0)
    fam._ordered.factorise(2.0, 1.0)
    with pytest.raises(RuntimeError, match="replaced"):
        first.solve(np.ones(len(c.free)))


@needs_mkl
def test_pardiso_family_needs_one_pattern_and_refactorise_the_pattern_size():
    with pytest.raises(ValueError, match="one sparsity pattern"):
        S.PardisoFamily(sp.identity(3, format="csr"), sp.csr_matrix(np.ones((3, 3))))
    p = S.Pardiso(S.upper_triangle(sp.identity(3, format="csr")))
    with pytest.raises(ValueError, match="needs 3 values"):
        p.refactorise(np.ones(4))


def test_auto_without_mkl_is_superlu_then_amg(monkeypatch):
    monkeypatch.setattr(PD, "_MKL", [None, None])
    assert not S.pardiso_available()
    assert S.resolve_method("auto", S.DIRECT_LIMIT) == "direct"
    assert S.resolve_method("auto", S.DIRECT_LIMIT + 1) == "amg"
    assert S.resolve_method("amg", 10) == "amg"
    with pytest.raises(ValueError, match=r"pip install \"\.\[fast\]\" \(pypardiso"):
        S.Factorised(sp.identity(3, format="csr"), "pardiso")
    with pytest.raises(ValueError, match="unknown solver 'cholmod'; accepted: auto, direct, amg, pardiso"):
        S.resolve_method("cholmod", 3)


def test_thread_count_one_when_small_every_core_when_large_never_the_load(monkeypatch):
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    monkeypatch.setattr(PD.os, "cpu_count", lambda: 4)
    for load in (0.0, 3.2, 9.0):  # the load never changes the count (nor, so, the bits)
        monkeypatch.setattr(PD.os, "getloadavg", lambda load=load: (load, load, load), raising=False)
        assert PD.pardiso_threads(PD.PARDISO_THREADS_MIN - 1) == 1
        assert PD.pardiso_threads(PD.PARDISO_THREADS_MIN) == 4
        assert PD.pardiso_threads(10**6) == 4
    monkeypatch.setenv("MKL_NUM_THREADS", "3")
    assert PD.pardiso_threads(10) is None and PD.pardiso_threads(10**6) is None


@needs_mkl
def test_each_call_sets_the_thread_count_for_itself_and_restores_it(monkeypatch):
    """Every PARDISO call asks MKL for its thread count for this thread only
    and gives the global setting back (0) after it; none where
    MKL_NUM_THREADS is set."""
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    real = PD._MKL[1]
    asked = []
    monkeypatch.setattr(PD, "_MKL", [PD._MKL[0], lambda n: asked.append(n) or real(n)])
    A = sp.csr_matrix(np.array([[4.0, 1.0], [1.0, 3.0]]))
    x = S.Pardiso(S.upper_triangle(A)).solve(np.array([1.0, 2.0]))
    assert np.allclose(A @ x, [1.0, 2.0], rtol=1e-14)
    assert asked == [1, 0] * 4  # analysis, factorisation, solve, release (the object is gone)
    monkeypatch.setenv("MKL_NUM_THREADS", "2")
    asked.clear()
    S.Pardiso(S.upper_triangle(A))
    assert asked == []


@needs_mkl
def test_two_threads_give_the_same_bits_from_repeat_to_repeat(monkeypatch):
    """Conditional numerical reproducibility (iparm[33]): without it two MKL
    threads gave solutions 2e-13 apart in 4 of 12 repeats on this matrix."""
    monkeypatch.setattr(PD, "pardiso_threads", lambda n: 2)
    n = 400
    L = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(n, n))
    A = (sp.kron(L, sp.eye(n)) + sp.kron(sp.eye(n), L) + 1e-3 * sp.eye(n * n)).tocsr()
    U = S.upper_triangle(A)
    b = np.random.default_rng(0).random(n * n)
    first = S.Pardiso(U)
    assert first._iparm[33] == 2
    x0 = first.solve(b)
    for _ in range(5):
        assert np.array_equal(S.Pardiso(U).solve(b), x0)
