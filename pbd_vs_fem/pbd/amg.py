"""Multigrid solves of the fixed point's scaled system S (rows of I - W
at the followers times each row's number of votes: an M-matrix, weakly
diagonally dominant), for `fixed_point.equilibrium`: `solver`, the
aggregation multigrid of `fast.multigrid` where S is symmetric and pyamg's
Ruge-Stueben where it is not, and `plain_solver`, its pyamg twin. Each
returns solve(B) for B (n,) or (n, k)."""

from __future__ import annotations

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import fast


#: A scaled system counts as symmetric when |S - S^T| is below this times max |S|.
SYMMETRY_TOL = 1e-14


def is_symmetric(S: sp.csr_matrix, tol: float) -> bool:
    """|S - S^T| <= tol max |S| entry by entry (the plain twin of
    `fast.multigrid.is_symmetric`)."""
    scale = abs(S).max() if S.nnz else 0.0
    return not S.nnz or abs(S - S.T).max() <= tol * scale


def solver(S, rtol, symmetric):
    """Multigrid for the scaled fixed-point system S (rows of I - W at the
    followers times each row's number of votes: an M-matrix, weakly
    diagonally dominant). Returns solve(B) for B (n,) or (n, k):
    `_multigrid_solver` where S is symmetric, else
    `_ruge_stueben_solver`."""
    return _multigrid_solver(S, rtol) if symmetric else _ruge_stueben_solver(S, rtol)


# How the multigrid was chosen (the solver `_multigrid_solver` builds):
# benchmarks/bench_equilibrium.py measures it beside the same call on
# the package at commit 5302562 (this multigrid before its unsigned
# indices, fused dots and buffers) and beside the solver before that (CG
# preconditioned by pyamg's Ruge-Stueben V-cycle, one right-hand side at
# a time, the system sliced and scaled through scipy), alternated in one
# process: on the square body, x and y, min of 3 rounds at load 3.8-3.9
# on 2 cores, 1e5 / 1e6 / 4e6 sites 0.11 / 1.53 / 6.00 s (n^1.11, CPU
# time n^1.09; rtol 1e-10: 0.10 / 1.26 / 5.00 s) against 0.18 / 2.84 /
# 15.09 s at 5302562 (paired medians new / 5302562 0.60 / 0.53 / 0.40)
# and 0.36 / 5.42 / 27.1 s for Ruge-Stueben; at load 1.2-1.5, 1e6 sites
# 1.37 s against 2.22 s (0.62); 20 iterations at every size. What made
# the difference (paired, alternated, at 1e6 unless said): index arrays
# read as unsigned views in every kernel (numba then drops the
# negative-index wraparound: the finest level's forward and backward
# sweeps 6.7 + 12.8 ms against 10.9 + 18.3 ms; the system build 42 against
# 70 ms, the hierarchy 0.13-0.15 against 0.19 s), the K-cycle's and FCG's
# dots accumulated in the backward sweep and the cycle's buffers
# allocated once (set-up and solve 0.68-0.70x), FCG's direction and update
# in one pass (0.94x), a level of one off-diagonal value swept without
# reading it (0.94x at 4e6; 2.5 % on the code before), the start checked
# by FCG itself and the basis grown only when used (~0.1 s at 1e6).
# Lost: the matrix values in float32 where that is exact (cycle 0.96x but
# the solve 1.01x at 1e6, 1.03x at 4e6: the conversions cost what the
# bytes saved), the K-cycle's combination and second right-hand side
# folded into the sweeps (cycle 1.18x slower), red-black ordering (sweeps
# no faster, 60 iterations with the aggregates of the permuted matrix), a
# symmetry check scanning one row per entry instead of two (no faster);
# a coarse-grid start was not built: the residual falls 0.71 -> 0.10 ->
# 0.014 in the first two iterations, then by 0.25-0.27 per iteration, so
# a start that costs about one iteration saves at most two. Earlier, on
# the 1e6-site square: a K-cycle on every level (1.3x slower: its
# coarse visits double per level), on none (a V-cycle with the optimal
# coarse step: 35 iterations, 2.3x), a K-cycle on the even levels (20
# iterations at rtol 1e-10 against 15), the hierarchy in float32 (no
# faster), Notay's skip of the second inner iteration (no faster), the
# matrix read four times per iteration (the sweeps, the residual
# and CG's product apart: the fused kernels are 1.44x faster), pyamg's own
# pairwise aggregation (104 iterations), smoothed aggregation without
# prolongation smoothing (W-cycle, 53), Ruge-Stueben with direct
# interpolation (setup 1.0 s, solve 2x) and MKL PARDISO's sparse Cholesky
# (one thread, factorisation and both solves: 0.65 / 4.85 s at 1e5 / 1e6
# sites against the multigrid's hierarchy and solve, 0.14 / 1.60 s, same
# run); two threads on the finest level's CG vector kernels (within the
# noise); earlier still, on Ruge-Stueben: smoothed aggregation in four
# settings and other Ruge-Stueben settings (symmetric strength theta 0.5,
# Jacobi, PMIS) slower. The tolerance: the positions land within ~5 rtol
# of the largest leader displacement (1e6 sites: 2.3e-14 from the
# 5302562 solution, 3.4e-11 from Ruge-Stueben's; rtol 1e-10 lands 8.8e-10
# away; catalogue cases at most 8.4e-12 and 9.9e-10 from LU); rtol 1e-10
# saves 4 of 20 iterations, but sits on the catalogue test's 1e-9 bound,
# so the default stays 1e-12.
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
    column whose start meets the tolerance is not iterated. The measurements
    behind it are in the comment above.
    """
    n = S.shape[0]
    multigrid = fast.load_multigrid()
    ml = _aggregation_hierarchy(multigrid, S)
    starts = _Starts(S)

    def solve(b):
        B = np.asarray(b, dtype=float).reshape(n, -1)
        if B.shape[1] <= 2:
            X = _solve_pair(ml, starts, B, rtol)
        else:
            X = _solve_levels(multigrid, ml, starts, B, rtol)
        return X.reshape(np.shape(b))

    solve.symmetric = True
    solve.hierarchy = ml
    return solve


def _aggregation_hierarchy(multigrid, S):
    """`multigrid.AggregationAMG` of S; ValueError where it is singular."""
    try:
        return multigrid.AggregationAMG(S)
    except RuntimeError as err:  # the coarsest level is singular
        raise ValueError(
            f"the fixed-point system is singular ({err}): some followers are not connected "
            "to any leader; accepted: a body whose every part touches a leader region"
        ) from None


class _Starts:
    """The starts of `_multigrid_solver`'s solves: an S-orthonormal basis
    of the constant and of the solutions found so far (rows `VT` = V^T,
    `SVT` = (S V)^T, `q` of them). The start of a right-hand side b is its
    Galerkin projection V V^T b (orthonormal: two solutions of nearly one
    direction made the Gram matrix singular to rounding). A solution joins
    the basis when the next start needs it (`basis`): a call of one level
    never pays for it (at 1e6 sites two S products and the Gram-Schmidt
    passes, ~0.1 s)."""

    #: At most this many basis vectors.
    CAP = 12

    def __init__(self, S):
        n = S.shape[0]
        self.S = S
        # stored as rows: numpy's products with slices of an F-ordered
        # (n, cap) array took 10x longer at 1e6 sites
        self.VT, self.SVT = np.empty((self.CAP, n)), np.empty((self.CAP, n))
        self.q = 0
        self.pending = []
        self.keep(np.ones(n))

    def basis(self) -> int:
        """The basis size, once the pending solutions have joined it."""
        while self.pending:
            self.keep(self.pending.pop(0))
        return self.q

    def keep(self, x: np.ndarray) -> None:
        """Add x's direction to the basis (unless full, or in its span already)."""
        j = self.q
        if j >= self.CAP:
            return
        S, VT, SVT = self.S, self.VT, self.SVT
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
        self.q += 1


