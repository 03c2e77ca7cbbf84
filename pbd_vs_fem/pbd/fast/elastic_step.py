"""Fused step kernels of the elastic rule (numba): the damped block-Jacobi
step of its P1 stiffness, on per-row 2 x 2 blocks or on classes of
identical rows, and `ElasticStepper` around a step operator."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .rows import _frame_pass, _opts



@njit(**_opts)
def step_elastic(bptr, bcol, blk, src, u, out, lead, fptr, fidx, fdat):
    """The elastic rule's damped block-Jacobi step (`elastic.step_operator`)
    without fracture or roller grips: follower j's [u_x; u_y] =
    src_j + sum over its blocks (the site itself and its triangulation
    neighbours, columns ascending) of blk (2, 2) @ u_k; the x products and
    the y products are summed apart, then added to the source in the
    order of scipy's CSR product of the stacked operator (the same to
    rounding); `src` (2, n_body), (2, 0) when zero."""
    nb = bptr.shape[0] - 1
    has_src = src.shape[1] == nb
    for j in prange(nb):
        if lead[j]:
            out[0, j] = u[0, j]
            out[1, j] = u[1, j]
            continue
        a = bptr[j]
        b = bptr[j + 1]
        if has_src:
            sx = src[0, j]
            sy = src[1, j]
        else:
            sx = 0.0
            sy = 0.0
        # four independent sums (x and y products apart), one pass: the
        # chains of dependent additions, not the bytes, bound this loop
        xx = 0.0
        xy = 0.0
        yx = 0.0
        yy = 0.0
        for q in range(a, b):
            k = bcol[q]
            ukx = u[0, k]
            uky = u[1, k]
            xx += blk[q, 0, 0] * ukx
            yx += blk[q, 1, 0] * ukx
            xy += blk[q, 0, 1] * uky
            yy += blk[q, 1, 1] * uky
        out[0, j] = (sx + xx) + xy
        out[1, j] = (sy + yx) + yy
    _frame_pass(nb, out, fptr, fidx, fdat)


@njit(**_opts)
def step_elastic_classes(bptr, bcol, cls, cptr, cblk, src, u, out, lead, fptr, fidx, fdat):
    """`step_elastic` with the blocks of each row read from its class:
    row j's blocks are cblk[cptr[cls[j]] + (q - bptr[j])] (`block_classes`),
    the same values in the same order, so the same result bit for bit,
    reading 4 bytes a row where `step_elastic` reads 32 a block."""
    nb = bptr.shape[0] - 1
    has_src = src.shape[1] == nb
    for j in prange(nb):
        if lead[j]:
            out[0, j] = u[0, j]
            out[1, j] = u[1, j]
            continue
        a = bptr[j]
        b = bptr[j + 1]
        base = cptr[cls[j]]
        if has_src:
            sx = src[0, j]
            sy = src[1, j]
        else:
            sx = 0.0
            sy = 0.0
        xx = 0.0
        xy = 0.0
        yx = 0.0
        yy = 0.0
        for q in range(b - a):
            k = bcol[a + q]
            ukx = u[0, k]
            uky = u[1, k]
            c = base + q
            xx += cblk[c, 0, 0] * ukx
            yx += cblk[c, 1, 0] * ukx
            xy += cblk[c, 0, 1] * uky
            yy += cblk[c, 1, 1] * uky
        out[0, j] = (sx + xx) + xy
        out[1, j] = (sy + yx) + yy
    _frame_pass(nb, out, fptr, fidx, fdat)


#: `ElasticStepper` reads blocks by class where the rows hold at most this
#: share of distinct block rows (a uniform lattice and material: a few
#: dozen classes, the boundary's and the interior's, whatever the size).
CLASS_SHARE = 0.25


def block_classes(bptr, blk):
    """Rows of identical blocks (the same count, the same values bit for
    bit, in order): (cls (n_rows,) int32, cptr (n_classes + 1,), cblk
    (cptr[-1], 2, 2)), row j's blocks equal to cblk[cptr[cls[j]]:
    cptr[cls[j] + 1]]. Rows are grouped by a hash of their bytes, then every
    row is compared with its class's first row word for word; a row that
    differs (a hash collision) gets a class of its own. None where the
    classes would be more than `CLASS_SHARE` of the rows."""
    bptr = np.asarray(bptr, dtype=np.int64)
    n = len(bptr) - 1
    if n == 0:
        return None
    deg = np.diff(bptr)
    words = np.ascontiguousarray(blk).reshape(len(blk), 4).view(np.uint64)
    # hash: sum over the row's words of word * an odd multiplier per
    # position (arithmetic mod 2^64), the degree mixed in
    mult = np.random.default_rng(12345).integers(1, 2**63, size=(max(int(deg.max()), 1), 4), dtype=np.uint64)
    mult |= np.uint64(1)
    h = _row_hashes(bptr, words, mult)
    _, first, cls = np.unique(h, return_index=True, return_inverse=True)
    cls = cls.reshape(-1).astype(np.int64)
    rep = first[cls]
    # every row against its representative, word for word
    ok = _same_rows(bptr, words, rep)
    bad = np.flatnonzero(~ok)
    if len(bad):  # hash collisions: a class of their own each
        cls[bad] = len(first) + np.arange(len(bad))
        first = np.concatenate([first, bad])
    nc = len(first)
    if nc > CLASS_SHARE * n:
        return None
    cdeg = deg[first]
    cptr = np.zeros(nc + 1, dtype=np.int64)
    np.cumsum(cdeg, out=cptr[1:])
    src_q = np.repeat(bptr[first], cdeg) + (np.arange(cptr[-1]) - np.repeat(cptr[:-1], cdeg))
    return cls.astype(np.int32), cptr, np.ascontiguousarray(blk[src_q])


@njit(cache=True, nogil=True)
def _row_hashes(bptr, words, mult):
    """`block_classes`' hash of each row: the sum (mod 2^64) of its words
    times the multipliers of their positions, times a constant, plus the
    row's degree."""
    n = bptr.shape[0] - 1
    h = np.empty(n, np.uint64)
    for j in range(n):
        acc = np.uint64(0)
        for q in range(bptr[j], bptr[j + 1]):
            p = q - bptr[j]
            for w in range(4):
                acc += words[q, w] * mult[p, w]
        h[j] = acc * np.uint64(0x9E3779B97F4A7C15) + np.uint64(bptr[j + 1] - bptr[j])
    return h


