"""The fixed-point system the multigrid solves, built in one compiled pass
(numba): the rows of diag(scale) (I - W_eff) at the unknowns, W_eff the
rule's operator with the frame folded in; and its symmetry test. Their
plain twins are the scipy products and `amg.is_symmetric`."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

_opts = dict(cache=True, nogil=True)


def _unsigned(a: np.ndarray) -> np.ndarray:
    """Index array `a` (int32, no negative entry) seen as uint32 (a view)."""
    return np.ascontiguousarray(a, dtype=np.int32).view(np.uint32)



@njit(**_opts)
def _system_kernel(wptr, widx, wval, nb, fptr, fidx, fval, scale, rows, colmap):
    n = rows.shape[0]
    bound = 0
    for r in range(n):
        i = rows[r]
        bound += 1
        for p in range(wptr[i], wptr[i + 1]):
            j = widx[p]
            if j < nb:
                bound += 1
            else:
                bound += np.int64(fptr[j - nb + 1]) - np.int64(fptr[j - nb])
    ptr = np.zeros(n + 1, np.int32)
    idx = np.empty(bound, np.int32)
    val = np.empty(bound, np.float64)
    pos = np.full(n, -1, np.int64)
    q = 0
    for r in range(n):
        i = rows[r]
        s = scale[i]
        start = q
        pos[r] = q
        idx[q] = r
        val[q] = s
        q += 1
        for p in range(wptr[i], wptr[i + 1]):
            j = widx[p]
            if j < nb:
                J = colmap[j]
                if J >= 0:
                    v = -s * wval[p]
                    if pos[J] >= start:
                        val[pos[J]] += v
                    else:
                        pos[J] = q
                        idx[q] = J
                        val[q] = v
                        q += 1
            else:
                f = j - nb
                for t in range(fptr[f], fptr[f + 1]):
                    J = colmap[fidx[t]]
                    if J >= 0:
                        v = -s * wval[p] * fval[t]
                        if pos[J] >= start:
                            val[pos[J]] += v
                        else:
                            pos[J] = q
                            idx[q] = J
                            val[q] = v
                            q += 1
        ptr[r + 1] = q
    return ptr, idx[:q], val[:q]


def fixed_point_rows(W: sp.csr_matrix, F: sp.csr_matrix, scale: np.ndarray, rows: np.ndarray) -> sp.csr_matrix:
    """``diag(scale) (I - W_eff)`` at `rows` (rows and columns), W_eff =
    W[:, :nb] + W[:, nb:] @ F the operator with the frame eliminated; one
    pass over W, no intermediate matrix. W (nb, N) CSR, F (N - nb, nb) CSR."""
    nb = W.shape[0]
    colmap = np.full(nb, -1, np.int64)
    colmap[rows] = np.arange(len(rows))
    F = F.tocsr()
    ptr, idx, val = _system_kernel(
        _unsigned(W.indptr), _unsigned(W.indices), W.data, nb, _unsigned(F.indptr), _unsigned(F.indices),
        F.data.astype(float), np.asarray(scale, dtype=float), _unsigned(rows), colmap,
    )
    return sp.csr_matrix((val, idx, ptr), shape=(len(rows), len(rows)))


@njit(**_opts)
def _symmetric_kernel(ptr, idx, val, tol):
    n = ptr.shape[0] - 1
    for i in range(n):
        for p in range(ptr[i], ptr[i + 1]):
            j = idx[p]
            if j == i:
                continue
            other = 0.0
            for q in range(ptr[j], ptr[j + 1]):
                if idx[q] == i:
                    other += val[q]
            mine = 0.0
            for q in range(ptr[i], ptr[i + 1]):
                if idx[q] == j:
                    mine += val[q]
            if abs(mine - other) > tol:
                return False
    return True


def is_symmetric(A: sp.csr_matrix, rtol: float) -> bool:
    """|A - A^T| <= rtol max|A| entrywise (duplicates summed), without
    forming the transpose."""
    if not A.nnz:
        return True
    return bool(_symmetric_kernel(_unsigned(A.indptr), _unsigned(A.indices), A.data, rtol * np.abs(A.data).max()))
