"""Linear 2D isotropic elasticity.

``K = lam K_lam + mu K_mu`` with ``K_lam = int div u div v`` and
``K_mu = int 2 eps(u):eps(v)``: both parts are assembled once per mesh, so a
new Poisson ratio costs a sparse sum, not a re-assembly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from . import fast
from .assembly import Assembler, Space


@dataclass(frozen=True)
class StiffnessParts:
    """K_lam and K_mu (CSR, n_dofs x n_dofs) of one space."""

    K_lam: sp.csr_matrix
    K_mu: sp.csr_matrix

    def combine(self, lam: float, mu: float) -> sp.csr_matrix:
        """The stiffness matrix of the material (lam, mu)."""
        a, b = self.K_lam, self.K_mu
        if a.indices is b.indices or (a.nnz == b.nnz and np.array_equal(a.indptr, b.indptr)
                                      and np.array_equal(a.indices, b.indices)):
            return sp.csr_matrix((lam * a.data + mu * b.data, a.indices, a.indptr), shape=a.shape)
        return (lam * a + mu * b).tocsr()


def stiffness_parts(space: Space) -> StiffnessParts:
    """Assemble K_lam and K_mu (the element integrals are exact)."""
    # G(j, l)[s, t, e] = int dphi_s/dx_j dphi_t/dx_l over element e, one (j, l) at a time
    # (the whole (2, 2, n, n, ne) array was the assembly's peak memory)
    dphi, dx = space.dphi, space.dx

    def G(j, l):
        return np.einsum("seq,teq,eq->ste", dphi[:, j], dphi[:, l], dx, optimize=True)

    trace = G(0, 0) + G(1, 1)
    asm = Assembler(space)
    # block (c, d): test component c, trial component d.
    # div u div v -> dphi_s/dx_c dphi_t/dx_d;
    # 2 eps(u):eps(v) = grad u : grad v + grad u : grad v^T -> delta_cd trace + dphi_s/dx_d dphi_t/dx_c
    K_lam = asm.matrix_from_blocks(lambda c, d: G(c, d))
    K_mu = asm.matrix_from_blocks(lambda c, d: G(d, c) + trace if c == d else G(d, c))
    # one assembler, one sparsity pattern for both: a material costs one vector operation
    return StiffnessParts(K_lam, K_mu)


def stiffness(space: Space, lam: float, mu: float) -> sp.csr_matrix:
    """The stiffness matrix of one material, assembled directly: the same
    matrix as ``stiffness_parts(space).combine(lam, mu)`` without holding
    both parts (a single solve at 1e6 DOFs needs one matrix less at its peak)."""
    dphi, dx = space.dphi, space.dx

    def G(j, l):
        return np.einsum("seq,teq,eq->ste", dphi[:, j], dphi[:, l], dx, optimize=True)

    asm = Assembler(space)
    # one element array at a time beside the one being summed (each is
    # 8 n^2 bytes per element): G(1, 0) is G(0, 1) with s and t swapped
    trace = G(0, 0)
    trace += G(1, 1)
    trace *= mu

    def block(c, d):
        if c == d:
            b = G(c, c)
            b *= lam + mu
            b += trace
            return b
        g = G(0, 1)
        b = lam * (g if c == 0 else g.transpose(1, 0, 2))
        b += mu * (g.transpose(1, 0, 2) if c == 0 else g)
        return b

    return asm.matrix_from_blocks(block)


def strain(space: Space, u: np.ndarray) -> np.ndarray:
    """Small strain (2, 2, ne, nq) of DOF vector u."""
    g = space.gradient(u)
    return 0.5 * (g + g.transpose(1, 0, 2, 3))


def stress(eps: np.ndarray, lam: float, mu: float) -> np.ndarray:
    """In-plane stress ``lam tr(eps) I + 2 mu eps`` (2, 2, ...)."""
    tr = eps[0, 0] + eps[1, 1]
    return lam * tr * np.eye(2).reshape(2, 2, *([1] * (eps.ndim - 2))) + 2 * mu * eps


def energy_density(eps: np.ndarray, lam: float, mu: float) -> np.ndarray:
    """Strain energy density ``lam/2 tr(eps)^2 + mu eps:eps``."""
    tr = eps[0, 0] + eps[1, 1]
    return 0.5 * lam * tr * tr + mu * np.einsum("ij...,ij...->...", eps, eps)


#: From this many DOFs a linear P1 system is assembled straight into its
#: condensed form (`condensed_p1`, numba) where numba is installed: below
#: it loading numba (about 0.5 s for a process) costs more than the
#: vectorised assembly it spares.
FUSED_MIN_DOFS = 200_000


def _fast_p1():
    """`fem.fast.p1_assembly`, or None where numba is not installed."""
    found = fast.compiled()
    return None if found is None else found.p1_assembly


def fused_p1(space: Space) -> bool:
    """Whether `space`'s system is assembled by the fused P1 kernels: P1,
    at least `FUSED_MIN_DOFS` DOFs, numba installed (else the plain
    assembly, `stiffness_parts` / `stiffness`, serves)."""
    return space.order == 1 and space.n_dofs >= FUSED_MIN_DOFS and _fast_p1() is not None


#: The unit materials (lam, mu) whose stiffness matrices are K_lam and K_mu.
UNIT_PARTS = ((1.0, 0.0), (0.0, 1.0))


def symmetric_from_upper(uppers) -> list[sp.csr_matrix]:
    """The full symmetric CSR matrices (columns sorted, explicit zeros kept)
    of upper triangles (diagonal included, columns sorted) that share one
    pattern; the results share one pattern too (scipy's sums would drop
    entries that happen to be zero in one part and not the other)."""
    U0 = uppers[0]
    n = U0.shape[0]
    rows = np.repeat(np.arange(n), np.diff(U0.indptr))
    cols = U0.indices
    strict = cols > rows
    # row i of the full matrix: the strict upper entries of column i
    # (transposed, their columns ascending), then row i of the upper triangle
    t_rows, t_cols = cols[strict], rows[strict]
    order = np.lexsort((t_cols, t_rows))
    t_rows, t_cols = t_rows[order], t_cols[order]
    n_t = np.bincount(t_rows, minlength=n)
    n_u = np.diff(U0.indptr)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(n_t + n_u, out=indptr[1:])
    start_t = np.repeat(indptr[:-1], n_t) + (np.arange(len(t_rows)) - np.repeat(np.cumsum(n_t) - n_t, n_t))
    start_u = np.repeat(indptr[:-1] + n_t, n_u) + (np.arange(len(cols)) - np.repeat(U0.indptr[:-1], n_u))
    indices = np.empty(indptr[-1], dtype=U0.indices.dtype)
    indices[start_t] = t_cols
    indices[start_u] = cols
    out = []
    for U in uppers:
        if not (np.array_equal(U.indptr, U0.indptr) and np.array_equal(U.indices, U0.indices)):
            raise ValueError("symmetric_from_upper needs upper triangles of one pattern")
        data = np.empty(indptr[-1])
        data[start_t] = U.data[strict][order]
        data[start_u] = U.data
        A = sp.csr_matrix((data, indices, indptr), shape=U.shape)
        A.has_sorted_indices = True
        out.append(A)
    return out


@dataclass(frozen=True)
class CondensedP1:
    """The free-DOF system of P1 elasticity with prescribed DOFs eliminated.

    upper : CSR upper triangle (diagonal included, columns sorted) of
        ``K[free][:, free]``.
    rhs : (n_free,) ``-K[free][:, fixed] @ values``.
    free : (n_free,) the free DOFs, ascending (scikit-fem's interleaved numbering).
    """

    upper: sp.csr_matrix
    rhs: np.ndarray
    free: np.ndarray


def condensed_p1(mesh, lam: float, mu: float, fixed: np.ndarray, values: np.ndarray) -> CondensedP1:
    """Assemble the P1 stiffness of material (lam, mu) on `mesh` straight into
    its condensed system (numba, `fem.fast.p1_assembly`): the same matrix and
    right-hand side as slicing `stiffness`, without the full matrix.
    ImportError where numba is not installed (`fused_p1` says)."""
    k = _fast_p1()
    if k is None:
        raise ImportError("the fused P1 assembly needs numba: pip install \".[fast]\"")
    p = np.ascontiguousarray(mesh.p, dtype=np.float64)
    t = np.asarray(mesh.t)
    # triangles in the order of their lowest vertex: the sums then walk the
    # matrix rows nearly in order (Triangle numbers its vertices in insertion
    # order; measured 0.31 against 0.55 s for the assembly at 1e6 DOFs)
    t = np.ascontiguousarray(t[:, np.argsort(t.min(axis=0), kind="stable")], dtype=np.int32)
    n = 2 * p.shape[1]
    fixed = np.asarray(fixed, dtype=np.int64)
    free_of = np.zeros(n, dtype=np.int32)
    free_of[fixed] = -1
    free = np.flatnonzero(free_of == 0)
    free_of[free] = np.arange(len(free), dtype=np.int32)
    vals = np.zeros(n)
    vals[fixed] = values
    gptr, gind = k.vertex_graph(t, p.shape[1])
    indptr, indices, pos = k.upper_pattern(gptr, gind, free_of)
    data = np.zeros(len(indices))
    rhs = np.zeros(len(free))
    k.assemble(p, t, float(lam), float(mu), gptr, gind, pos, free_of, vals, data, rhs)
    del pos
    upper = sp.csr_matrix((data, indices, indptr), shape=(len(free), len(free)))
    upper.has_sorted_indices = True
    return CondensedP1(upper, rhs, free)


def internal_forces_p1(mesh, lam: float, mu: float, u: np.ndarray) -> np.ndarray:
    """K u (n_dofs,) of P1 elasticity on `mesh`, element by element (numba;
    ImportError where it is not installed)."""
    k = _fast_p1()
    if k is None:
        raise ImportError("the fused P1 kernels need numba: pip install \".[fast]\"")
    out = np.zeros(2 * mesh.p.shape[1])
    k.internal_forces(np.ascontiguousarray(mesh.p, dtype=np.float64), np.ascontiguousarray(mesh.t, dtype=np.int32),
                      float(lam), float(mu), np.ascontiguousarray(u, dtype=np.float64), out)
    return out
