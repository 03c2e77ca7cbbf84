"""Linear solvers for the condensed (Dirichlet-eliminated) systems.

`pardiso` is the sparse Cholesky factorisation of Intel MKL PARDISO
(`pbd_vs_fem.fast.pardiso`, optional: ``pypardiso``, the ``[fast]``
extra, brings the library; matrix type 2, SPD, upper triangle, METIS
nested-dissection order). `direct` is SuperLU (``scipy.sparse.linalg``):
fine to a few 1e5 DOFs. `amg` is pyamg smoothed aggregation with the
three 2D rigid-body modes as near-nullspace, used as a preconditioner for
conjugate gradients: it holds at 1e6 DOFs. `auto` is pardiso where it
loads (`pardiso_available`), else direct up to `DIRECT_LIMIT` free DOFs
and amg above: direct and amg are the plain twins.

What PARDISO gains on the commands (paired, alternated, 2 cores at load
5-8): the main job, ``compare astm_square`` (16 000 unknowns, 20 ν), 12.3 /
12.4 / 15.9 s against 14.1 / 13.4 / 13.6 s without pypardiso (median ratio
1.08, its FEM time 0.4 s either way: within 1.5x, the same numbers to 1e-9,
tests/fem/test_default_install.py); one P1 solve at 1.0e6 DOFs, 12-14 s
for the factorisation and solve against 30 s for AMG-CG (2.5x: kept).

Measured on the benchmark's 1e6-DOF ASTM matrix (benchmarks/bench_fem.py,
691 750 free DOFs, 9.7e6 non-zeros, 2 cores, load 1-3): PARDISO analysis
1.8-2.1 s, factorisation 0.9 (2 threads) - 1.6 s (1 thread), solve 0.13 s;
AMG set-up and 29-35 CG iterations 17 s; SuperLU minutes. At 1.1e5 DOFs
PARDISO 0.25 s against SuperLU 0.45 s, and a new material of the same
pattern (the nu fit) 0.04 s against SuperLU's 0.37 s.
"""

from __future__ import annotations

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..fast.pardiso import NotPositiveDefinite, Pardiso, pardiso_available, upper_triangle

METHODS = ("auto", "direct", "amg", "pardiso")
#: Measured (benchmarks/bench_fem.py, ASTM Type I, P1, one solve): SuperLU's
#: factorisation and solve against the AMG set-up and CG take 0.45 vs 3.4 s
#: at 1.1e5 DOFs (load 4) and 3.0 vs 7.8 s at 3.2e5 (load 6), at 1520 and 1760 B/DOF against
#: 940 and 960; at 1e6 SuperLU's fill takes minutes and many GiB. Direct up
#: to 2e5 free DOFs: several times faster where its memory is still small.
DIRECT_LIMIT = 200_000


def check_method(method: str) -> None:
    """Raise ValueError unless `method` is one of `METHODS`."""
    if method not in METHODS:
        raise ValueError(f"unknown solver {method!r}; accepted: {', '.join(METHODS)}")


def resolve_method(method: str, n: int) -> str:
    """The solver `auto` stands for at `n` free DOFs (other names unchanged)."""
    check_method(method)
    if method != "auto":
        return method
    if pardiso_available():
        return "pardiso"
    return "direct" if n <= DIRECT_LIMIT else "amg"


def rigid_body_modes(doflocs: np.ndarray) -> np.ndarray:
    """(n_dofs, 3) translations x, y and the rotation about the centroid.

    `doflocs` (n_dofs, 2) are the DOF locations in scikit-fem's interleaved
    numbering (even DOFs x-components, odd y-components).
    """
    n = len(doflocs)
    comp = np.arange(n) % 2
    xy = doflocs - doflocs.mean(axis=0)
    B = np.zeros((n, 3))
    B[comp == 0, 0] = 1.0
    B[comp == 1, 1] = 1.0
    B[comp == 0, 2] = -xy[comp == 0, 1]
    B[comp == 1, 2] = xy[comp == 1, 0]
    return B


