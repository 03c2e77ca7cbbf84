"""P1 plane elasticity assembled straight into the condensed system (numba,
the ``[fast]`` extra).

One pass over the triangles computes each element matrix from the vertex
coordinates and sums it into the upper triangle of the free-DOF stiffness
matrix, CSR in the free-DOF numbering, while the columns of prescribed DOFs
go to the right-hand side: no element-matrix array, no COO triplets, no
slicing of a full matrix. The free-DOF numbering is the order of the free
DOFs in scikit-fem's interleaved one (vector DOF 2 k + c is component c of
vertex k), so the matrix equals ``triu(K[free][:, free])`` of
`linear.stiffness` and the right-hand side ``-K[free][:, fixed] @ values``.

Element matrix (area A, barycentric gradients g_s):
``K[(s, c), (t, d)] = A (lam g_sc g_td + mu g_sd g_tc + mu delta_cd g_s . g_t)``.

Its plain twin is `linear.stiffness` sliced to the free DOFs, which the
tests compare it with. Imported only where used (numba costs a process
about half a second to load): `linear.condensed_p1` for systems of
`linear.FUSED_MIN_DOFS` and more. Measured at 1.0e6 DOFs (ASTM Type I,
one solve with PARDISO, load 5-7): assembly 0.6-1.2 s against 11.9-14.2 s,
assembly and solve 12.4-15.4 s against 24.0-26.2 s.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...meshgraph import vertex_graph as _vertex_graph

_opts = dict(cache=True, nogil=True)


@njit(**_opts)
def _gradients(p, t, e, g):
    """Barycentric gradients g (3, 2) of triangle e; returns its area."""
    i0, i1, i2 = t[0, e], t[1, e], t[2, e]
    x0, y0 = p[0, i0], p[1, i0]
    x1, y1 = p[0, i1], p[1, i1]
    x2, y2 = p[0, i2], p[1, i2]
    det = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    inv = 1.0 / det
    g[0, 0], g[0, 1] = (y1 - y2) * inv, (x2 - x1) * inv
    g[1, 0], g[1, 1] = (y2 - y0) * inv, (x0 - x2) * inv
    g[2, 0], g[2, 1] = (y0 - y1) * inv, (x1 - x0) * inv
    return 0.5 * abs(det)


def vertex_graph(t, nv):
    """CSR (indptr, indices) of the vertex graph with self-loops, columns sorted."""
    return _vertex_graph(t, nv, True)


@njit(**_opts)
def upper_pattern(gptr, gind, free_of):
    """Upper-triangle CSR pattern (indptr, indices) over the free DOFs, and
    for each vertex-graph entry k and components (c, d) the position of that
    entry in it (-1 where a DOF is prescribed or the entry is below the
    diagonal)."""
    nv = len(gptr) - 1
    nf = 0
    for i in range(2 * nv):
        if free_of[i] >= 0:
            nf += 1
    indptr = np.zeros(nf + 1, np.int32)
    pos = np.full((len(gind), 2, 2), -1, np.int32)
    nnz = 0
    for v in range(nv):
        for c in range(2):
            i = free_of[2 * v + c]
            if i < 0:
                continue
            for k in range(gptr[v], gptr[v + 1]):
                w = gind[k]
                for d in range(2):
                    j = free_of[2 * w + d]
                    if j >= i:
                        pos[k, c, d] = nnz
                        nnz += 1
            indptr[i + 1] = nnz
    indices = np.empty(nnz, np.int32)
    for v in range(nv):
        for c in range(2):
            for k in range(gptr[v], gptr[v + 1]):
                for d in range(2):
                    q = pos[k, c, d]
                    if q >= 0:
                        indices[q] = free_of[2 * gind[k] + d]
    return indptr, indices, pos


@njit(**_opts)
def assemble(p, t, lam, mu, gptr, gind, pos, free_of, values, data, rhs):
    """Sum every element matrix into `data` (the upper pattern's values) and
    the prescribed columns into `rhs` (both zeroed by the caller)."""
    g = np.empty((3, 2))
    slot = np.empty((3, 3), np.int64)
    for e in range(t.shape[1]):
        A = _gradients(p, t, e, g)
        for a in range(3):
            v = t[a, e]
            for b in range(3):
                w = t[b, e]
                k = gptr[v]
                while gind[k] != w:
                    k += 1
                slot[a, b] = k
        for a in range(3):
            va = t[a, e]
            for b in range(3):
                vb = t[b, e]
                dot = g[a, 0] * g[b, 0] + g[a, 1] * g[b, 1]
                for c in range(2):
                    i = free_of[2 * va + c]
                    if i < 0:
                        continue
                    for d in range(2):
                        kab = A * (lam * g[a, c] * g[b, d] + mu * g[a, d] * g[b, c])
                        if c == d:
                            kab += A * mu * dot
                        j = free_of[2 * vb + d]
                        if j < 0:
                            rhs[i] -= kab * values[2 * vb + d]
                        else:
                            q = pos[slot[a, b], c, d]
                            if q >= 0:
                                data[q] += kab


@njit(**_opts)
def internal_forces(p, t, lam, mu, u, out):
    """out += K u (out zeroed by the caller), element by element."""
    g = np.empty((3, 2))
    for e in range(t.shape[1]):
        A = _gradients(p, t, e, g)
        exx = eyy = exy2 = 0.0  # strain: e_xx, e_yy and 2 e_xy
        for b in range(3):
            w = t[b, e]
            exx += g[b, 0] * u[2 * w]
            eyy += g[b, 1] * u[2 * w + 1]
            exy2 += g[b, 1] * u[2 * w] + g[b, 0] * u[2 * w + 1]
        tr = exx + eyy
        sxx = lam * tr + 2 * mu * exx
        syy = lam * tr + 2 * mu * eyy
        sxy = mu * exy2
        for a in range(3):
            v = t[a, e]
            out[2 * v] += A * (sxx * g[a, 0] + sxy * g[a, 1])
            out[2 * v + 1] += A * (sxy * g[a, 0] + syy * g[a, 1])
