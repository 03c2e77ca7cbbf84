"""Field evaluation at arbitrary points through a sparse interpolation matrix.

Cells are located with matplotlib's trapezoid-map `TriFinder` (O(log n) per
point, no dense candidate table, unlike ``basis.probes``); the reference
coordinates then give the basis values, so the matrix is exact for P1 and
P2 fields (the elements are Lagrange and the mapping affine).

Points outside the mesh. A point within `tol` of the mesh (the boundary
chords on arcs deviate from the true shape by up to the mesh's
`deviation`) is evaluated at its nearest point on the mesh boundary.
Farther points raise ValueError saying how many there are and the largest
distance, unless ``outside="nearest"``, which evaluates every outside point
at its nearest mesh boundary point (a constant extension normal to the
boundary).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import skfem
from matplotlib.tri import Triangulation
from scipy.spatial import cKDTree

OUTSIDE = ("raise", "nearest")


class PointLocator:
    """Locates points in the triangles of a mesh; built once per mesh."""

    def __init__(self, mesh: skfem.MeshTri):
        self.mesh = mesh
        self.cache: dict = {}  # interpolation matrices of recent point sets (see FEMSolution)
        self._finder = None

    def _build(self) -> None:
        # built on first use: a solve that is never evaluated at points pays nothing
        mesh = self.mesh
        p, t = mesh.p, mesh.t
        self._finder = Triangulation(p[0], p[1], t.T).get_trifinder()
        bf = mesh.boundary_facets()
        self._bseg = p[:, mesh.facets[:, bf]].transpose(1, 2, 0)  # (2 ends, nb, 2)
        self._btri = mesh.f2t[0, bf]
        self._tree = cKDTree(self._bseg.mean(axis=0))
        self._k = min(8, len(bf))

    def _nearest_boundary(self, pts: np.ndarray):
        """Nearest point on the mesh boundary, its distance and its triangle."""
        _, cand = self._tree.query(pts, k=self._k)
        cand = cand.reshape(len(pts), -1)
        a, b = self._bseg[0][cand], self._bseg[1][cand]  # (M, k, 2)
        d = b - a
        s = np.clip(np.einsum("mki,mki->mk", pts[:, None] - a, d) / np.einsum("mki,mki->mk", d, d), 0, 1)
        q = a + s[..., None] * d
        dist = np.linalg.norm(q - pts[:, None], axis=2)
        j = np.argmin(dist, axis=1)
        r = np.arange(len(pts))
        return q[r, j], dist[r, j], self._btri[cand[r, j]]

    def locate(self, points, outside: str = "raise", tol: float = 0.0):
        """Triangle index (M,) and the point used in it (M, 2) for each point."""
        if outside not in OUTSIDE:
            raise ValueError(f"unknown outside policy {outside!r}; accepted: {', '.join(OUTSIDE)}")
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points must have shape (M, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("points must be finite numbers")
        if self._finder is None:
            self._build()
        tri = np.asarray(self._finder(pts[:, 0], pts[:, 1]), dtype=np.int64)
        out = np.flatnonzero(tri < 0)
        used = pts.copy()
        if out.size:
            q, dist, t = self._nearest_boundary(pts[out])
            far = dist > tol
            if outside == "raise" and np.any(far):
                raise ValueError(
                    f"{int(far.sum())} of {len(pts)} points lie outside the body "
                    f"(largest distance {dist.max():.3g}, tolerance {tol:.3g}); "
                    "pass outside='nearest' to evaluate them at the nearest boundary point"
                )
            tri[out] = t
            used[out] = q
        return tri, used


def scalar_matrix(basis: skfem.CellBasis, locator: PointLocator, points, outside: str = "raise",
                  tol: float = 0.0) -> sp.csr_matrix:
    """(M, N) matrix evaluating a scalar Lagrange field of `basis` at the points."""
    tri, pts = locator.locate(points, outside, tol)
    mesh = locator.mesh
    p0 = mesh.p[:, mesh.t[0, tri]]
    A = np.stack([mesh.p[:, mesh.t[1, tri]] - p0, mesh.p[:, mesh.t[2, tri]] - p0])  # (2 cols, 2 rows, M)
    det = A[0, 0] * A[1, 1] - A[1, 0] * A[0, 1]
    r = pts.T - p0
    # X = A^{-1} (x - p0), A = [p1 - p0 | p2 - p0]: scikit-fem's affine map
    X = np.stack([(A[1, 1] * r[0] - A[1, 0] * r[1]) / det, (-A[0, 1] * r[0] + A[0, 0] * r[1]) / det])
    elem = basis.elem
    n = basis.element_dofs.shape[0]
    vals = np.stack([elem.lbasis(X, i)[0] for i in range(n)])  # (n, M)
    cols = basis.element_dofs[:, tri]
    rows = np.broadcast_to(np.arange(len(tri)), cols.shape)
    return sp.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(len(tri), basis.N))


def vector_matrix(scalar_basis: skfem.CellBasis, locator: PointLocator, points, outside: str = "raise",
                  tol: float = 0.0) -> sp.csr_matrix:
    """(2M, 2N) matrix: row 2m + c is component c at point m (interleaved DOFs)."""
    S = scalar_matrix(scalar_basis, locator, points, outside, tol)
    return sp.kron(S, sp.identity(2), format="csr")
