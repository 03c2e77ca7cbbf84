"""The fixed point of the Jacobi step (`equilibrium`): for the linear
rules without fracture the relaxed state solves a sparse linear system,
directly (SuperLU, PARDISO for the elastic rule where MKL loads) or by
multigrid at scale (the aggregation multigrid of `fast.multigrid`, or
pyamg, its plain twin), instead of thousands of relaxation steps."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..fast import pardiso
from . import elastic, elastic_neohookean, fast, rules
from .model import PBDModel, prescribed


#: Above this many followers `equilibrium` ('auto') switches from SuperLU
#: to algebraic multigrid: LU's fill grows faster than n (measured n^1.4),
#: the multigrid's work as n. The multigrid solve is ahead from ~5 000
#: followers (square body, x and y: 0.019 vs 0.031 s; 20 000: 0.066 vs
#: 0.144 s; 60 000: 0.24 vs 0.58 s; load 4), but it loads numba (0.4-0.6 s
#: once per process), which the bodies below this limit do not repay.
LU_LIMIT = 60_000


def _refuse_inexact(model: PBDModel) -> None:
    """ValueError unless the case's relaxed state has an exact fixed point
    (`rules.has_exact_equilibrium`)."""
    case = model.case
    spec = rules.lookup(case.rule)
    if not spec.linear:
        lin = ", ".join(repr(n) for n in rules.names() if rules.lookup(n).linear)
        raise ValueError(
            f"equilibrium needs a linear rule; got {spec.name!r}; accepted: {lin} "
            "(relax with run(..., tol=...) instead)"
        )
    if case.fracture is not None:
        raise ValueError(
            "equilibrium needs a case without fracture (bonds break along the path); "
            "accepted: fracture = None (relax with run(..., tol=...) instead)"
        )


def fixed_point_system(model: PBDModel):
    """The linear system of the relaxed state with the frame eliminated.

    Returns ``(W_eff, c, leaders)``: body displacements satisfy
    ``u = W_eff @ u + c`` at every follower (then the Poisson coupling),
    ``W_eff = W_body + W_frame @ F`` (n_body, n_body).
    """
    case = model.case
    _refuse_inexact(model)
    if rules.lookup(case.rule).weights == "stiffness":
        raise ValueError("internal: the elastic rule's fixed point is its stiffness system (see equilibrium)")
    W, c = rules.operator(model, case.rule.name, case.rule.anchored)
    nb = model.n_body
    Wb = W[:, :nb]
    if model.n_frame:
        Wb = Wb + W[:, nb:] @ model.frame_matrix
    return Wb.tocsr(), c


def equilibrium(
    model: PBDModel,
    leader_displacements=None,
    method: str = "auto",
    rtol: float = 1e-12,
) -> np.ndarray:
    """The relaxed positions (N, 2): the fixed point of the Jacobi step.

    Parameters
    ----------
    leader_displacements : (n_regions, 2), default the case's displacement
        at its last step; the leaders are the regions still leading then.
        (L, n_regions, 2): L load levels of the same leaders, solved
        together on one system (one factorisation or hierarchy; the
        multigrid starts each from the levels already solved), returned
        as (L, N, 2)
    method : 'lu' (sparse direct), 'amg' (multigrid: aggregation AMG and
        CG where the vote-scaled system is symmetric, Ruge-Stueben and
        BiCGSTAB where it is not; see `_amg_solver`), 'iterative'
        (ILU-preconditioned BiCGSTAB) or 'auto' (LU up to `LU_LIMIT`
        followers, AMG above)
    rtol : relative residual of the iterative solves
    """
    methods = ("auto", "lu", "amg", "iterative")
    if method not in methods:
        raise ValueError(f"unknown method {method!r}; accepted: {', '.join(methods)}")
    case = model.case
    if rules.lookup(case.rule).weights == "stiffness" and rules.elastic_model(case.rule).finite_strain:
        return elastic_neohookean.equilibrium(model, leader_displacements)
    if rules.lookup(case.rule).weights == "stiffness":
        _refuse_inexact(model)
        return _elastic_equilibrium(model, leader_displacements, method, rtol)
    _refuse_inexact(model)
    W, c = rules.operator(model, case.rule.name, case.rule.anchored)
    disp, lead = _leader_data(model, leader_displacements)
    levels = disp.ndim == 3
    D = disp if levels else disp[None]
    nb, L = model.n_body, len(D)
    lid = np.flatnonzero(lead)
    # fixed[j, c]: component c of site j is prescribed (a leader's, unless
    # its region is a roller grip free in c); the others are unknowns
    fixed = np.zeros((nb, 2), dtype=bool)
    fixed[lid] = prescribed(case)[model.leader_region[lid]]
    ub = np.zeros((L, nb, 2))
    for i in range(L):
        ub[i][fixed] = D[i][model.leader_region[:nb]][fixed]
    if method == "auto":
        method = "lu" if int((~fixed).any(axis=1).sum()) <= LU_LIMIT else "amg"
    lateral = rules.lookup(case.rule).lateral
    # row scale that makes the system a graph Laplacian (symmetric) where the
    # neighbourhoods are symmetric: the number of votes of each row
    deg = np.diff(model.neighbours.indptr)[:nb].astype(float)
    F = model.frame_matrix if model.n_frame else sp.csr_matrix((0, nb))

    def votes(uc):
        """W_eff uc for body displacements uc (nb, k) of one component (the
        frame following its body sites)."""
        return W @ np.concatenate([uc, F @ uc]) if model.n_frame else W @ uc

    unknown = [np.flatnonzero(~fixed[:, comp]) for comp in (0, 1)]
    same = len(unknown[0]) == len(unknown[1]) and np.array_equal(unknown[0], unknown[1])
    solvers = {}
    # one block per follower set: x and y together (and every level) where
    # they share it and y does not read the solved x (the Poisson coupling)
    groups = [(0, 1)] if same and not lateral else [(0,), (1,)]
    for group in groups:
        fol = unknown[group[0]]
        if not len(fol):
            continue
        key = fol.tobytes()
        if key not in solvers:
            solvers[key] = _fixed_point_solver(method, W, F, deg, fol, rtol)
        cols = []
        for comp in group:
            b = votes(ub[:, :, comp].T) + c[:, comp : comp + 1]
            if comp == 1 and lateral:
                # The lateral coupling reads the rule's x output (W_eff u + c)_x,
                # which equals u_x at every site whose x is not prescribed: a
                # known source once u_x is solved.
                bx = votes(ub[:, :, 0].T) + c[:, :1]
                b = b + case.poisson_K * model.da[:, None] * bx
            cols.append(deg[fol, None] * b[fol])
        x = solvers[key](np.concatenate(cols, axis=1))
        for g, comp in enumerate(group):
            ub[:, fol, comp] = x[:, g * L : (g + 1) * L].T
    if not levels:
        return _positions_from_body(model, ub[0])
    x = np.empty((L, model.n_sites, 2))
    for i in range(L):
        x[i] = _positions_from_body(model, ub[i])
    return x


def _fixed_point_solver(method, W, F, deg, fol, rtol):
    """The solve function (B (n, k) -> X (n, k)) of the scaled fixed-point
    system diag(deg) (I - W_eff) at the unknowns `fol` under `method`."""
    if method == "amg" and fast.available():
        multigrid = fast.load_multigrid()
        S = multigrid.fixed_point_rows(W, F, deg, fol)
        return _amg_solver(S, rtol, multigrid.is_symmetric(S, SYMMETRY_TOL))
    nb = W.shape[0]
    Weff = W[:, :nb] + W[:, nb:] @ F if F.shape[0] else W
    S = (sp.diags(deg) @ (sp.identity(nb, format="csr") - Weff)).tocsr()[fol][:, fol]
    if method == "amg":
        return _plain_amg_solver(S, rtol, _is_symmetric(S, SYMMETRY_TOL))
    return _solver(method, S.tocsc(), rtol)


def _is_symmetric(S: sp.csr_matrix, tol: float) -> bool:
    """|S - S^T| <= tol max |S| entry by entry (the plain twin of
    `fast.multigrid.is_symmetric`)."""
    scale = abs(S).max() if S.nnz else 0.0
    return not S.nnz or abs(S - S.T).max() <= tol * scale


def _plain_amg_solver(S, rtol, symmetric):
    """pyamg for the scaled fixed-point system (the plain twin of
    `_amg_solver`'s aggregation multigrid): smoothed aggregation as a CG
    preconditioner where S is symmetric (the constant its near-nullspace),
    Ruge-Stueben and BiCGSTAB where it is not. Each column starts from the
    constant that best explains it (exact for a common leader translation)."""
    if not symmetric:
        return _amg_solver(S, rtol, False)
    ml = _pyamg().smoothed_aggregation_solver(S.tocsr(), symmetry="symmetric")
    ones = np.ones(S.shape[0])
    a1 = S @ ones

    def solve1(b):
        if not np.any(b):
            return np.zeros_like(b)
        x0 = ones * (float(a1 @ b) / float(a1 @ a1)) if np.any(a1) else None
        res = []
        x = ml.solve(b, x0=x0, tol=rtol, accel="cg", maxiter=500, residuals=res)
        if not np.linalg.norm(b - S @ x) <= 10 * rtol * np.linalg.norm(b):
            raise ValueError(
                "the fixed-point system did not converge under AMG (some followers may not be "
                "connected to any leader); accepted: method='lu'"
            )
        return x

    solve = _columnwise(solve1)
    solve.symmetric = True
    return solve


def _positions_from_body(model, ub):
    """All sites' positions (N, 2) from the body displacements (n_body, 2):
    the frame follows its assigned body sites."""
    nb = model.n_body
    u = np.zeros((model.n_sites, 2))
    u[:nb] = ub
    if model.n_frame:
        u[nb:] = model.frame_matrix @ ub
    x = model.reference + u
    if not np.isfinite(x).all():
        raise ValueError("equilibrium is not finite: some followers are not connected to any leader")
    return x

def _leader_data(model, leader_displacements):
    case = model.case
    last = case.steps
    if leader_displacements is None:
        leader_displacements = case.leader_displacements(last)
    disp = np.asarray(leader_displacements, dtype=float)
    if disp.shape[-2:] != (model.n_regions, 2) or disp.ndim not in (2, 3) or not disp.size:
        raise ValueError(
            f"leader_displacements must have shape ({model.n_regions}, 2) or (L, {model.n_regions}, 2), got {disp.shape}"
        )
    return disp, model.leaders_at(last)


def _elastic_equilibrium(model, leader_displacements, method, rtol):
    """The elastic rule's fixed point: K_ff u_f = -K_fp u_p over the
    components that are not prescribed (followers both, roller grips one),
    the P1 FEM solution on the rule's triangulation."""
    disp, lead = _leader_data(model, leader_displacements)
    if disp.ndim == 3:
        return np.stack([_elastic_equilibrium(model, d, method, rtol) for d in disp])
    nb = model.n_body
    stiff = rules.elastic_stiffness(model)
    lid = np.flatnonzero(lead)
    fixed = np.zeros((nb, 2), dtype=bool)
    fixed[lid] = prescribed(model.case)[model.leader_region[lid]]
    ub = np.zeros((nb, 2))
    ub[fixed] = disp[model.leader_region[:nb]][fixed]
    fs = fixed.T.ravel()  # stacked [x; y] layout
    free, pre = np.flatnonzero(~fs), np.flatnonzero(fs)
    if len(free):
        if method == "auto":
            method = "pardiso" if pardiso.pardiso_available() else "lu" if len(free) <= ELASTIC_LU_LIMIT else "amg"
        if method == "pardiso" and nb >= elastic.ASSEMBLY_MIN_SITES:
            # K_ff's upper triangle and -K_fp u_p straight from the blocks
            U, rhs, _ = fast.load_elastic_assembly().condensed_upper(stiff, fs, ub.T.ravel())
        else:
            K = stiff.matrix()
            A = K[free][:, free].tocsc()
            rhs = -(K[free][:, pre] @ ub.T.ravel()[pre])
            U = pardiso.upper_triangle(A.tocsr()) if method == "pardiso" else None
        if method == "pardiso":
            solve = _elastic_cholesky(U)
        elif method == "lu":
            # K_ff is SPD: a symmetric ordering fills about a third less than COLAMD
            solve = _lu_solver(A, permc_spec="MMD_AT_PLUS_A", options=dict(SymmetricMode=True))
        elif method == "amg":
            # smoothed aggregation with the rigid-body modes, CG (K_ff is SPD)
            p = np.tile(model.reference[:nb], (2, 1))[free]
            comp = (free >= nb).astype(int)
            B = np.zeros((len(free), 3))
            B[comp == 0, 0] = 1.0
            B[comp == 1, 1] = 1.0
            B[:, 2] = np.where(comp == 0, -p[:, 1], p[:, 0])
            solve = _elastic_amg_solver(A, rtol, B)
        else:
            solve = _solver(method, A, rtol)
        st = ub.T.ravel()
        st[free] = solve(rhs)
        ub = st.reshape(2, nb).T.copy()
    return _positions_from_body(model, ub)


def _elastic_cholesky(U):
    """MKL PARDISO's Cholesky of the SPD elastic system (`pardiso`; the
    default where MKL loads). Measured, square lattice, one process, load
    3-4: 2e5 sites (4e5 unknowns) 28 s with SuperLU, 2.8-3.5 s with PARDISO. A
    system whose Cholesky meets a non-positive pivot, or whose solution
    leaves a residual (a follower connected to no leader), goes to SuperLU,
    which solves it or says it is singular. `U`: the system's upper
    triangle (CSR, columns sorted)."""
    pd = pardiso

    def lu():
        A = (U + sp.triu(U, k=1).T).tocsc()
        return _lu_solver(A, permc_spec="MMD_AT_PLUS_A", options=dict(SymmetricMode=True))

    try:
        chol = pd.Pardiso(pd.upper_triangle(U))
    except pd.NotPositiveDefinite:
        return lu()

    def solve(b):
        x = chol.solve(b)
        r = U @ x + U.T @ x - U.diagonal() * x - b
        if np.all(np.isfinite(x)) and np.linalg.norm(r) <= 1e-8 * np.linalg.norm(b):
            return x
        return lu()(b)

    return solve


def _solver(method, A, rtol):
    """The solve function of `method` ('lu' or 'iterative') for A."""
    if method == "lu":
        return _lu_solver(A)
    return _iterative_solver(A, rtol)


def _lu_solver(A, **kw):
    try:
        lu = spla.splu(A, **kw)
    except RuntimeError as err:
        raise ValueError(
            f"the fixed-point system is singular ({err}): some followers are not connected "
            "to any leader; accepted: a body whose every part touches a leader region"
        ) from None
    return lu.solve


#: The elastic rule's equilibrium uses sparse LU up to this many unknowns
#: (2 per follower), smoothed-aggregation AMG above: on the loaded 2-core
#: machine LU took 4.8 s on 80 000 unknowns, SA-AMG 18 s, Ruge-Stueben 57 s.
ELASTIC_LU_LIMIT = 2_000_000


def _pyamg():
    import pyamg  # lazy: pyamg's start-up (~60 ms), paid only by a system too large for LU

    return pyamg


def _elastic_amg_solver(A, rtol, B):
    """Smoothed-aggregation AMG (near-nullspace B: the rigid-body modes) as
    a CG preconditioner, for the SPD elastic system."""
    ml = _pyamg().smoothed_aggregation_solver(A.tocsr(), B=B, symmetry="symmetric")

    def solve(b):
        if not np.any(b):
            return np.zeros_like(b)
        x = ml.solve(b, tol=rtol, accel="cg", maxiter=500)
        if not np.linalg.norm(b - A @ x) <= 10 * rtol * np.linalg.norm(b):
            raise ValueError("the elastic equilibrium did not converge under AMG; accepted: method='lu'")
        return x

    return solve


#: A scaled system counts as symmetric when |S - S^T| is below this times max |S|.
SYMMETRY_TOL = 1e-14


def _amg_solver(S, rtol, symmetric):
    """Multigrid for the scaled fixed-point system S (rows of I - W at the
    followers times each row's number of votes: an M-matrix, weakly
    diagonally dominant). Returns solve(B) for B (n,) or (n, k):
    `_multigrid_solver` where S is symmetric, else
    `_ruge_stueben_solver`."""
    return _multigrid_solver(S, rtol) if symmetric else _ruge_stueben_solver(S, rtol)


def _multigrid_solver(S, rtol):
    """Multigrid for the scaled fixed-point system S (rows of I - W at the
    followers times each row's number of votes: an M-matrix, weakly
    diagonally dominant). Returns solve(B) for B (n,) or (n, k).

    A symmetric S (the graph Laplacian of the lattice with the leaders
    eliminated: symmetric neighbourhoods, no frame site shared by two body
    sites that do not both see it) is solved by flexible conjugate
    gradients preconditioned by `multigrid.AggregationAMG` (pairwise
    aggregation, K-cycle), two right-hand sides per pass over the matrix.
    Each right-hand side starts from the Galerkin projection on the
    solutions already found with this solver and on the constant (exact for
    a common leader translation, and for any load level that combines levels
    already solved: a program's levels are multiples of one another); a
    column whose start meets the tolerance is not iterated.
    benchmarks/bench_equilibrium.py measures it beside the same call on
    the package at commit 5302562 (this multigrid before its unsigned
    indices, fused dots and buffers) and beside the solver before that (CG
    preconditioned by pyamg's Ruge-Stueben V-cycle, one right-hand side at
    a time, the system sliced and scaled through scipy), alternated in one
    process: on the square body, x and y, min of 3 rounds at load 3.8-3.9
    on 2 cores, 1e5 / 1e6 / 4e6 sites 0.11 / 1.53 / 6.00 s (n^1.11, CPU
    time n^1.09; rtol 1e-10: 0.10 / 1.26 / 5.00 s) against 0.18 / 2.84 /
    15.09 s at 5302562 (paired medians new / 5302562 0.60 / 0.53 / 0.40)
    and 0.36 / 5.42 / 27.1 s for Ruge-Stueben; at load 1.2-1.5, 1e6 sites
    1.37 s against 2.22 s (0.62); 20 iterations at every size. What made
    the difference (paired, alternated, at 1e6 unless said): index arrays
    read as unsigned views in every kernel (numba then drops the
    negative-index wraparound: the finest level's forward and backward
    sweeps 6.7 + 12.8 ms against 10.9 + 18.3 ms; the system build 42 against
    70 ms, the hierarchy 0.13-0.15 against 0.19 s), the K-cycle's and FCG's
    dots accumulated in the backward sweep and the cycle's buffers
    allocated once (set-up and solve 0.68-0.70x), FCG's direction and update
    in one pass (0.94x), a level of one off-diagonal value swept without
    reading it (0.94x at 4e6; 2.5 % on the code before), the start checked
    by FCG itself and the basis grown only when used (~0.1 s at 1e6).
    Lost: the matrix values in float32 where that is exact (cycle 0.96x but
    the solve 1.01x at 1e6, 1.03x at 4e6: the conversions cost what the
    bytes saved), the K-cycle's combination and second right-hand side
    folded into the sweeps (cycle 1.18x slower), red-black ordering (sweeps
    no faster, 60 iterations with the aggregates of the permuted matrix), a
    symmetry check scanning one row per entry instead of two (no faster);
    a coarse-grid start was not built: the residual falls 0.71 -> 0.10 ->
    0.014 in the first two iterations, then by 0.25-0.27 per iteration, so
    a start that costs about one iteration saves at most two. Earlier, on
    the 1e6-site square: a K-cycle on every level (1.3x slower: its
    coarse visits double per level), on none (a V-cycle with the optimal
    coarse step: 35 iterations, 2.3x), a K-cycle on the even levels (20
    iterations at rtol 1e-10 against 15), the hierarchy in float32 (no
    faster), Notay's skip of the second inner iteration (no faster), the
    matrix read four times per iteration (the sweeps, the residual
    and CG's product apart: the fused kernels are 1.44x faster), pyamg's own
    pairwise aggregation (104 iterations), smoothed aggregation without
    prolongation smoothing (W-cycle, 53), Ruge-Stueben with direct
    interpolation (setup 1.0 s, solve 2x) and MKL PARDISO's sparse Cholesky
    (one thread, factorisation and both solves: 0.65 / 4.85 s at 1e5 / 1e6
    sites against the multigrid's hierarchy and solve, 0.14 / 1.60 s, same
    run); two threads on the finest level's CG vector kernels (within the
    noise); earlier still, on Ruge-Stueben: smoothed aggregation in four
    settings and other Ruge-Stueben settings (symmetric strength theta 0.5,
    Jacobi, PMIS) slower. The tolerance: the positions land within ~5 rtol
    of the largest leader displacement (1e6 sites: 2.3e-14 from the
    5302562 solution, 3.4e-11 from Ruge-Stueben's; rtol 1e-10 lands 8.8e-10
    away; catalogue cases at most 8.4e-12 and 9.9e-10 from LU); rtol 1e-10
    saves 4 of 20 iterations, but sits on the catalogue test's 1e-9 bound,
    so the default stays 1e-12.
    """
    n = S.shape[0]
    ones = np.ones(n)
    multigrid = fast.load_multigrid()
    try:
        ml = multigrid.AggregationAMG(S)
    except RuntimeError as err:  # the coarsest level is singular
        raise ValueError(
            f"the fixed-point system is singular ({err}): some followers are not connected "
            "to any leader; accepted: a body whose every part touches a leader region"
        ) from None
    # an S-orthonormal basis of the constant and of the solutions found
    # so far (V, and SV = S V): the start of each right-hand side is its
    # Galerkin projection V V^T b (orthonormal: two solutions of nearly
    # one direction made the Gram matrix singular to rounding)
    # A solution joins the basis when the next start needs it (a call
    # of one level never pays for it: at 1e6 sites two S products and
    # the Gram-Schmidt passes, ~0.1 s).
    cap = 12
    # stored as rows (VT = V^T): numpy's products with slices of an
    # F-ordered (n, cap) array took 10x longer at 1e6 sites
    VT, SVT = np.empty((cap, n)), np.empty((cap, n))
    q = [0]
    pending = []

    def basis():
        while pending:
            keep(pending.pop(0))
        return q[0]

    def keep(x):
        j = q[0]
        if j >= cap:
            return
        Sx = S @ x
        size = float(x @ Sx)
        if j:
            for _ in range(2):  # classical Gram-Schmidt, twice
                x = x - VT[:j].T @ (SVT[:j] @ x)
            Sx = S @ x
        e = float(x @ Sx)
        if not e > 1e-16 * size:  # in the span already
            return
        VT[j], SVT[j] = x / np.sqrt(e), Sx / np.sqrt(e)
        q[0] += 1

    keep(ones)

    def converged(res):
        if not (res <= rtol).all():
            raise ValueError(
                "the fixed-point system did not converge under AMG (some followers may not be "
                "connected to any leader); accepted: method='lu'"
            )

    def solve(b):
        B = np.asarray(b, dtype=float).reshape(n, -1)
        m = B.shape[1]
        if m <= 2:
            # x and y of one level together (one pass over the matrix for
            # both); FCG leaves a column whose start meets rtol as it is
            k = basis()
            x, its, res = ml.solve(B, x0=VT[:k].T @ (VT[:k] @ B), rtol=rtol, maxiter=200)
            converged(res)
            pending.extend(x[:, j].copy() for j in range(m) if np.any(x[:, j]))
            return x.reshape(np.shape(b))
        # more columns (load levels): every column left starts from its
        # projection on the basis (the residual from S V, no product with
        # S; `multigrid._project`); those it solves are done, and of the
        # others one is solved and joins the basis (a program's levels are
        # multiples of one another: after the first, most are)
        X = np.empty_like(B)
        todo = np.arange(m)
        while len(todo):
            k = basis()
            ok, coef = multigrid._project(B, todo, VT, SVT, k, rtol, X)
            if ok.all():
                break
            j = int(np.flatnonzero(~ok)[0])
            x, its, res = ml.solve(B[:, todo[j]], x0=coef[j] @ VT[:k], rtol=rtol, maxiter=200)
            converged(res)
            X[:, todo[j]] = x
            if np.any(x):
                pending.append(x)
            todo = np.delete(todo[~ok], 0)
        return X.reshape(np.shape(b))

    solve.symmetric = True
    solve.hierarchy = ml
    return solve


def _ruge_stueben_solver(S, rtol):
    """pyamg's Ruge-Stueben hierarchy of S accelerated by BiCGSTAB, GMRES if
    BiCGSTAB stalls, one column at a time (the unsymmetric systems)."""
    n = S.shape[0]
    ones = np.ones(n)
    ml = _pyamg().ruge_stuben_solver(S.tocsr())
    a1 = S @ ones

    def solve1(b):
        if not np.any(b):
            return np.zeros_like(b)
        # the constant that best explains b (exact for a rigid translation)
        x0 = ones * (float(a1 @ b) / float(a1 @ a1)) if np.any(a1) else None
        nb = np.linalg.norm(b)
        x = ml.solve(b, x0=x0, tol=rtol, accel="bicgstab", maxiter=200)
        if not np.linalg.norm(b - S @ x) <= 10 * rtol * nb:
            x, info = spla.gmres(S, b, x0=x, rtol=rtol, atol=0.0, M=ml.aspreconditioner(), restart=50, maxiter=20)
            if info != 0 or not np.linalg.norm(b - S @ x) <= 10 * rtol * nb:
                raise ValueError(
                    "the fixed-point system did not converge under AMG (some followers may not be "
                    "connected to any leader); accepted: method='lu'"
                )
        return x

    solve = _columnwise(solve1)
    solve.symmetric = False
    return solve


def _columnwise(solve1):
    """solve(B) for B (n,) or (n, k) from a one-column solve."""

    def solve(b):
        b = np.asarray(b, dtype=float)
        if b.ndim == 1:
            return solve1(b)
        return np.stack([solve1(np.ascontiguousarray(b[:, q])) for q in range(b.shape[1])], axis=1)

    return solve


def _iterative_solver(A, rtol):
    try:
        ilu = spla.spilu(A, drop_tol=1e-3, fill_factor=5)
    except RuntimeError as err:
        raise ValueError(f"the fixed-point system is singular ({err})") from None
    M = spla.LinearOperator(A.shape, ilu.solve)

    def solve(b):
        if not np.any(b):
            return np.zeros_like(b)
        x, info = spla.bicgstab(A, b, rtol=rtol, atol=0.0, M=M, maxiter=5000)
        if info != 0:
            x, info = spla.gmres(A, b, x0=x, rtol=rtol, atol=0.0, M=M, restart=100, maxiter=200)
        if info != 0:
            raise ValueError(f"iterative equilibrium solve did not converge (info {info})")
        return x

    return _columnwise(solve)
