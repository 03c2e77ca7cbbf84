"""Field evaluation at arbitrary points through a sparse interpolation matrix.

Cells are located through a k-d tree of the triangles' centroids: each
point is tested against the triangles of the nearest centroids (8, then
64), and a point none of them holds is outside the mesh unless a
crossing-number test against the mesh boundary says otherwise, when every
triangle is searched for it (O(log n) per point, no dense candidate
table, unlike ``basis.probes``; scipy's k-d tree, so that a comparison
needs no plotting library to evaluate a field). The reference coordinates
then give the basis values, so the matrix is exact for P1 and P2 fields
(the elements are Lagrange and the mapping affine).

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
from scipy.spatial import cKDTree

OUTSIDE = ("raise", "nearest")
#: A point is in a triangle when its barycentric coordinates there are all
#: at least minus this (points on a shared edge belong to either side).
BARYCENTRIC_TOL = 1e-12
#: Nearest centroids whose triangles are tested, first pass then second.
CANDIDATES = (8, 64)
#: Points located per block (bounds the candidate arrays' memory).
_BLOCK = 1 << 15


class PointLocator:
    """Locates points in the triangles of a mesh; built once per mesh."""

    def __init__(self, mesh: skfem.MeshTri):
        self.mesh = mesh
        self.cache: dict = {}  # interpolation matrices of recent point sets (see FEMSolution)
        self._built = False

    def _build(self) -> None:
        # built on first use: a solve that is never evaluated at points pays nothing
        mesh = self.mesh
        p, t = np.asarray(mesh.p, dtype=float), np.asarray(mesh.t)
        a = p[:, t[0]]
        e1, e2 = p[:, t[1]] - a, p[:, t[2]] - a
        det = e1[0] * e2[1] - e1[1] * e2[0]
        # X = A^{-1} (x - a), A = [e1 | e2]: rows of A^{-1}, (N, 2, 2)
        self._inv = np.stack([np.stack([e2[1], -e2[0]], axis=1), np.stack([-e1[1], e1[0]], axis=1)], axis=1) / det[:, None, None]
        self._origin = a.T.copy()
        self._centroids = cKDTree((a + (e1 + e2) / 3.0).T)
        bf = mesh.boundary_facets()
        self._bseg = p[:, mesh.facets[:, bf]].transpose(1, 2, 0)  # (2 ends, nb, 2)
        self._btri = mesh.f2t[0, bf]
        self._tree = cKDTree(self._bseg.mean(axis=0))
        self._k = min(8, len(bf))
        self._built = True

    def _holding(self, pts: np.ndarray, cand: np.ndarray) -> np.ndarray:
        """For each point (M, 2), the first of its candidate triangles (M, k)
        that holds it, or -1."""
        X = np.einsum("mkij,mkj->mki", self._inv[cand], pts[:, None, :] - self._origin[cand])
        inside = (X[..., 0] >= -BARYCENTRIC_TOL) & (X[..., 1] >= -BARYCENTRIC_TOL) & (X.sum(axis=2) <= 1.0 + BARYCENTRIC_TOL)
        first = np.argmax(inside, axis=1)
        r = np.arange(len(pts))
        return np.where(inside[r, first], cand[r, first], -1)

    def _in_boundary(self, pts: np.ndarray) -> np.ndarray:
        """Crossing-number test of each point against the mesh boundary
        (every closed boundary loop, holes included)."""
        a, b = self._bseg[0], self._bseg[1]  # (nb, 2)
        x, y = pts[:, :1], pts[:, 1:]
        straddles = (a[:, 1] > y) != (b[:, 1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        return (np.count_nonzero(straddles & (xc > x), axis=1) % 2) == 1

    def _find(self, pts: np.ndarray) -> np.ndarray:
        """The triangle holding each point, -1 outside the mesh."""
        n_tri = len(self._origin)
        tri = np.full(len(pts), -1, dtype=np.int64)
        for lo in range(0, len(pts), _BLOCK):
            todo = np.arange(lo, min(lo + _BLOCK, len(pts)))
            for k in CANDIDATES:
                k = min(k, n_tri)
                _, cand = self._centroids.query(pts[todo], k=k)
                found = self._holding(pts[todo], np.asarray(cand, dtype=np.int64).reshape(len(todo), k))
                tri[todo] = found
                todo = todo[found < 0]
                if not todo.size or k == n_tri:
                    break
            if todo.size:  # none of the nearest holds them: outside, unless the boundary says inside
                lost = todo[self._in_boundary(pts[todo])]
                step = max(1, (1 << 22) // n_tri)  # every triangle (a mesh of strongly graded sizes only)
                for j in range(0, len(lost), step):
                    few = lost[j:j + step]
                    tri[few] = self._holding(pts[few], np.broadcast_to(np.arange(n_tri), (len(few), n_tri)))
        return tri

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
        if not self._built:
            self._build()
        tri = self._find(pts)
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
