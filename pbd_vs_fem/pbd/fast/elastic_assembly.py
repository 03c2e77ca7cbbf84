"""Compiled assembly of the elastic rule's stiffness (numba).

`elastic.stiffness` on large bodies: the same `Stiffness` (the stencil
pairs j -> k in the same order, rows ascending and columns ascending
within a row; the same undirected edge numbering; the same 2x2 blocks to
rounding, summed triangle by triangle instead of by `np.bincount`) in
O(T) passes over the weighted triangles, with no (T, 3, 3, 2, 2) element
array and no sort of all pair keys (`np.unique` over 6 T keys).

numba is imported by this module only: `elastic.stiffness` loads it from
`ASSEMBLY_MIN_SITES` body sites on, where the compiled passes win back
the import (see there).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

from ...meshgraph import vertex_graph


def _pairs(t, nb):
    """Stencil pairs of triangles t (T, 3): CSR (ptr (nb + 1,), cols) of
    every row's distinct neighbours, columns ascending."""
    ptr, cols = vertex_graph(t.T, nb, False)
    return ptr, cols.astype(np.int64)


@njit(inline="always")
def _find(cols, lo, hi, k):
    """Position of column k in cols[lo:hi] (ascending; k is there)."""
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if cols[mid] <= k:
            lo = mid
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True)
def _blocks(t, w, p, lam, mu, uptr, cols, nb):
    """Diagonal blocks (nb, 2, 2) and pair blocks (P, 2, 2) of the P1
    stiffness: K_{ia,jb} = A (lam g_ia g_jb + mu (delta_ab g_i.g_j + g_ib g_ja)),
    A the triangle's area times its weight, g_i the gradient of node i's
    hat function."""
    diag = np.zeros((nb, 2, 2))
    blocks = np.zeros((cols.shape[0], 2, 2))
    gx = np.empty(3)
    gy = np.empty(3)
    for e in range(t.shape[0]):
        i0 = t[e, 0]
        i1 = t[e, 1]
        i2 = t[e, 2]
        x0 = p[i0, 0]
        y0 = p[i0, 1]
        x1 = p[i1, 0]
        y1 = p[i1, 1]
        x2 = p[i2, 0]
        y2 = p[i2, 1]
        a2 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        gx[0] = (y1 - y2) / a2
        gx[1] = (y2 - y0) / a2
        gx[2] = (y0 - y1) / a2
        gy[0] = (x2 - x1) / a2
        gy[1] = (x0 - x2) / a2
        gy[2] = (x1 - x0) / a2
        area = 0.5 * abs(a2) * w[e]
        for a in range(3):
            i = t[e, a]
            for b in range(3):
                j = t[e, b]
                dot = gx[a] * gx[b] + gy[a] * gy[b]
                k00 = area * (lam * gx[a] * gx[b] + mu * (dot + gx[a] * gx[b]))
                k01 = area * (lam * gx[a] * gy[b] + mu * gy[a] * gx[b])
                k10 = area * (lam * gy[a] * gx[b] + mu * gx[a] * gy[b])
                k11 = area * (lam * gy[a] * gy[b] + mu * (dot + gy[a] * gy[b]))
                if a == b:
                    diag[i, 0, 0] += k00
                    diag[i, 0, 1] += k01
                    diag[i, 1, 0] += k10
                    diag[i, 1, 1] += k11
                else:
                    q = _find(cols, uptr[i], uptr[i + 1], j)
                    blocks[q, 0, 0] += k00
                    blocks[q, 0, 1] += k01
                    blocks[q, 1, 0] += k10
                    blocks[q, 1, 1] += k11
    return diag, blocks


@njit(cache=True, nogil=True)
def _edges(uptr, cols, nb):
    """Rows (P,) of the pairs and each pair's undirected edge: the edges
    numbered in the order of their (lower, higher) site pair, as
    `np.unique` of ``min * nb + max`` numbers them."""
    P = cols.shape[0]
    rows = np.empty(P, np.int64)
    edge = np.empty(P, np.int64)
    n = 0
    for i in range(nb):
        for q in range(uptr[i], uptr[i + 1]):
            rows[q] = i
            if cols[q] > i:
                edge[q] = n
                n += 1
    for i in range(nb):
        for q in range(uptr[i], uptr[i + 1]):
            k = cols[q]
            if k < i:
                edge[q] = edge[_find(cols, uptr[k], uptr[k + 1], i)]
    return rows, edge, n


