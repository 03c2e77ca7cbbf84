"""The triangles of the lattice's reference body sites, which the `elastic`
rule assembles its P1 stiffness on (and the Poisson bound checks for
inversion).

The Delaunay triangulation (Qhull) of the body sites, keeping only
triangles whose longest edge is no longer than the longest edge of the *infinite*
lattice's Delaunay triangles (this drops the hull-filling triangles
across concave boundaries, e.g. along the ASTM fillets, so only
triangles of the body are assembled). Where Delaunay is degenerate
(cocircular sites: the square and rectangular cells, the honeycomb's
hexagons) Qhull's choice of diagonal is arbitrary. Triangles are grouped
by circumcentre; each cocircular polygon of m sites is replaced by the
average of its m fan triangulations (one from each vertex, weight 1/m
each). For a square cell that is both diagonals with weight 1/2: the
result is deterministic and has the cell's full symmetry. On a Bravais
lattice (no basis) the same weighted triangles come straight from the
primitive cells, without Qhull (`triangulate(..., 'cells')`: split along
the shorter diagonal, both where equal), which is what is used there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from . import lattice as lat

#: Relative tolerance (of the spacing) for equal circumcentres and edge lengths.
_TOL = 1e-6


def _circumcentres(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    b, c = b - a, c - a
    d = 2.0 * (b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0])
    bb, cc = (b * b).sum(1), (c * c).sum(1)
    ux = (c[:, 1] * bb - b[:, 1] * cc) / d
    uy = (b[:, 0] * cc - c[:, 0] * bb) / d
    return a + np.column_stack([ux, uy])


def _edges(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Edge lengths (T, 3)."""
    e = [p[tri[:, (i + 1) % 3]] - p[tri[:, i]] for i in range(3)]
    return np.column_stack([np.hypot(v[:, 0], v[:, 1]) for v in e])


def _area2(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])


def lattice_max_edge(g: lat.Geometry) -> float:
    """The longest edge of the infinite lattice's Delaunay triangles."""
    r = 8.0 * max(np.hypot(*g.a1), np.hypot(*g.a2))
    p = lat.positions(g, lat.window(g, (-r, -r, r, r)))
    tri = Delaunay(p).simplices
    cc = _circumcentres(p, tri)
    inner = np.hypot(cc[:, 0], cc[:, 1]) < 0.4 * r
    return float(_edges(p, tri[inner]).max())


