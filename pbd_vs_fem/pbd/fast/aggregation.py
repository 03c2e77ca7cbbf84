"""The aggregation multigrid's coarsening (`multigrid`): pairwise matching
of each site with its strongest unmatched neighbour, the coarse matrix as
the sum of the fine entries between two aggregates (piecewise-constant
prolongation, one pass over the fine matrix), and a level's matrix split
into its strictly lower and upper parts and its diagonal for the sweeps.
Index arrays come in as unsigned views (`multigrid._unsigned`)."""

from __future__ import annotations

import numpy as np
from numba import njit

_opts = dict(cache=True, nogil=True)

#: A neighbour is matched only if its connection is at least this fraction
#: of the row's strongest (Notay's beta).
STRONG = 0.25

@njit(**_opts)
def pair_match(indptr, indices, data, agg):
    """Pair each site with its strongest unmatched neighbour (natural order).
    agg (n,) int32 is filled with the pair index; returns the pair count."""
    n = indptr.shape[0] - 1
    for i in range(n):
        agg[i] = -1
    nc = 0
    for i in range(n):
        if agg[i] >= 0:
            continue
        strongest = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j != i and -data[p] > strongest:
                strongest = -data[p]
        best = -1
        bestv = 0.0
        bv = STRONG * strongest
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j != i and agg[j] < 0 and -data[p] >= bv and -data[p] > 0.0:
                if best < 0 or -data[p] > bestv:
                    best = j
                    bestv = -data[p]
        agg[i] = nc
        if best >= 0:
            agg[best] = nc
        nc += 1
    return nc


@njit(**_opts)
def galerkin(indptr, indices, data, agg, nc):
    """P^T A P for the piecewise-constant P of `agg`: entry (I, J) is the
    sum of a_ij over i in I, j in J. Returns CSR arrays (unsorted columns)."""
    n = indptr.shape[0] - 1
    # members of each aggregate (counting sort)
    start = np.zeros(nc + 1, np.int64)
    for i in range(n):
        start[agg[i] + 1] += 1
    for c in range(nc):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    members = np.empty(n, np.int64)
    for i in range(n):
        members[fill[agg[i]]] = i
        fill[agg[i]] += 1
    cptr = np.zeros(nc + 1, np.int32)
    cidx = np.empty(indptr[n], np.int32)
    cval = np.empty(indptr[n], np.float64)
    pos = np.full(nc, -1, np.int64)
    q = 0
    for c in range(nc):
        row0 = q
        for m in range(start[c], start[c + 1]):
            i = members[m]
            for p in range(indptr[i], indptr[i + 1]):
                J = agg[indices[p]]
                if pos[J] < row0:
                    pos[J] = q
                    cidx[q] = J
                    cval[q] = data[p]
                    q += 1
                else:
                    cval[pos[J]] += data[p]
        cptr[c + 1] = q
    return cptr, cidx[:q].copy(), cval[:q].copy()


@njit(**_opts)
def split(indptr, indices, data):
    """The strictly lower and strictly upper parts (CSR arrays, int32
    pointers) and the diagonal of a CSR matrix (duplicates summed on the
    diagonal)."""
    n = indptr.shape[0] - 1
    nl = 0
    nu = 0
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            if indices[p] < i:
                nl += 1
            elif indices[p] > i:
                nu += 1
    lptr = np.zeros(n + 1, np.int32)
    uptr = np.zeros(n + 1, np.int32)
    lidx = np.empty(nl, np.int32)
    uidx = np.empty(nu, np.int32)
    lval = np.empty(nl)
    uval = np.empty(nu)
    diag = np.zeros(n)
    ql = 0
    qu = 0
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j < i:
                lidx[ql] = j
                lval[ql] = data[p]
                ql += 1
            elif j > i:
                uidx[qu] = j
                uval[qu] = data[p]
                qu += 1
            else:
                diag[i] += data[p]
        lptr[i + 1] = ql
        uptr[i + 1] = qu
    return lptr, lidx, lval, uptr, uidx, uval, diag