def assemble(t: np.ndarray, w: np.ndarray, p: np.ndarray, lam: float, mu: float, nb: int):
    """(diag, rows, cols, blocks, edge, n_edges) of the P1 stiffness on
    weighted triangles t (T, 3), w (T,) over body sites p (nb, 2)."""
    t = np.ascontiguousarray(t, dtype=np.int64)
    w = np.ascontiguousarray(w, dtype=float)
    p = np.ascontiguousarray(p, dtype=float)
    uptr, cols = _pairs(t, nb)
    diag, blocks = _blocks(t, w, p, float(lam), float(mu), uptr, cols, nb)
    rows, edge, n_edges = _edges(uptr, cols, nb)
    return diag, rows, cols, blocks, edge, int(n_edges)


@njit(cache=True, nogil=True)
def _step_csr(nb, n_sites, diag, Dinv, ok, rows, cols, blocks, brk, omega, vector, s_minus_1):
    """CSR arrays (indptr, indices, data) of `elastic.step_operator`'s A
    (2 nb, 2 n_sites) and its source c (2 nb,). Row j (component x) and
    nb + j (component y) hold, columns ascending, the intact neighbours k
    and j itself at column k, then the same at n_sites + k; every 2x2 block
    is stored whole (explicit zeros too), as the COO construction stores
    it. `rows` ascending, `cols` ascending within a row."""
    P = rows.shape[0]
    start = np.zeros(nb + 1, np.int64)  # the pairs of row j: start[j]:start[j + 1]
    cnt = np.zeros(nb + 1, np.int64)  # blocks stored before row j
    for q in range(P):
        start[rows[q] + 1] += 1
        if not brk[q]:
            cnt[rows[q] + 1] += 1
    for j in range(nb):
        start[j + 1] += start[j]
        cnt[j + 1] += cnt[j] + 1
    m = cnt[nb]
    indptr = np.empty(2 * nb + 1, np.int64)
    indptr[0] = 0
    for j in range(nb):
        indptr[j + 1] = 2 * cnt[j + 1]
        indptr[nb + j + 1] = 2 * m + 2 * cnt[j + 1]
    indices = np.empty(4 * m, np.int64)
    data = np.empty(4 * m)
    src = np.zeros(2 * nb)
    for j in range(nb):
        L = cnt[j + 1] - cnt[j]  # entries of each half of the row
        ox = 2 * cnt[j]
        oy = 2 * m + 2 * cnt[j]
        # the site's own block: I - omega D^-1 D, less omega D^-1 K_jk of each broken pair
        d00 = 1.0 - omega * (Dinv[j, 0, 0] * diag[j, 0, 0] + Dinv[j, 0, 1] * diag[j, 1, 0])
        d01 = -omega * (Dinv[j, 0, 0] * diag[j, 0, 1] + Dinv[j, 0, 1] * diag[j, 1, 1])
        d10 = -omega * (Dinv[j, 1, 0] * diag[j, 0, 0] + Dinv[j, 1, 1] * diag[j, 1, 0])
        d11 = 1.0 - omega * (Dinv[j, 1, 0] * diag[j, 0, 1] + Dinv[j, 1, 1] * diag[j, 1, 1])
        if not ok[j]:
            d00, d01, d10, d11 = 1.0, 0.0, 0.0, 1.0
        sx = 0.0
        sy = 0.0
        own = 0  # the own slot: after the intact neighbours below j
        for q in range(start[j], start[j + 1]):
            if not brk[q] and cols[q] < j:
                own += 1
        t = 0
        for q in range(start[j], start[j + 1]):
            m00 = Dinv[j, 0, 0] * blocks[q, 0, 0] + Dinv[j, 0, 1] * blocks[q, 1, 0]
            m01 = Dinv[j, 0, 0] * blocks[q, 0, 1] + Dinv[j, 0, 1] * blocks[q, 1, 1]
            m10 = Dinv[j, 1, 0] * blocks[q, 0, 0] + Dinv[j, 1, 1] * blocks[q, 1, 0]
            m11 = Dinv[j, 1, 0] * blocks[q, 0, 1] + Dinv[j, 1, 1] * blocks[q, 1, 1]
            if brk[q]:
                d00 -= omega * m00
                d01 -= omega * m01
                d10 -= omega * m10
                d11 -= omega * m11
                if s_minus_1 != 0.0:
                    vx = vector[q, 0]
                    vy = vector[q, 1]
                    sx -= omega * (s_minus_1 * (m00 * vx + m01 * vy))
                    sy -= omega * (s_minus_1 * (m10 * vx + m11 * vy))
                continue
            if t == own:
                t += 1
            k = cols[q]
            indices[ox + t] = k
            indices[ox + L + t] = n_sites + k
            indices[oy + t] = k
            indices[oy + L + t] = n_sites + k
            data[ox + t] = -omega * m00
            data[ox + L + t] = -omega * m01
            data[oy + t] = -omega * m10
            data[oy + L + t] = -omega * m11
            t += 1
        indices[ox + own] = j
        indices[ox + L + own] = n_sites + j
        indices[oy + own] = j
        indices[oy + L + own] = n_sites + j
        data[ox + own] = d00
        data[ox + L + own] = d01
        data[oy + own] = d10
        data[oy + L + own] = d11
        src[j] = sx
        src[nb + j] = sy
    return indptr, indices, data, src


