"""The six plane lattices: primitive vectors, basis, sites and neighbour offsets.

A site is named by integer coordinates ``(n1, n2, b)``: its position is
``n1 * a1 + n2 * a2 + basis[b]``. The site ``(0, 0, 0)`` lies at the origin.

Orientation (lattice units, spacing ``a``):

- ``square``: a1 = (a, 0), a2 = (0, a).
- ``rectangular``: a1 = (a, 0), a2 = (0, b).
- ``centred_rectangular``: the conventional cell a1 = (a, 0), a2 = (0, b)
  with two sites, the corner (0, 0) and the centre (a/2, b/2); rows along x
  at y = 0, b/2, b, ...
- ``oblique``: a1 = (a, 0), a2 = b (cos angle, sin angle); rows along x.
- ``hexagonal`` (triangular): a1 = (a, 0), a2 = (a/2, a sqrt(3)/2); rows
  along x, every other row shifted by a/2.
- ``honeycomb`` (bond length a, not Bravais): a1 = (sqrt(3) a, 0),
  a2 = (sqrt(3) a / 2, 3 a / 2), basis (0, 0) and (0, a). Zig-zag chains run
  along x; site rows lie at y = 0, a, 1.5 a, 2.5 a, 3 a, ... and every bond
  of the first shell is vertical or at +-30 degrees to the horizontal.

``Lattice.rotation`` turns the vectors and basis about the origin (the
site (0, 0, 0) stays there); neighbour offsets are chosen in the lattice's
own frame, so a rotated lattice keeps the same neighbours and tie order.

Neighbour offsets are sorted by (distance, polar angle of the bond vector in
[0, 2 pi) from +x): the k nearest are the first k, which makes k = 5
deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..case import LATTICES, Lattice

#: Relative tolerance below which two distances or angles count as equal.
TIE_TOL = 1e-9
#: The largest first-shell size accepted.
MAX_K = 60


@dataclass(frozen=True)
class Geometry:
    """Primitive vectors `a1`, `a2` (2,) and `basis` (nb, 2) of a lattice."""

    a1: np.ndarray
    a2: np.ndarray
    basis: np.ndarray
    #: the rotation (degrees) `geometry` applied; `unrotated` undoes it
    rotation: float = 0.0

    @property
    def spacing(self) -> float:
        """The nearest-neighbour distance: the shortest distance between two
        sites (for the honeycomb the bond length a, shorter than its
        primitive vectors)."""
        off = offsets(self, 0, 0)
        return float(np.hypot(*off[0][1]))


def geometry(lattice: Lattice) -> Geometry:
    """Primitive vectors and basis of `lattice` (see the module docstring),
    turned by ``lattice.rotation`` degrees."""
    g = _geometry(lattice)
    t = float(lattice.rotation)
    if not t:
        return g
    c, s = math.cos(math.radians(t)), math.sin(math.radians(t))
    R = np.array([[c, -s], [s, c]])
    return Geometry(R @ g.a1, R @ g.a2, g.basis @ R.T, t)


def unrotated(g: Geometry) -> Geometry:
    """`g` in its lattice's own frame (rotation 0)."""
    if not g.rotation:
        return g
    c, s = math.cos(math.radians(g.rotation)), math.sin(math.radians(g.rotation))
    R = np.array([[c, s], [-s, c]])
    return Geometry(R @ g.a1, R @ g.a2, g.basis @ R.T)


def _geometry(lattice: Lattice) -> Geometry:
    if lattice.kind not in LATTICES:
        raise ValueError(f"unknown lattice {lattice.kind!r}; accepted: {', '.join(LATTICES)}")
    a = float(lattice.a)
    if not a > 0:
        raise ValueError(f"lattice spacing a must be > 0, got {lattice.a!r}")
    b = float(lattice.b) if lattice.b is not None else a
    kind = lattice.kind
    zero = np.zeros((1, 2))
    if kind == "square":
        return Geometry(np.array([a, 0.0]), np.array([0.0, a]), zero)
    if kind == "rectangular":
        return Geometry(np.array([a, 0.0]), np.array([0.0, b]), zero)
    if kind == "centred_rectangular":
        return Geometry(np.array([a, 0.0]), np.array([0.0, b]), np.array([[0.0, 0.0], [a / 2, b / 2]]))
    if kind == "oblique":
        t = math.radians(float(lattice.angle))
        return Geometry(np.array([a, 0.0]), np.array([b * math.cos(t), b * math.sin(t)]), zero)
    if kind == "hexagonal":
        return Geometry(np.array([a, 0.0]), np.array([a / 2, a * math.sqrt(3) / 2]), zero)
    # honeycomb
    s3 = math.sqrt(3.0)
    return Geometry(np.array([s3 * a, 0.0]), np.array([s3 * a / 2, 1.5 * a]), np.array([[0.0, 0.0], [0.0, a]]))


def positions(g: Geometry, sites: np.ndarray) -> np.ndarray:
    """Positions (M, 2) of integer sites (M, 3) ``(n1, n2, b)``."""
    sites = np.asarray(sites)
    return sites[:, :1] * g.a1 + sites[:, 1:2] * g.a2 + g.basis[sites[:, 2]]


