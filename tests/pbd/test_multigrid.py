"""The aggregation multigrid of the exact equilibrium (pbd.fast.multigrid)
against its plain twins: the system it builds in one compiled pass against
the scipy products, its symmetry test against the plain one, its solves
against SuperLU and pyamg (grid and weighted graph Laplacians, one to five
right-hand sides), and the equilibrium's multigrid path against the direct
solve (the fixed point on every lattice, a roller grip, load levels in one
call). How it builds its hierarchy is its own; what it must give is the
solution, and an iteration count that does not grow with the size."""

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


def test_symmetry_is_detected_as_by_the_plain_test():
    A = laplacian(7, 5)
    B = A.tolil()
    B[3, 4] = -1.0 + 1e-9
    C = A.tolil()
    C[0, 20] = -0.5  # an entry whose mirror is absent
    for M, symmetric in ((A, True), (B.tocsr(), False), (C.tocsr(), False)):
        assert multigrid.is_symmetric(M, 1e-14) == amg.is_symmetric(M, 1e-14) == symmetric


def test_iterations_do_not_grow_with_the_size():
    """The K-cycle's iteration count is independent of the size (a plain
    V-cycle of piecewise-constant aggregation grows with it)."""
    counts = []
    for m in (40, 160):
        A = laplacian(m, m)
        b = np.random.default_rng(1).standard_normal((m * m, 2))
        ml = multigrid.AggregationAMG(A, max_coarse=40)
        assert len(ml.levels) >= 4
        x, it, res = ml.solve(b, rtol=1e-10)
        assert (res <= 1e-10).all()
        assert np.linalg.norm(b - A @ x, axis=0).max() <= 1e-10 * np.linalg.norm(b, axis=0).max() * 1.01
        counts.append(it)
    assert counts[1] <= counts[0] + 2 and counts[1] <= 20, counts


def weighted_graph(nx, ny, seed=3):
    """A grid graph's Laplacian with random edge weights and a random SPD
    diagonal shift (no entry is special)."""
    rng = np.random.default_rng(seed)
    up = -sp.triu(laplacian(nx, ny), 1).tocoo()  # the grid's edges, weight 1
    up.data = rng.uniform(0.5, 2.0, up.nnz)
    off = (up + up.T).tocsr()
    return (sp.diags(np.asarray(off.sum(axis=1)).ravel() + rng.uniform(0.0, 0.1, off.shape[0])) - off).tocsr()


@pytest.mark.parametrize("matrix", ["grid", "weighted"])
def test_solves_as_superlu_and_pyamg_for_one_to_five_columns(matrix):
    """One column (1-D and (n, 1)), two, five: the solution SuperLU gives,
    and pyamg's smoothed aggregation to its tolerance."""
    import pyamg
    import scipy.sparse.linalg as spla

    A = laplacian(37, 23) if matrix == "grid" else weighted_graph(37, 23)
    n = A.shape[0]
    b = np.random.default_rng(2).standard_normal((n, 5))
    ref = spla.splu(A.tocsc()).solve(b)
    ml = multigrid.AggregationAMG(A, max_coarse=30)
    scale = np.abs(ref).max()
    for cols in (slice(3, 4), slice(0, 2), slice(0, 5)):
        x, _, res = ml.solve(b[:, cols], rtol=1e-11)
        assert x.shape == ref[:, cols].shape and (res <= 1e-11).all()
        assert np.abs(x - ref[:, cols]).max() <= 1e-8 * scale
    x1, _, _ = ml.solve(b[:, 3], rtol=1e-11)
    assert x1.shape == (n,) and np.abs(x1 - ref[:, 3]).max() <= 1e-8 * scale
    x_pyamg = pyamg.smoothed_aggregation_solver(A, symmetry="symmetric").solve(b[:, 3], tol=1e-11, accel="cg")
    assert np.abs(x1 - x_pyamg).max() <= 1e-8 * scale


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
def test_load_levels_in_one_call(method):
    """(L, n_regions, 2) displacements give each level's equilibrium (the
    multigrid starts a level from the span of those already solved): each
    the direct solve's of that level alone."""
    c = strip(rule=Rule("poisson", K=0.2))
    m = build_model(c)
    base = np.array(c.leader_displacements(1))
    D = np.array([0.25 * base, 0.5 * base, base, base * [1.0, -2.0]])
    X = equilibrium(m, D, method=method)
    assert X.shape == (4, m.n_sites, 2)
    for i in range(4):
        assert np.abs(X[i] - equilibrium(m, D[i], method="lu")).max() < 1e-10 * 2.0


def test_translation_and_bad_levels():
    c = strip(d=(0.3, -0.2))
    m = build_model(c)
    D = np.array([[0.3, -0.2], [0.3, -0.2]])
    # a common translation of every leader: the constant start is exact
    assert np.abs(equilibrium(m, D, method="amg") - (m.reference + D[0])).max() < 1e-12
    with pytest.raises(ValueError, match=r"\(L, 2, 2\)"):
        equilibrium(m, np.zeros((2, 3, 2)), method="amg")


def test_disconnected_followers_are_refused():
    """A follower island with no leader makes the system singular: the
    multigrid refuses it with the message of its plain twin (pyamg)."""
    c = dataclasses.replace(strip(), shape=Rectangle(30.0, 12.0))
    m = build_model(c)
    W, _ = rules.operator(m, "barycentre", True)
    nb = m.n_body
    deg = np.diff(m.neighbours.indptr)[:nb].astype(float)
    # every site a follower: the scaled Laplacian of the whole body (singular)
    S = multigrid.fixed_point_rows(W, m.frame_matrix, deg, np.arange(nb))
    with pytest.raises(ValueError, match="not connected to any leader|did not converge"):
        amg.solver(S, 1e-12, True)(S @ np.ones(nb) + 1.0)
    # pyamg's CG says so before the refusal
    with pytest.raises(ValueError, match="not connected to any leader|did not converge"), \
            pytest.warns(UserWarning, match="Indefinite matrix"):
        amg.plain_solver(S, 1e-12, True)(S @ np.ones(nb) + 1.0)