def step_arrays(stiff, n_sites: int, Dinv, ok, brk, omega: float, vector, s: float):
    """`_step_csr` on a `elastic.Stiffness`; `vector` (P, 2) or None (s = 1
    or nothing broken)."""
    v = np.zeros((0, 2)) if vector is None else np.ascontiguousarray(vector, dtype=float)
    sm1 = float(s) - 1.0 if vector is not None else 0.0
    return _step_csr(stiff.n_body, int(n_sites), stiff.diag, np.ascontiguousarray(Dinv), ok, stiff.rows, stiff.cols,
                     stiff.blocks, brk, float(omega), v, sm1)


@njit(inline="always")
def _put(f, r, v, value, rhs, indices, data, w):
    """Entry v of free row r in column DOF f: into the right-hand side where
    the column is prescribed (value), into the upper triangle where f >= r;
    returns the next free slot."""
    if f < 0:
        rhs[r] -= v * value
    elif f >= r:
        indices[w] = f
        data[w] = v
        w += 1
    return w


@njit(cache=True, nogil=True)
def _condensed_upper(nb, diag, rows, cols, blocks, free_of, values):
    """The upper triangle (CSR: indptr, indices, data; diagonal included,
    columns ascending) of K_ff and the right-hand side -K_fp u_p of the
    stiffness on stacked [u_x; u_y] DOFs (DOF a * nb + j), free DOFs
    numbered by `free_of` (-1: prescribed, value `values`), ascending with
    the stacked numbering. Row (a, j) visits, for each component b, its
    columns (b, k) in ascending k, the site's own block between the
    neighbours below and above j."""
    P = rows.shape[0]
    start = np.zeros(nb + 1, np.int64)
    for q in range(P):
        start[rows[q] + 1] += 1
    for j in range(nb):
        start[j + 1] += start[j]
    nf = 0
    for d in range(2 * nb):
        if free_of[d] >= 0:
            nf += 1
    cnt = np.zeros(nf + 1, np.int64)
    for a in range(2):
        for j in range(nb):
            r = free_of[a * nb + j]
            if r < 0:
                continue
            c = 0
            for b in range(2):
                c += free_of[b * nb + j] >= r
                for q in range(start[j], start[j + 1]):
                    c += free_of[b * nb + cols[q]] >= r
            cnt[r + 1] = c
    for r in range(nf):
        cnt[r + 1] += cnt[r]
    indices = np.empty(cnt[nf], np.int64)
    data = np.empty(cnt[nf])
    rhs = np.zeros(nf)
    for a in range(2):
        for j in range(nb):
            r = free_of[a * nb + j]
            if r < 0:
                continue
            w = cnt[r]
            for b in range(2):
                own = free_of[b * nb + j]
                placed = False
                for q in range(start[j], start[j + 1]):
                    k = cols[q]
                    if not placed and k > j:
                        placed = True
                        w = _put(own, r, diag[j, a, b], values[b * nb + j], rhs, indices, data, w)
                    w = _put(free_of[b * nb + k], r, blocks[q, a, b], values[b * nb + k], rhs, indices, data, w)
                if not placed:
                    w = _put(own, r, diag[j, a, b], values[b * nb + j], rhs, indices, data, w)
    return cnt, indices, data, rhs


def condensed_upper(stiff, fixed_stacked: np.ndarray, values_stacked: np.ndarray):
    """(upper, rhs, free): K_ff's upper triangle (CSR, scipy), -K_fp u_p and
    the free stacked DOFs, for `elastic.Stiffness` `stiff` with the stacked
    DOFs `fixed_stacked` (bool, 2 n_body) prescribed to `values_stacked`."""
    nb = stiff.n_body
    fixed = np.asarray(fixed_stacked, dtype=bool)
    free = np.flatnonzero(~fixed)
    free_of = np.full(2 * nb, -1, dtype=np.int64)
    free_of[free] = np.arange(len(free))
    indptr, indices, data, rhs = _condensed_upper(nb, stiff.diag, stiff.rows, stiff.cols, stiff.blocks, free_of,
                                                  np.ascontiguousarray(values_stacked, dtype=float))
    U = sp.csr_matrix((data, indices, indptr), shape=(len(free), len(free)))
    U.has_sorted_indices = True
    return U, rhs, free