def window(g: Geometry, bounds, margin: float = 0.0) -> np.ndarray:
    """Integer sites (M, 3) of the infinite lattice whose positions lie in
    the box ``bounds = (xmin, ymin, xmax, ymax)`` grown by `margin`."""
    xmin, ymin, xmax, ymax = bounds
    xmin, ymin, xmax, ymax = xmin - margin, ymin - margin, xmax + margin, ymax + margin
    # Invert the corners into lattice coordinates to bound n1, n2.
    A = np.column_stack([g.a1, g.a2])
    corners = np.array([[xmin, ymin], [xmax, ymin], [xmin, ymax], [xmax, ymax]])
    bmin, bmax = g.basis.min(axis=0), g.basis.max(axis=0)
    lo = []
    hi = []
    for shift in (bmin, bmax):
        n = np.linalg.solve(A, (corners - shift).T)
        lo.append(n.min(axis=1))
        hi.append(n.max(axis=1))
    lo = np.floor(np.min(lo, axis=0)).astype(np.int64) - 1
    hi = np.ceil(np.max(hi, axis=0)).astype(np.int64) + 1
    n1, n2 = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
    nb = len(g.basis)
    sites = np.column_stack(
        [np.repeat(n1.ravel(), nb), np.repeat(n2.ravel(), nb), np.tile(np.arange(nb), n1.size)]
    )
    p = positions(g, sites)
    tol = TIE_TOL * max(1.0, abs(xmax - xmin), abs(ymax - ymin))
    inside = (p[:, 0] >= xmin - tol) & (p[:, 0] <= xmax + tol) & (p[:, 1] >= ymin - tol) & (p[:, 1] <= ymax + tol)
    return sites[inside]


#: Tie rules: the direction the polar angle is counted from.
TIES = {"+x": 0.0, "-x": np.pi}


def _sort_key(vec: np.ndarray, scale: float, tie: str = "+x") -> np.ndarray:
    """Order of bond vectors by (distance, polar angle in [0, 2 pi) counted
    anticlockwise from the direction `tie`)."""
    if tie not in TIES:
        raise ValueError(f"unknown neighbours.tie {tie!r}; accepted: {', '.join(TIES)}")
    d = np.hypot(vec[:, 0], vec[:, 1])
    ang = np.mod(np.arctan2(vec[:, 1], vec[:, 0]) - TIES[tie], 2 * np.pi)
    # Round so that equal distances (and angles) compare equal despite rounding.
    dq = np.round(d / (scale * TIE_TOL))
    aq = np.round(ang / TIE_TOL)
    # An angle within rounding of 2 pi is the angle 0.
    aq = np.where(aq >= round(2 * np.pi / TIE_TOL), 0, aq)
    return np.lexsort((aq, dq))


def offsets(g: Geometry, b: int, count: int, tie: str = "+x") -> list[tuple[np.ndarray, np.ndarray]]:
    """The `count` nearest other sites seen from basis site `b`.

    Returns a list (nearest first, ties by polar angle) of pairs
    ``(dn, vec)``: `dn` the integer offset ``(dn1, dn2, target basis)`` and
    `vec` the bond vector. ``count = 0`` returns only the nearest one.
    """
    count = max(int(count), 1)
    # the length scale of the search and of the tie tolerance: the shortest
    # primitive vector (not `Geometry.spacing`, which is found from this)
    period = min(np.linalg.norm(g.a1), np.linalg.norm(g.a2))
    r = period * (2.0 + math.sqrt(count))
    while True:
        sites = window(g, (-r, -r, r, r))
        vec = positions(g, sites) - g.basis[b]
        d = np.hypot(vec[:, 0], vec[:, 1])
        keep = d > TIE_TOL * period
        sites, vec, d = sites[keep], vec[keep], d[keep]
        order = _sort_key(vec, period, tie)
        sites, vec, d = sites[order], vec[order], d[order]
        # Every site within the returned radius must lie inside the window.
        if len(d) > count and d[count - 1] < 0.5 * r:
            break
        r *= 2.0
    # the source site is (0, 0, b), so a target's coordinates are its offset
    dn = sites[:count].copy()
    return [(dn[i], vec[i]) for i in range(count)]


@dataclass(frozen=True)
class Offsets:
    """Neighbour offsets of every basis site.

    ``first[b]`` and ``second[b]`` are int arrays (m, 3) of integer offsets
    ``(dn1, dn2, target basis)`` from basis site b, each sorted by
    (distance, polar angle).
    """

    first: tuple[np.ndarray, ...]
    second: tuple[np.ndarray, ...]


def neighbour_offsets(g: Geometry, k: int, second_shell: bool, tie: str = "+x") -> Offsets:
    """First shell (k nearest) and, if asked, the second shell of each basis site.

    `tie` ("+x" or "-x") is where the polar angle that breaks distance ties
    is counted from: it decides which equally near sites k keeps.

    The second shell of a site is the union of its first-shell neighbours'
    first shells, minus the site itself and its own first shell.
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"neighbours.k must be an integer >= 1, got {k!r}")
    if k > MAX_K:
        raise ValueError(f"neighbours.k = {k} is larger than available; accepted: 1..{MAX_K}")
    g = unrotated(g)  # integer offsets do not turn with the lattice
    nb = len(g.basis)
    first = []
    for b in range(nb):
        dn = np.array([o[0] for o in offsets(g, b, k, tie)], dtype=np.int64)
        first.append(dn)
    second = []
    period = min(np.linalg.norm(g.a1), np.linalg.norm(g.a2))  # the shortest primitive vector, as in `offsets`
    for b in range(nb):
        if not second_shell:
            second.append(np.zeros((0, 3), dtype=np.int64))
            continue
        cand = []
        for o in first[b]:
            tb = int(o[2])
            nxt = first[tb].copy()
            nxt[:, :2] += o[:2]
            cand.append(nxt)
        cand = np.unique(np.concatenate(cand), axis=0)
        own = {tuple(o) for o in first[b]} | {(0, 0, b)}
        cand = np.array([c for c in cand if tuple(c) not in own], dtype=np.int64).reshape(-1, 3)
        vec = positions(g, cand) - g.basis[b]
        second.append(cand[_sort_key(vec, period, tie)])
    return Offsets(tuple(first), tuple(second))
