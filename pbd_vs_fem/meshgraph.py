"""The vertex graph of a triangulation, as CSR (numpy and scipy.sparse).

Shared by the FEM's fused P1 assembly (`fem.fast.p1_assembly`, the mesh's
triangles) and the elastic rule's stiffness (`pbd.elastic_assembly`, the
lattice's weighted triangles): a module of its own so that neither side
imports the other. (A numba twin of it was measured at 1.3-1.9x on this
step alone at 1e6 vertices, 0.35 s against 0.53-0.67 s, too little of any
command's time to keep.)
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def vertex_graph(t, nv: int, self_loops: bool) -> tuple[np.ndarray, np.ndarray]:
    """CSR (indptr (nv + 1,) int64, indices int32) of the graph of
    triangles t (3, ne) on nv vertices: each vertex's neighbours (and
    itself where `self_loops`), columns ascending, each once."""
    t = np.asarray(t)
    rows = np.repeat(t, 3, axis=0).ravel()  # every ordered pair (t[a, e], t[b, e])
    cols = np.tile(t, (3, 1)).ravel()
    if not self_loops:
        keep = rows != cols
        rows, cols = rows[keep], cols[keep]
    G = sp.csr_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(nv, nv))
    G.sum_duplicates()  # sorts each row's columns and merges repeats
    return G.indptr.astype(np.int64), G.indices.astype(np.int32)
