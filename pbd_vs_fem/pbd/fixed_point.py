"""The fixed point of the Jacobi step (`equilibrium`): for the linear
rules without fracture the relaxed state solves a sparse linear system,
directly (SuperLU, PARDISO for the elastic rule where MKL loads) or by
multigrid at scale (the aggregation multigrid of `fast.multigrid`, or
pyamg, its plain twin), instead of thousands of relaxation steps."""

from __future__ import annotations

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..fast import pardiso
from . import amg, elastic, elastic_neohookean, fast, rules
from .amg import SYMMETRY_TOL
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
        BiCGSTAB where it is not; see `amg.solver`), 'iterative'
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
    fixed, ub = _prescribed_values(model, lead, disp if levels else disp[None])
    if method == "auto":
        method = "lu" if int((~fixed).any(axis=1).sum()) <= LU_LIMIT else "amg"
    _solve_followers(model, W, c, fixed, ub, method, rtol)
    if not levels:
        return _positions_from_body(model, ub[0])
    x = np.empty((len(ub), model.n_sites, 2))
    for i in range(len(ub)):
        x[i] = _positions_from_body(model, ub[i])
    return x


def _prescribed_values(model: PBDModel, lead: np.ndarray, D: np.ndarray) -> tuple:
    """Which body components are prescribed and their values: ``fixed``
    (n_body, 2), True where component c of site j is a leader's (unless
    its region is a roller grip free in c; the others are unknowns), and
    ``ub`` (L, n_body, 2), the body displacements of the L load levels `D`
    (L, n_regions, 2) there, zero elsewhere."""
    nb, L = model.n_body, len(D)
    lid = np.flatnonzero(lead)
    fixed = np.zeros((nb, 2), dtype=bool)
    fixed[lid] = prescribed(model.case)[model.leader_region[lid]]
    ub = np.zeros((L, nb, 2))
    for i in range(L):
        ub[i][fixed] = D[i][model.leader_region[:nb]][fixed]
    return fixed, ub


def _solve_followers(model: PBDModel, W, c, fixed: np.ndarray, ub: np.ndarray, method: str, rtol: float) -> None:
    """Write into `ub` (L, n_body, 2) the fixed point at its components not
    `fixed`: one solve per follower set, x and y together (and every
    level) where they share it and y does not read the solved x (the
    Poisson coupling)."""
    case = model.case
    nb, L = model.n_body, len(ub)
    lateral = rules.lookup(case.rule).lateral
    # row scale that makes the system a graph Laplacian (symmetric) where the
    # neighbourhoods are symmetric: the number of votes of each row
    deg = np.diff(model.neighbours.indptr)[:nb].astype(float)
    F = model.frame_matrix if model.n_frame else sp.csr_matrix((0, nb))
    unknown = [np.flatnonzero(~fixed[:, comp]) for comp in (0, 1)]
    same = len(unknown[0]) == len(unknown[1]) and np.array_equal(unknown[0], unknown[1])
    solvers = {}
    groups = [(0, 1)] if same and not lateral else [(0,), (1,)]
    for group in groups:
        fol = unknown[group[0]]
        if not len(fol):
            continue
        key = fol.tobytes()
        if key not in solvers:
            solvers[key] = _fixed_point_solver(method, W, F, deg, fol, rtol)
        x = solvers[key](_right_hand_sides(model, W, F, c, ub, group, fol, deg))
        for g, comp in enumerate(group):
            ub[:, fol, comp] = x[:, g * L : (g + 1) * L].T


def _votes(model: PBDModel, W, F, uc: np.ndarray) -> np.ndarray:
    """W_eff uc for body displacements uc (nb, k) of one component (the
    frame following its body sites)."""
    return W @ np.concatenate([uc, F @ uc]) if model.n_frame else W @ uc


def _right_hand_sides(model: PBDModel, W, F, c, ub: np.ndarray, group: tuple, fol: np.ndarray,
                      deg: np.ndarray) -> np.ndarray:
    """The scaled right-hand sides (len(fol), len(group) L) of the
    followers `fol` for the components in `group`: the votes of the
    prescribed values and the source, times each row's number of votes."""
    cols = []
    for comp in group:
        b = _votes(model, W, F, ub[:, :, comp].T) + c[:, comp : comp + 1]
        if comp == 1 and rules.lookup(model.case.rule).lateral:
            # The lateral coupling reads the rule's x output (W_eff u + c)_x,
            # which equals u_x at every site whose x is not prescribed: a
            # known source once u_x is solved.
            bx = _votes(model, W, F, ub[:, :, 0].T) + c[:, :1]
            b = b + model.case.poisson_K * model.da[:, None] * bx
        cols.append(deg[fol, None] * b[fol])
    return np.concatenate(cols, axis=1)


def _fixed_point_solver(method, W, F, deg, fol, rtol):
    """The solve function (B (n, k) -> X (n, k)) of the scaled fixed-point
    system diag(deg) (I - W_eff) at the unknowns `fol` under `method`."""
    if method == "amg" and fast.available():
        multigrid = fast.load_multigrid()
        S = multigrid.fixed_point_rows(W, F, deg, fol)
        return amg.solver(S, rtol, multigrid.is_symmetric(S, SYMMETRY_TOL))
    nb = W.shape[0]
    Weff = W[:, :nb] + W[:, nb:] @ F if F.shape[0] else W
    S = (sp.diags(deg) @ (sp.identity(nb, format="csr") - Weff)).tocsr()[fol][:, fol]
    if method == "amg":
        return amg.plain_solver(S, rtol, amg.is_symmetric(S, SYMMETRY_TOL))
    return _solver(method, S.tocsc(), rtol)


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


def _elastic_amg_solver(A, rtol, B):
    """Smoothed-aggregation AMG (near-nullspace B: the rigid-body modes) as
    a CG preconditioner, for the SPD elastic system."""
    ml = pyamg.smoothed_aggregation_solver(A.tocsr(), B=B, symmetry="symmetric")

    def solve(b):
        if not np.any(b):
            return np.zeros_like(b)
        x = ml.solve(b, tol=rtol, accel="cg", maxiter=500)
        if not np.linalg.norm(b - A @ x) <= 10 * rtol * np.linalg.norm(b):
            raise ValueError("the elastic equilibrium did not converge under AMG; accepted: method='lu'")
        return x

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

    return amg.columnwise(solve)