def _check_converged(res, rtol) -> None:
    if not (res <= rtol).all():
        raise ValueError(
            "the fixed-point system did not converge under AMG (some followers may not be "
            "connected to any leader); accepted: method='lu'"
        )


def _solve_pair(ml, starts: _Starts, B: np.ndarray, rtol: float) -> np.ndarray:
    """x and y of one level together (one pass over the matrix for both),
    each from its start; FCG leaves a column whose start meets rtol as it
    is. The solutions join the basis pending."""
    k = starts.basis()
    VT = starts.VT
    x, its, res = ml.solve(B, x0=VT[:k].T @ (VT[:k] @ B), rtol=rtol, maxiter=200)
    _check_converged(res, rtol)
    starts.pending.extend(x[:, j].copy() for j in range(B.shape[1]) if np.any(x[:, j]))
    return x


def _solve_levels(multigrid, ml, starts: _Starts, B: np.ndarray, rtol: float) -> np.ndarray:
    """More columns (load levels): every column left starts from its
    projection on the basis (the residual from S V, no product with S;
    `multigrid._project`); those it solves are done, and of the others one
    is solved and joins the basis (a program's levels are multiples of one
    another: after the first, most are)."""
    X = np.empty_like(B)
    todo = np.arange(B.shape[1])
    while len(todo):
        k = starts.basis()
        ok, coef = multigrid._project(B, todo, starts.VT, starts.SVT, k, rtol, X)
        if ok.all():
            break
        j = int(np.flatnonzero(~ok)[0])
        x, its, res = ml.solve(B[:, todo[j]], x0=coef[j] @ starts.VT[:k], rtol=rtol, maxiter=200)
        _check_converged(res, rtol)
        X[:, todo[j]] = x
        if np.any(x):
            starts.pending.append(x)
        todo = np.delete(todo[~ok], 0)
    return X


def _ruge_stueben_solver(S, rtol):
    """pyamg's Ruge-Stueben hierarchy of S accelerated by BiCGSTAB, GMRES if
    BiCGSTAB stalls, one column at a time (the unsymmetric systems)."""
    n = S.shape[0]
    ones = np.ones(n)
    ml = pyamg.ruge_stuben_solver(S.tocsr())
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

    solve = columnwise(solve1)
    solve.symmetric = False
    return solve


def plain_solver(S, rtol, symmetric):
    """pyamg for the scaled fixed-point system (the plain twin of
    `solver`'s aggregation multigrid): smoothed aggregation as a CG
    preconditioner where S is symmetric (the constant its near-nullspace),
    Ruge-Stueben and BiCGSTAB where it is not. Each column starts from the
    constant that best explains it (exact for a common leader translation)."""
    if not symmetric:
        return solver(S, rtol, False)
    ml = pyamg.smoothed_aggregation_solver(S.tocsr(), symmetry="symmetric")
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

    solve = columnwise(solve1)
    solve.symmetric = True
    return solve


def columnwise(solve1):
    """solve(B) for B (n,) or (n, k) from a one-column solve."""

    def solve(b):
        b = np.asarray(b, dtype=float)
        if b.ndim == 1:
            return solve1(b)
        return np.stack([solve1(np.ascontiguousarray(b[:, q])) for q in range(b.shape[1])], axis=1)

    return solve

