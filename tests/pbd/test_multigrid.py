"""The aggregation multigrid of the exact equilibrium (pbd.fast.multigrid) and
the equilibrium's multigrid path: the system it builds, the hierarchy,
the fixed point it reaches on every lattice, load levels in one call."""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba", reason="numba is not installed (the [fast] extra)")
import scipy.sparse as sp

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Neighbours, Program, Rule
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import amg, build_model, equilibrium, rules
from pbd_vs_fem.pbd.fast import multigrid
from pbd_vs_fem.pbd.engine import Bonds, Engine, _disp


def strip(kind="square", L=30.0, H=12.0, rule=Rule(), nbh=Neighbours(), d=(2.0, 0.7), constrain="xy"):
    return Case(
        "s", "d", Rectangle(L, H), Lattice(kind), rule=rule, neighbours=nbh,
        leaders=(
            LeaderRegion("left", Box(xmax=0.5)),
            LeaderRegion("right", Box(xmin=L - 1.2), Program(d, 1), constrain=constrain),
        ),
        steps=1,
    )


def laplacian(nx, ny):
    """5-point Dirichlet Laplacian (nx ny unknowns)."""
    T = lambda m: sp.diags([-np.ones(m - 1), 2 * np.ones(m), -np.ones(m - 1)], [-1, 0, 1])
    return (sp.kron(sp.identity(ny), T(nx)) + sp.kron(T(ny), sp.identity(nx))).tocsr()


@pytest.mark.parametrize("kind,nbh", [("square", Neighbours()), ("hexagonal", Neighbours()),
                                      ("honeycomb", Neighbours()), ("square", Neighbours(second_shell=True))])
def test_system_rows_match_the_sparse_construction(kind, nbh):
    """fixed_point_rows (one pass, frame eliminated in the kernel) is
    diag(scale) (I - W - W_frame F) at the unknowns, entry for entry."""
    m = build_model(strip(kind, nbh=nbh))
    W, _ = rules.operator(m, "barycentre", True)
    nb = m.n_body
    assert m.n_frame > 0
    deg = np.diff(m.neighbours.indptr)[:nb].astype(float)
    fol = np.flatnonzero(~m.leaders_at(1)[:nb])
    S = multigrid.fixed_point_rows(W, m.frame_matrix, deg, fol)
    Weff = W[:, :nb] + W[:, nb:] @ m.frame_matrix
    ref = (sp.diags(deg) @ (sp.identity(nb) - Weff)).tocsr()[fol][:, fol]
    assert S.shape == ref.shape
    assert abs(S - ref).max() < 1e-14


def test_symmetry_is_detected():
    A = laplacian(7, 5)
    assert multigrid.is_symmetric(A, 1e-14)
    B = A.tolil()
    B[3, 4] = -1.0 + 1e-9
    assert not multigrid.is_symmetric(B.tocsr(), 1e-14)
    C = A.tolil()
    C[0, 20] = -0.5  # an entry whose mirror is absent
    assert not multigrid.is_symmetric(C.tocsr(), 1e-14)


def test_coarse_matrices_are_the_aggregate_sums():
    """Each coarse level is P^T A P for the piecewise-constant P of the
    level's aggregates; aggregates have 1-4 sites, about 4 on a grid."""
    A = laplacian(40, 30)
    ml = multigrid.AggregationAMG(A, max_coarse=50)
    assert len(ml.levels) >= 3
    fine = A
    for lev, nxt in zip(ml.levels, ml.levels[1:]):
        P = sp.csr_matrix((np.ones(lev.n), (np.arange(lev.n), lev.agg)), shape=(lev.n, nxt.n))
        coarse = (P.T @ fine @ P).tocsr()
        lptr, lidx, lval, uptr, uidx, uval, diag = nxt.L
        got = (sp.csr_matrix((lval, lidx, lptr), shape=coarse.shape) + sp.csr_matrix((uval, uidx, uptr), shape=coarse.shape)
               + sp.diags(diag))
        assert abs(got - coarse).max() < 1e-12
        sizes = np.bincount(lev.agg)
        assert sizes.min() >= 1 and sizes.max() <= 4
        assert lev.n / nxt.n > 3.0
        fine = coarse


def test_iterations_do_not_grow_with_the_size():
    """The K-cycle's iteration count is independent of the size (a plain
    V-cycle of piecewise-constant aggregation grows with it)."""
    counts = []
    for m in (48, 192):
        A = laplacian(m, m)
        b = np.random.default_rng(1).standard_normal((m * m, 2))
        ml = multigrid.AggregationAMG(A, max_coarse=40)
        assert len(ml.levels) >= 4
        x, it, res = ml.solve(b, rtol=1e-10)
        assert (res <= 1e-10).all()
        assert np.linalg.norm(b - A @ x, axis=0).max() <= 1e-10 * np.linalg.norm(b, axis=0).max() * 1.01
        counts.append(it)
    assert counts[1] <= counts[0] + 2 and counts[1] <= 20, counts


