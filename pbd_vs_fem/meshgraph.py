"""The vertex graph of a triangulation, as compiled CSR (numba).

Shared by the FEM's fused P1 assembly (`fem.p1_kernels`, the mesh's
triangles) and the elastic rule's stiffness (`pbd.elastic_assembly`, the
lattice's weighted triangles): a module of its own so that neither side
imports the other.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def vertex_graph(t, nv, self_loops):
    """CSR (indptr (nv + 1,), indices) of the graph of triangles t (3, ne)
    on nv vertices: each vertex's neighbours (and itself where
    `self_loops`), columns ascending, each once."""
    ne = t.shape[1]
    own = 1 if self_loops else 0
    cnt = np.zeros(nv + 1, np.int64)
    for e in range(ne):
        for a in range(3):
            cnt[t[a, e] + 1] += 2 + own
    for v in range(nv):
        cnt[v + 1] += cnt[v]
    raw = np.empty(cnt[nv], np.int32)
    fill = cnt[:-1].copy()
    for e in range(ne):
        for a in range(3):
            v = t[a, e]
            for b in range(3):
                if b != a or self_loops:
                    raw[fill[v]] = t[b, e]
                    fill[v] += 1
    indptr = np.zeros(nv + 1, np.int64)
    out = 0
    for v in range(nv):  # sort each row (a few dozen entries) and drop repeats, in place
        lo, hi = cnt[v], cnt[v + 1]
        for i in range(lo + 1, hi):
            x = raw[i]
            j = i - 1
            while j >= lo and raw[j] > x:
                raw[j + 1] = raw[j]
                j -= 1
            raw[j + 1] = x
        last = -1
        for i in range(lo, hi):
            if raw[i] != last:
                last = raw[i]
                raw[out] = last
                out += 1
        indptr[v + 1] = out
    return indptr, raw[:out].copy()
