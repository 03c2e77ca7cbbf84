"""Linear solvers for the condensed (Dirichlet-eliminated) systems.

`pardiso` is the sparse Cholesky factorisation of Intel MKL PARDISO
(``pypardiso`` brings the library; matrix type 2, SPD, upper triangle,
METIS nested-dissection order): the fastest here at every size measured.
`direct` is SuperLU (``scipy.sparse.linalg``): fine to a few 1e5 DOFs.
`amg` is pyamg smoothed aggregation with the three 2D rigid-body modes as
near-nullspace, used as a preconditioner for conjugate gradients: it holds
at 1e6 DOFs. `auto` is pardiso where MKL loads (`pardiso_available`), else
direct up to `DIRECT_LIMIT` free DOFs and amg above.

Measured on the benchmark's 1e6-DOF ASTM matrix (benchmarks/bench_fem.py,
691 750 free DOFs, 9.7e6 non-zeros, 2 cores, load 1-3): PARDISO analysis
1.8-2.1 s, factorisation 0.9 (2 threads) - 1.6 s (1 thread), solve 0.13 s;
AMG set-up and 29-35 CG iterations 17 s; SuperLU minutes. At 1.1e5 DOFs
PARDISO 0.25 s against SuperLU 0.45 s, and a new material of the same
pattern (the nu fit) 0.04 s against SuperLU's 0.37 s.
"""

from __future__ import annotations

import os

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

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


_MKL = []  # [pardiso, MKL_Set_Num_Threads_Local] once looked up, [None, None] where MKL does not load


def _pardiso_function():
    if not _MKL:
        try:
            import ctypes

            lib = _load_mkl_rt()
            f = lib.pardiso
            P, i32, vp = ctypes.POINTER, ctypes.c_int32, ctypes.c_void_p
            f.argtypes = [vp, P(i32), P(i32), P(i32), P(i32), P(i32), vp, vp, vp, vp, P(i32), vp, P(i32), vp, vp,
                          P(i32)]
            f.restype = None
            threads = lib.MKL_Set_Num_Threads_Local
            threads.argtypes, threads.restype = [ctypes.c_int], ctypes.c_int
            _MKL.extend([f, threads])
        except (ImportError, OSError, AttributeError):
            _MKL[:] = [None, None]
    return _MKL[0]


#: Below this many unknowns PARDISO runs on one thread: measured at 1.1e5
#: DOFs, 0.23 s for the analysis and factorisation on one thread and on two,
#: and idle OpenMP threads spin for a while after each call, taking the core
#: from other work (a second test worker, a sweep's other process).
PARDISO_THREADS_MIN = 200_000


def pardiso_threads(n: int) -> int | None:
    """The thread count PARDISO gets for `n` unknowns; None: MKL's own
    (MKL_NUM_THREADS is set, and respected).

    One below `PARDISO_THREADS_MIN`; above it, the cores the load leaves
    idle (``cpu_count + 1 - 1-minute load``, this process counted once),
    at least one: at 1.09e6 DOFs on 2 cores, two threads factorised in
    0.9 s against 1.6 s at load 1, but took 5.0 s against 2.9 s for the
    analysis and factorisation at load 3-4 (benchmarks/bench_fem.py).
    """
    if "MKL_NUM_THREADS" in os.environ:
        return None
    cores = os.cpu_count() or 1
    if n < PARDISO_THREADS_MIN or cores == 1:
        return 1
    try:
        load = os.getloadavg()[0]
    except OSError:
        return cores
    return int(min(cores, max(1, round(cores + 1 - load))))


def _env_threads() -> int:
    """MKL_NUM_THREADS as a count (0: not set or not a number)."""
    try:
        return max(0, int(os.environ.get("MKL_NUM_THREADS", "0").split(",")[0]))
    except ValueError:
        return 0


def _load_mkl_rt():
    """MKL's runtime library: where the mkl wheel puts it (``sys.prefix/lib``),
    else where pypardiso finds it (its search runs ``find_library``, whose
    subprocesses cost a process 0.3-0.6 s)."""
    import ctypes
    import glob
    import sys

    path = os.environ.get("PYPARDISO_MKL_RT")
    for candidate in ([path] if path else []) + sorted(glob.glob(os.path.join(sys.prefix, "lib", "libmkl_rt.so*")),
                                                       key=len):
        try:
            return ctypes.CDLL(candidate)
        except OSError:
            pass
    import pypardiso

    return pypardiso.PyPardisoSolver().libmkl


def pardiso_available() -> bool:
    """Whether MKL PARDISO loads here (``pypardiso`` installed with its MKL)."""
    return _pardiso_function() is not None


def resolve_method(method: str, n: int) -> str:
    """The solver `auto` stands for at `n` free DOFs (other names unchanged)."""
    check_method(method)
    if method != "auto":
        return method
    if pardiso_available():
        return "pardiso"
    return "direct" if n <= DIRECT_LIMIT else "amg"