def _groups(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group ids (T,) of equal rows of `key` (T, 2) and each group's size."""
    order = np.lexsort((key[:, 1], key[:, 0]))
    k = key[order]
    new = np.ones(len(k), dtype=bool)
    new[1:] = (k[1:] != k[:-1]).any(axis=1)
    gid = np.cumsum(new) - 1
    group = np.empty(len(k), dtype=np.int64)
    group[order] = gid
    return group, np.bincount(gid)


def _symmetrised(p: np.ndarray, tri: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Replace every cocircular polygon by the mean of its fan triangulations.

    Returns triangles (T', 3) and weights (T',)."""
    cc = _circumcentres(p, tri)
    key = np.round(cc / (scale * _TOL)).astype(np.int64)
    group, size = _groups(key)
    out_t, out_w = [tri[size[group] == 1]], [np.ones(int((size[group] == 1).sum()))]
    for s in np.unique(size[size > 1]):
        sel = np.flatnonzero(size[group] == s)
        order = np.argsort(group[sel], kind="stable")
        sel = sel[order]
        G = len(sel) // s
        verts = np.sort(tri[sel].reshape(G, 3 * s), axis=1)
        m = s + 2  # a triangulated convex polygon of m sites has m - 2 triangles
        first = np.ones_like(verts, dtype=bool)
        first[:, 1:] = verts[:, 1:] != verts[:, :-1]
        if not (first.sum(1) == m).all():  # pragma: no cover - not a convex polygon
            raise ValueError("internal: a cocircular group is not a triangulated convex polygon")
        v = verts[first].reshape(G, m)
        c = cc[sel[::s]]
        ang = np.arctan2(p[v, 1] - c[:, None, 1], p[v, 0] - c[:, None, 0])
        v = np.take_along_axis(v, np.argsort(ang, axis=1), axis=1)
        fans = []
        for i in range(m):
            for r in range(m - 2):
                fans.append(np.column_stack([v[:, i], v[:, (i + 1 + r) % m], v[:, (i + 2 + r) % m]]))
        out_t.append(np.concatenate(fans))
        out_w.append(np.full(G * m * (m - 2), 1.0 / m))
    return np.concatenate(out_t).astype(np.int64), np.concatenate(out_w)


@dataclass(frozen=True, eq=False)
class Triangulation:
    """Weighted triangles of the reference body sites.

    triangles : (T, 3) body site indices; weights : (T,) (1, or 1/m in a
    cocircular polygon of m sites)."""

    triangles: np.ndarray
    weights: np.ndarray


#: `_cells` looks sites up in a table over their bounding box (in cells)
#: when the box holds at most 8 n_body + this many cells, else by sorted keys.
_DENSE_BOX = 2**20


def _cells(model) -> Triangulation | None:
    """The same triangulation built from a Bravais lattice's cells, without
    Qhull: each primitive cell (n1, n2)..(n1 + 1, n2 + 1) whose corners are
    body sites is split along its shorter diagonal, or along both (weight
    1/2 each) where they are equal; a cell with three corners in the body
    gives that one triangle. None for a lattice with a basis."""
    g = model.geometry
    if len(g.basis) != 1:
        return None
    nb = model.n_body
    s = np.asarray(model.sites[:nb, :2], dtype=np.int64)
    lo = s.min(axis=0) - 1
    span = s.max(axis=0) - lo + 2
    keys = (s[:, 0] - lo[0]) * span[1] + (s[:, 1] - lo[1])
    shifts = ((0, 0), (1, 0), (0, 1), (1, 1))
    box = int(span[0]) * int(span[1])
    if box <= 8 * nb + _DENSE_BOX:
        # keys index a table over the bounding box (O(n), no sort): every
        # key and every cell corner key + d1 span + d2 lies in [0, box)
        site = np.full(box, -1, dtype=np.int64)
        site[keys] = np.arange(nb)
        corner = np.zeros(box, dtype=bool)
        for d1, d2 in shifts:
            corner[keys - d1 * span[1] - d2] = True
        cells = np.flatnonzero(corner)

        def find(d1, d2):
            return site[cells + d1 * span[1] + d2]
    else:  # a sparse body in its box: sorted keys
        order = np.argsort(keys)
        sk = keys[order]
        # every cell with a corner in the body, named by its (n1, n2) corner
        cells = np.unique(np.concatenate([keys - d1 * span[1] - d2 for d1, d2 in shifts]))

        def find(d1, d2):
            k = cells + d1 * span[1] + d2
            pos = np.minimum(np.searchsorted(sk, k), nb - 1)
            return np.where(sk[pos] == k, order[pos], -1)

    c00, c10, c01, c11 = find(0, 0), find(1, 0), find(0, 1), find(1, 1)
    d_main = np.hypot(*(g.a1 + g.a2))  # c00 - c11
    d_anti = np.hypot(*(g.a2 - g.a1))  # c10 - c01
    tie = abs(d_main - d_anti) <= _TOL * min(d_main, d_anti)
    tris, ws = [], []

    def add(a, b, c, w):
        ok = (a >= 0) & (b >= 0) & (c >= 0)
        tris.append(np.column_stack([a[ok], b[ok], c[ok]]))
        ws.append(np.broadcast_to(np.asarray(w, float), ok.shape)[ok])

    full = (c00 >= 0) & (c10 >= 0) & (c01 >= 0) & (c11 >= 0)
    if tie:
        # a full cell: both diagonals at 1/2; three corners: their triangle
        h = np.where(full, 0.5, 1.0)
        add(c00, c10, c11, h)
        add(c00, c11, c01, h)
        add(c00, c10, c01, h)
        add(c10, c11, c01, h)
    elif d_main < d_anti:
        add(c00, c10, c11, 1.0)
        add(c00, c11, c01, 1.0)
    else:
        add(c00, c10, c01, 1.0)
        add(c10, c11, c01, 1.0)
    return Triangulation(np.concatenate(tris).astype(np.int64, copy=False), np.concatenate(ws))


def triangulate(model, method: str = "auto") -> Triangulation:
    """The rule's triangulation of `model`'s body (see the module docstring).

    `method`: 'delaunay' (Qhull, any lattice), 'cells' (Bravais lattices,
    O(n), no Qhull; the same weighted triangles) or 'auto' (cells where the
    lattice allows)."""
    if method not in ("auto", "cells", "delaunay"):
        raise ValueError(f"unknown triangulation method {method!r}; accepted: auto, cells, delaunay")
    if method != "delaunay":
        cells = _cells(model)
        if cells is not None or method == "cells":
            if cells is None:
                raise ValueError("triangulation method 'cells' needs a lattice without a basis; accepted: delaunay")
            return cells
    nb = model.n_body
    p = np.asarray(model.reference[:nb], dtype=float)
    scale = model.geometry.spacing
    if nb < 3:
        return Triangulation(np.zeros((0, 3), np.int64), np.zeros(0))
    try:
        # joggled input (QJ): Qhull is slow on the lattices' cocircular sites;
        # the joggle picks one diagonal of each cocircular polygon, and the
        # polygons are found again from the exact coordinates below
        tri = Delaunay(p, qhull_options="QJ Qbb Qc").simplices
    except Exception:  # collinear sites: a single row or column has no triangle
        return Triangulation(np.zeros((0, 3), np.int64), np.zeros(0))
    lmax = lattice_max_edge(model.geometry)
    keep = (_edges(p, tri).max(1) <= lmax * (1 + _TOL)) & (np.abs(_area2(p, tri)) > _TOL * scale * scale)
    t, w = _symmetrised(p, tri[keep], scale)
    # fans from opposite corners of a quad give the same triangles: merge
    # duplicates (summing their weights) so each triangle is assembled once
    srt = np.sort(t, axis=1)
    group, _ = _groups(np.column_stack([srt[:, 0] * nb + srt[:, 1], srt[:, 2]]))
    first = np.zeros(group.max() + 1 if len(group) else 0, dtype=np.int64)
    first[group[::-1]] = np.arange(len(group))[::-1]
    w = np.bincount(group, w, minlength=len(first))
    return Triangulation(srt[first].astype(np.int64), w)
