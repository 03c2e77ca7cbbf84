"""MKL PARDISO's sparse Cholesky factorisation, shared by the FEM solvers
(`fem.solvers`) and the PBD equilibria (`pbd.engine`): a module of its own
so that neither imports the other.

Optional: ``pypardiso`` (the ``[fast]`` extra) brings the library, MKL's
runtime, which is loaded here directly where pypardiso is installed; the
matrix is handed over as its upper triangle (matrix type 2: real
symmetric positive definite), METIS nested-dissection order, zero-based
CSR. Where pypardiso is not installed (or MKL does not load),
`pardiso_available` is False and the callers use their plain twins,
SuperLU or pyamg.
"""

from __future__ import annotations

import ctypes
import glob
import importlib.util
import os
import sys

import numpy as np
import scipy.sparse as sp

_MKL = []  # [pardiso, MKL_Set_Num_Threads_Local] once looked up, [None, None] where MKL does not load


def _pardiso_function():
    if not _MKL:
        try:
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

    One below `PARDISO_THREADS_MIN`, every core above it: a count fixed by
    the size and the machine, never by its load, so that a result is the
    same bits whatever else runs (reproducibility, iparm[33], holds on one
    thread count; another count moves the last digits). At 1.09e6 DOFs on
    2 cores two threads factorised in 0.9 s against 1.6 s at load 1, and
    took 5.0 s against 2.9 s at load 3-4 (benchmarks/bench_fem.py): set
    MKL_NUM_THREADS=1 on a loaded machine.
    """
    if "MKL_NUM_THREADS" in os.environ:
        return None
    cores = os.cpu_count() or 1
    return 1 if n < PARDISO_THREADS_MIN else cores


def _env_threads() -> int:
    """MKL_NUM_THREADS as a count (0: not set or not a number)."""
    try:
        return max(0, int(os.environ.get("MKL_NUM_THREADS", "0").split(",")[0]))
    except ValueError:
        return 0


def _pypardiso_installed() -> bool:
    """Whether pypardiso can be imported (without importing it: 0.3 s)."""
    try:
        return importlib.util.find_spec("pypardiso") is not None
    except (ImportError, ValueError):  # ValueError: sys.modules["pypardiso"] is None (hidden)
        return False


def _load_mkl_rt():
    """MKL's runtime library where pypardiso is installed: where the mkl
    wheel puts it (``sys.prefix/lib``), else where pypardiso finds it (its
    search runs ``find_library``, whose subprocesses cost a process 0.3-0.6
    s). ImportError without pypardiso."""
    if not _pypardiso_installed():
        raise ImportError("pypardiso is not installed")
    path = os.environ.get("PYPARDISO_MKL_RT")
    for candidate in ([path] if path else []) + sorted(glob.glob(os.path.join(sys.prefix, "lib", "libmkl_rt.so*")),
                                                       key=len):
        try:
            return ctypes.CDLL(candidate)
        except OSError:
            pass
    import pypardiso  # lazy: optional (the [fast] extra), and 0.34 s of start-up

    return pypardiso.PyPardisoSolver().libmkl


def pardiso_available() -> bool:
    """Whether MKL PARDISO loads here (``pypardiso`` installed with its MKL)."""
    return _pardiso_function() is not None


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
            raise ValueError("solver 'pardiso' needs MKL PARDISO: pip install \".[fast]\" (pypardiso, x86-64 only)")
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