class NotPositiveDefinite(RuntimeError):
    """PARDISO's Cholesky met a zero or negative pivot."""


class Pardiso:
    """MKL PARDISO Cholesky factorisation of an SPD matrix (matrix type 2).

    `upper` is the matrix's upper triangle, diagonal included, as CSR with
    sorted column indices (`upper_triangle` makes one). The analysis
    (METIS ordering, symbolic factorisation) is done once; `refactorise`
    takes new values on the same pattern (a new material) and skips it.
    Raises `NotPositiveDefinite` if a pivot is not positive. Threads:
    `pardiso_threads`, chosen once per matrix (MKL_NUM_THREADS, where set,
    is respected).
    """

    def __init__(self, upper: sp.csr_matrix):
        f = _pardiso_function()
        if f is None:
            raise ValueError("solver 'pardiso' needs MKL PARDISO: pip install pypardiso (x86-64 only)")
        n = upper.shape[0]
        self._f, self.n = f, n
        self._pt = np.zeros(64, dtype=np.int64)  # PARDISO's handle: its memory until phase -1
        self._iparm = ip = np.zeros(64, dtype=np.int32)
        ip[0] = 1  # these parameters, not the defaults
        ip[1] = 2  # METIS nested dissection
        ip[7] = 0  # iterative refinement only where pivots were perturbed (never for SPD)
        ip[34] = 1  # zero-based indices: scipy's CSR as it is
        self._perm = np.zeros(n, dtype=np.int32)
        self._indptr = np.ascontiguousarray(upper.indptr, dtype=np.int32)
        self._indices = np.ascontiguousarray(upper.indices, dtype=np.int32)
        self._data = np.ascontiguousarray(upper.data, dtype=np.float64)
        self.threads = pardiso_threads(n)
        # conditional numerical reproducibility: on a given thread count the
        # factors are the same bits from run to run (without it, 2 threads
        # gave answers 2e-13 apart in 4 of 12 repeats on one matrix)
        ip[33] = self.threads if self.threads is not None else _env_threads()
        self._call(11)
        self._call(22)

    def _call(self, phase: int, b: np.ndarray | None = None) -> np.ndarray | None:
        import ctypes

        i32 = ctypes.c_int32
        if b is None:
            b = x = np.zeros(1)
            nrhs = 1
        else:
            x = np.zeros_like(b)
            nrhs = 1 if b.ndim == 1 else b.shape[1]
        err = i32(0)
        threads = self.threads
        if threads is not None:
            _MKL[1](threads)
        try:
            self._f(self._pt.ctypes.data, ctypes.byref(i32(1)), ctypes.byref(i32(1)), ctypes.byref(i32(2)),
                    ctypes.byref(i32(phase)), ctypes.byref(i32(self.n)), self._data.ctypes.data,
                    self._indptr.ctypes.data, self._indices.ctypes.data, self._perm.ctypes.data,
                    ctypes.byref(i32(nrhs)), self._iparm.ctypes.data, ctypes.byref(i32(0)), b.ctypes.data,
                    x.ctypes.data, ctypes.byref(err))
        finally:
            if threads is not None:
                _MKL[1](0)  # back to the global setting
        if err.value == -4:
            raise NotPositiveDefinite("PARDISO: zero or negative pivot, the matrix is not positive definite")
        if err.value != 0:
            raise RuntimeError(f"PARDISO phase {phase} failed with error {err.value}")
        return x

    def refactorise(self, data: np.ndarray) -> None:
        """Factorise the matrix of the same pattern with values `data`."""
        data = np.ascontiguousarray(data, dtype=np.float64)
        if data.shape != self._data.shape:
            raise ValueError(f"refactorise needs {self._data.shape[0]} values, got shape {data.shape}")
        self._data = data
        self._call(22)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """x with A x = b, b of shape (n,) or (n, k)."""
        b = np.asarray(b, dtype=float)
        if b.shape[0] != self.n:
            raise ValueError(f"right-hand side has {b.shape[0]} rows, the matrix {self.n}")
        if b.size == 0:
            return np.zeros_like(b)
        return np.ascontiguousarray(self._call(33, np.asfortranarray(b)))

    def __del__(self):
        try:
            if self._pt.any():
                self._call(-1)
        except Exception:  # interpreter shutdown: the process's memory goes anyway
            pass


def upper_triangle(A: sp.spmatrix) -> sp.csr_matrix:
    """The upper triangle of A, diagonal included, CSR with sorted indices
    (A itself where it is one already: the fused P1 assembly's parts)."""
    if sp.isspmatrix_csr(A) and A.has_sorted_indices:
        rows = np.repeat(np.arange(A.shape[0], dtype=A.indices.dtype), np.diff(A.indptr))
        if (A.indices >= rows).all():
            return A
    U = sp.triu(A, format="csr")
    U.sort_indices()
    return U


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
            import pyamg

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