def test_blocks_wider_than_two_columns_and_one_column():
    A = laplacian(20, 20)
    b = np.random.default_rng(2).standard_normal((400, 5))
    ml = multigrid.AggregationAMG(A, max_coarse=30)
    x, _, res = ml.solve(b, rtol=1e-11)
    assert x.shape == (400, 5) and (res <= 1e-11).all()
    x1, _, _ = ml.solve(b[:, 3], rtol=1e-11)
    assert x1.shape == (400,)
    assert np.abs(x1 - x[:, 3]).max() < 1e-8


@pytest.mark.parametrize("kind", ["square", "hexagonal", "honeycomb"])
@pytest.mark.parametrize("rule", [Rule(), Rule("poisson", K=0.3)])
def test_multigrid_reaches_the_fixed_point(kind, rule):
    """One Jacobi step from the multigrid's solution moves no site by more
    than the solve's tolerance allows, and it matches the direct solve."""
    c = strip(kind, rule=rule)
    m = build_model(c)
    d = c.max_leader_displacement()
    x = equilibrium(m, method="amg")
    e = Engine(m)
    u = _disp(m, x)
    out = np.empty_like(u)
    e.advance(u, out, 1, Bonds.of(m), disp=np.array(c.leader_displacements(1)))
    assert np.abs(out - u).max() < 1e-11 * d
    assert np.abs(x - equilibrium(m, method="lu")).max() < 1e-10 * d
    assert np.abs(x - m.reference).max() > 0.1 * d  # it moved


def test_a_roller_grip_solves_x_and_y_on_their_own_sets():
    """A roller grip frees y at the right end: y has more unknowns than x,
    each set its own hierarchy; same answer as LU."""
    c = strip(constrain="x", d=(2.0, 0.0))
    m = build_model(c)
    x = equilibrium(m, method="amg")
    assert np.abs(x - equilibrium(m, method="lu")).max() < 1e-10 * 2.0


@pytest.mark.parametrize("method", ["amg", "lu"])
def test_load_levels_in_one_call(method, monkeypatch):
    """(L, n_regions, 2) displacements give each level's equilibrium; the
    multigrid solves a level in the span of those already solved from
    its starting guess, with no iteration."""
    c = strip(rule=Rule("poisson", K=0.2))
    m = build_model(c)
    base = np.array(c.leader_displacements(1))
    D = np.array([0.25 * base, 0.5 * base, base, base * [1.0, -2.0]])
    its = []
    real = multigrid.AggregationAMG.solve

    def spy(self, *a, **k):
        r = real(self, *a, **k)
        its.append(r[1])
        return r

    monkeypatch.setattr(multigrid.AggregationAMG, "solve", spy)
    X = equilibrium(m, D, method=method)
    assert X.shape == (4, m.n_sites, 2)
    for i in range(4):
        assert np.abs(X[i] - equilibrium(m, D[i], method="lu")).max() < 1e-10 * 2.0
    if method == "amg":
        # Poisson: the four x levels are multiples of one another: one solve,
        # the others start exact (no call); the y levels span two directions
        # (the pull's and the coupling's): at most two solves
        assert 2 <= len(its) <= 3 and all(i > 0 for i in its), its


def test_translation_and_bad_levels():
    c = strip(d=(0.3, -0.2))
    m = build_model(c)
    D = np.array([[0.3, -0.2], [0.3, -0.2]])
    # a common translation of every leader: the constant start is exact
    assert np.abs(equilibrium(m, D, method="amg") - (m.reference + D[0])).max() < 1e-12
    with pytest.raises(ValueError, match=r"\(L, 2, 2\)"):
        equilibrium(m, np.zeros((2, 3, 2)), method="amg")


def test_disconnected_followers_are_refused():
    """A follower island with no leader makes the system singular: refused
    with the same message as the direct solve's."""
    c = dataclasses.replace(strip(), shape=Rectangle(30.0, 12.0))
    m = build_model(c)
    W, _ = rules.operator(m, "barycentre", True)
    nb = m.n_body
    deg = np.diff(m.neighbours.indptr)[:nb].astype(float)
    # every site a follower: the scaled Laplacian of the whole body (singular)
    S = multigrid.fixed_point_rows(W, m.frame_matrix, deg, np.arange(nb))
    with pytest.raises(ValueError, match="not connected to any leader|did not converge"):
        amg.solver(S, 1e-12, True)(S @ np.ones(nb) + 1.0)