@njit(cache=True, nogil=True)
def _same_rows(bptr, words, rep):
    """Whether each row j holds the same blocks as row rep[j], word for word."""
    n = bptr.shape[0] - 1
    ok = np.ones(n, np.bool_)
    for j in range(n):
        r = rep[j]
        d = bptr[j + 1] - bptr[j]
        if bptr[r + 1] - bptr[r] != d:
            ok[j] = False
            continue
        for p in range(d):
            for w in range(4):
                if words[bptr[j] + p, w] != words[bptr[r] + p, w]:
                    ok[j] = False
    return ok


def elastic_blocks(A, n_body: int, n_sites: int):
    """The stacked step operator A (2 n_body, 2 N) of `elastic.step_operator`
    as per-row 2 x 2 blocks: (bptr (n_body + 1,), bcol (nnzb,), blk
    (nnzb, 2, 2)), the columns of each row ascending. A structural zero of
    one component is a zero entry of its block."""
    A = A.tocsr()
    fast = _blocks_of_canonical(A, n_body, n_sites)
    return fast if fast is not None else _blocks_general(A, n_body, n_sites)


def _blocks_general(A, n_body: int, n_sites: int):
    """`elastic_blocks` of any layout (a sort of the block coordinates)."""
    A = A.tocoo()
    j, a = A.row % n_body, A.row // n_body
    k, q = A.col % n_sites, A.col // n_sites
    key = j.astype(np.int64) * n_sites + k
    uk, inv = np.unique(key, return_inverse=True)
    blk = np.zeros((len(uk), 2, 2))
    np.add.at(blk, (inv, a, q), A.data)
    rows = uk // n_sites
    bptr = np.zeros(n_body + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n_body), out=bptr[1:])
    return bptr, (uk % n_sites).astype(np.int32 if n_sites < 2**31 - 1 else np.int64), blk



def _blocks_of_canonical(A, n_body: int, n_sites: int):
    """`elastic_blocks` without a sort, where A has the layout
    `elastic.step_operator` builds: rows sorted, every block stored whole,
    so that row j lists its x columns k then the same k + N, and row
    n_body + j the same columns. None where A is not so."""
    if not A.has_sorted_indices or A.shape[0] != 2 * n_body:
        return None
    ok, bptr, col, blk = _canonical_blocks(A.indptr, A.indices, A.data, n_body, n_sites)
    if not ok:
        return None
    return bptr, col.astype(np.int32 if n_sites < 2**31 - 1 else np.int64), blk


@njit(cache=True, nogil=True)
def _canonical_blocks(indptr, indices, data, nb, N):
    """(ok, bptr, bcol, blk) of `_blocks_of_canonical`, one pass; ok False
    (and empty arrays) where a row is not laid out so."""
    bptr = np.zeros(nb + 1, np.int64)
    none = (False, bptr, np.empty(0, np.int64), np.empty((0, 2, 2)))
    for j in range(nb):
        cx = indptr[j + 1] - indptr[j]
        if cx != indptr[nb + j + 1] - indptr[nb + j] or cx % 2:
            return none
        bptr[j + 1] = bptr[j] + cx // 2
    bcol = np.empty(bptr[nb], np.int64)
    blk = np.empty((bptr[nb], 2, 2))
    for j in range(nb):
        m = bptr[j + 1] - bptr[j]
        px = indptr[j]
        py = indptr[nb + j]
        for ell in range(m):
            c = indices[px + ell]
            if c >= N or indices[px + m + ell] != c + N or indices[py + ell] != c or indices[py + m + ell] != c + N:
                return none
            q = bptr[j] + ell
            bcol[q] = c
            blk[q, 0, 0] = data[px + ell]
            blk[q, 0, 1] = data[px + m + ell]
            blk[q, 1, 0] = data[py + ell]
            blk[q, 1, 1] = data[py + m + ell]
    return True, bptr, bcol, blk