class Factorised:
    """A reusable solver for one SPD matrix A (free DOFs only).

    ``solve(b)`` accepts b of shape (n,) or (n, k). The AMG path stops CG
    at relative residual `tol`. ``upper=True``: A is given by its upper
    triangle (CSR, sorted columns), as PARDISO takes it.
    """

    def __init__(self, A: sp.spmatrix, method: str = "auto", near_nullspace: np.ndarray | None = None,
                 tol: float = 1e-8, upper: bool = False):
        n = A.shape[0]
        method = resolve_method(method, n)
        self.tol = tol
        self.iterations: list[int] = []
        if method == "pardiso":
            try:
                self._chol = Pardiso(A if upper else upper_triangle(A))
            except NotPositiveDefinite:  # an indefinite tangent: the pivoting LU below
                method = "direct"
        if upper and method != "pardiso":  # A is the upper triangle (`upper`): the others need all of it
            A = (A + sp.triu(A, k=1).T).tocsr()
        self.method = method
        if method == "pardiso":
            pass
        elif method == "direct":
            self._lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A",
                                 options=dict(SymmetricMode=True, DiagPivotThresh=0.01))
        else:
            B = near_nullspace if near_nullspace is not None else np.ones((n, 1))
            self._A = A.tocsr()
            # local (Gershgorin-type) weighting of the prolongation smoother
            # spares the Arnoldi spectral-radius estimates that dominate the
            # default setup; the coarsest level is factorised, not pseudo-inverted
            self._ml = pyamg.smoothed_aggregation_solver(
                self._A, B=B, symmetry="symmetric", smooth=("jacobi", {"weighting": "local"}),
                coarse_solver="splu",
            )
            self._M = self._ml.aspreconditioner(cycle="V")

    def with_matrix(self, A: sp.spmatrix, maxiter: int = 200) -> "Factorised":
        """An AMG solver for another matrix A of the same pattern that keeps
        this one's hierarchy as CG's preconditioner (a nearby material: the
        set-up is reused, CG stops at the same `tol`). Its solve raises
        RuntimeError if CG needs more than `maxiter` iterations."""
        if self.method != "amg":
            raise ValueError(f"with_matrix needs the 'amg' method, this solver is {self.method!r}")
        other = object.__new__(Factorised)
        other.__dict__.update(self.__dict__)
        other._A, other.iterations, other._maxiter = A.tocsr(), [], maxiter
        return other

    def _solve1(self, b: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        if self.method == "pardiso":
            return self._chol.solve(b)
        if self.method == "direct":
            return self._lu.solve(b)
        if not np.any(b):
            return np.zeros_like(b)
        count = [0]

        def cb(_):
            count[0] += 1

        maxiter = getattr(self, "_maxiter", 1000)
        x, info = spla.cg(self._A, b, x0=x0, rtol=self.tol, atol=0.0, M=self._M, maxiter=maxiter, callback=cb)
        if info != 0:
            raise RuntimeError(f"AMG-preconditioned CG did not converge in {count[0]} iterations")
        self.iterations.append(count[0])
        return x

    def solve(self, b: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """x with A x = b; `x0` (same shape as b) starts CG on the AMG path."""
        b = np.asarray(b, dtype=float)
        if b.ndim == 1:
            return self._solve1(b, x0)
        if self.method == "pardiso":
            return self._chol.solve(b)
        if self.method == "direct":
            return self._lu.solve(np.asfortranarray(b))
        return np.column_stack([self._solve1(b[:, k], None if x0 is None else x0[:, k]) for k in range(b.shape[1])])


class OrderedFamily:
    """Direct factorisations of ``lam A + mu C`` for many (lam, mu): the
    matrices share one pattern, so they share one fill-reducing ordering.

    The first factorisation finds it (SuperLU's minimum degree on A + A^T,
    as `Factorised`); the two parts are then permuted once, and every later
    material is a vector sum of their data factorised in that order, with no
    ordering pass. `A` and `C` must have the same pattern (CSR or CSC).
    """

    def __init__(self, A: sp.spmatrix, C: sp.spmatrix):
        self.A, self.C = A.tocsc(), C.tocsc()
        if not (np.array_equal(self.A.indptr, self.C.indptr) and np.array_equal(self.A.indices, self.C.indices)):
            raise ValueError("OrderedFamily needs two matrices of one sparsity pattern")
        self._q = None  # the ordering: row and column i of the factorised matrix are q[i]
        self.orderings = 0

    def factorise(self, lam: float, mu: float):
        """A solver (``solve(b)``, b of shape (n,) or (n, k)) for lam A + mu C."""
        a, c = (self.A, self.C) if self._q is None else self._parts
        K = sp.csc_matrix((lam * a.data + mu * c.data, a.indices, a.indptr), shape=a.shape)
        if self._q is None:
            lu = spla.splu(K, permc_spec="MMD_AT_PLUS_A", options=dict(SymmetricMode=True, DiagPivotThresh=0.01))
            self.orderings += 1
            if np.array_equal(lu.perm_r, lu.perm_c):  # no off-diagonal pivot: the order is symmetric
                q = np.argsort(lu.perm_c)
                self._q = q
                self._parts = tuple(M[q][:, q].tocsc() for M in (self.A, self.C))
                for M in self._parts:
                    M.sort_indices()
            return _Solver(lu, None)
        lu = spla.splu(K, permc_spec="NATURAL", options=dict(SymmetricMode=True, DiagPivotThresh=0.01))
        return _Solver(lu, self._q)


class PardisoFamily:
    """`OrderedFamily`'s interface on PARDISO: the analysis (ordering and
    symbolic factorisation) of the first material serves every later one,
    which costs a numerical factorisation only.

    One factorisation is held at a time: a solver returned by `factorise`
    serves until the next call (it raises RuntimeError after it). A matrix
    that is not positive definite is factorised by SuperLU instead.
    """

    def __init__(self, A: sp.spmatrix, C: sp.spmatrix):
        a, c = upper_triangle(A), upper_triangle(C)
        if not (np.array_equal(a.indptr, c.indptr) and np.array_equal(a.indices, c.indices)):
            raise ValueError("PardisoFamily needs two matrices of one sparsity pattern")
        self._a, self._c = a, c
        self._chol: Pardiso | None = None
        self.orderings = 0
        self.generation = 0

    def factorise(self, lam: float, mu: float):
        """A solver (``solve(b)``, b of shape (n,) or (n, k)) for lam A + mu C."""
        data = lam * self._a.data + mu * self._c.data
        self.generation += 1
        try:
            if self._chol is None:
                self._chol = Pardiso(sp.csr_matrix((data, self._a.indices, self._a.indptr), shape=self._a.shape))
                self.orderings += 1
            else:
                self._chol.refactorise(data)
        except NotPositiveDefinite:
            self._chol = None
            U = sp.csr_matrix((data, self._a.indices, self._a.indptr), shape=self._a.shape)
            full = (U + sp.triu(U, k=1).T).tocsc()
            lu = spla.splu(full, permc_spec="MMD_AT_PLUS_A", options=dict(SymmetricMode=True, DiagPivotThresh=0.01))
            return _Solver(lu, None)
        return _FamilyMember(self, self.generation)


class _FamilyMember:
    def __init__(self, family: PardisoFamily, generation: int):
        self._family, self._generation = family, generation

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self._family.generation != self._generation:
            raise RuntimeError("this factorisation was replaced by a later factorise() of its family")
        return self._family._chol.solve(b)


class _Solver:
    """x = K^-1 b through an LU of K[q][:, q] (q None: of K itself)."""

    def __init__(self, lu, q):
        self._lu, self._q = lu, q

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=float)
        if self._q is None:
            return self._lu.solve(np.asfortranarray(b) if b.ndim == 2 else b)
        y = self._lu.solve(np.asfortranarray(b[self._q]) if b.ndim == 2 else b[self._q])
        x = np.empty_like(y)
        x[self._q] = y
        return x


def solve_dirichlet(K: sp.csr_matrix, f: np.ndarray, fixed: np.ndarray, values: np.ndarray,
                    method: str = "auto", doflocs: np.ndarray | None = None) -> np.ndarray:
    """Solve ``K u = f`` with ``u[fixed] = values``; returns the full u.

    `doflocs` (n_dofs, 2) gives the AMG its rigid-body near-nullspace.
    """
    check_method(method)
    n = K.shape[0]
    free = np.setdiff1d(np.arange(n), fixed)
    u = np.zeros(n)
    u[fixed] = values
    Kff = K[free][:, free]
    b = f[free] - K[free][:, fixed] @ values
    B = rigid_body_modes(doflocs)[free] if doflocs is not None else None
    u[free] = Factorised(Kff, method, B).solve(b)
    return u