@pytest.mark.parametrize("k", [1, 2])
def test_the_cycle_hands_back_its_dots(k):
    """The backward sweep's by-products: w = A x exactly, and the dots the
    K-cycle and FCG read (x.r, x.Ax, x.e) equal the direct ones, on every
    level visited (a graph Laplacian with a random SPD diagonal shift and
    random weights, so no entry is special)."""
    rng = np.random.default_rng(3)
    up = -sp.triu(laplacian(37, 23), 1).tocoo()  # the grid's edges, weight 1
    up.data = rng.uniform(0.5, 2.0, up.nnz)
    off = (up + up.T).tocsr()
    A = (sp.diags(np.asarray(off.sum(axis=1)).ravel() + rng.uniform(0.0, 0.1, off.shape[0])) - off).tocsr()
    ml = multigrid.AggregationAMG(A, max_coarse=30)
    assert len(ml.levels) >= 3
    for l in range(len(ml.levels) - 1):
        lev = ml.levels[l]
        lptr, lidx, lval, uptr, uidx, uval, diag = lev.L
        Al = (sp.csr_matrix((lval, lidx, lptr), shape=(lev.n, lev.n)) + sp.csr_matrix((uval, uidx, uptr), shape=(lev.n, lev.n))
              + sp.diags(diag)).tocsr()
        r = rng.standard_normal((lev.n, k))
        e = rng.standard_normal((lev.n, k))
        x, w = np.empty_like(r), np.empty_like(r)
        dots = ml._cycle(l, r, x, w, e)
        assert np.abs(w - Al @ x).max() < 1e-12 * np.abs(w).max()
        for got, want in zip(dots, [(x * r).sum(0), (x * (Al @ x)).sum(0), (x * e).sum(0)]):
            assert np.allclose(got, want, rtol=1e-11, atol=0), (l, got, want)
        # without e the third dot is not computed
        assert (ml._cycle(l, r, x, w)[2] == 0).all()


def test_projected_starts():
    """multigrid._project: the Galerkin start of each listed column on an
    S-orthonormal basis; a column in the basis's span is exact (written to
    X, marked), one outside it is not (X left as it was)."""
    rng = np.random.default_rng(5)
    S = laplacian(9, 7)
    n = S.shape[0]
    V = np.linalg.qr(rng.standard_normal((n, 2)))[0]
    G = np.linalg.cholesky(V.T @ (S @ V))
    V = V @ np.linalg.inv(G).T  # S-orthonormal: V^T S V = I
    assert np.allclose(V.T @ (S @ V), np.eye(2))
    sol = np.column_stack([V @ [1.0, -2.0], rng.standard_normal(n), V @ [0.0, 3.0]])
    B = S @ sol
    X = np.full_like(B, 7.0)
    ok, coef = multigrid._project(B, np.array([0, 1, 2]), np.ascontiguousarray(V.T), np.ascontiguousarray((S @ V).T), 2, 1e-12, X)
    assert ok.tolist() == [True, False, True]
    assert np.abs(X[:, [0, 2]] - sol[:, [0, 2]]).max() < 1e-12 and (X[:, 1] == 7.0).all()
    assert np.allclose(coef, (V.T @ B).T)
    ok, _ = multigrid._project(B, np.array([2]), np.ascontiguousarray(V.T), np.ascontiguousarray((S @ V).T), 1, 1e-12, X)
    assert not ok[0]  # the first basis vector alone does not span it


def test_a_level_of_one_off_diagonal_value_is_swept_without_reading_it():
    """The 5-point Laplacian's finest level has every off-diagonal -1: it is
    swept with the value known (`unit`), to the same bits as reading it;
    a weighted graph's levels are not."""
    A = laplacian(30, 20)
    ml = multigrid.AggregationAMG(A, max_coarse=40)
    lev = ml.levels[0]
    assert lev.unit and lev.cval == -1.0
    r = np.random.default_rng(4).standard_normal((A.shape[0], 2))
    for k in (1, 2):
        x1, w1 = np.empty((A.shape[0], k)), np.empty((A.shape[0], k))
        x2, w2 = np.empty_like(x1), np.empty_like(w1)
        lev.unit = True
        ml._cycle(0, r[:, :k].copy(), x1, w1)
        lev.unit = False
        ml._cycle(0, r[:, :k].copy(), x2, w2)
        assert np.array_equal(x1, x2) and np.array_equal(w1, w2)
    B = A.tolil()
    B[0, 1] = B[1, 0] = -0.5
    B[0, 0] = B[1, 1] = 3.5
    assert not multigrid.AggregationAMG(B.tocsr(), max_coarse=40).levels[0].unit
