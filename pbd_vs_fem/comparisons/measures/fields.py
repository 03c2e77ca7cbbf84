"""Site fields: the displacements the comparison works on.

A PBD configuration is turned into the displacements ``u = x - x0`` of its
follower sites (leaders and frame excluded: leaders carry the imposed data
that both engines share, the frame stands for the free edge). The FEM field
is evaluated at the followers' reference positions.

Roller-grip leaders (a region with ``constrain = "x"`` or ``"y"``) are
excluded too, although one component of theirs is computed: the compared
set of sites is then the same under clamps and rollers, so the two grips'
errors and fitted ν are measured over the same followers. Their free
component still shapes the followers' field, which is what is compared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...figures import headless
from ...geometry import as_points
from ...pbd.model import FOLLOWER


@dataclass(frozen=True)
class SiteField:
    """Displacements `u` (M, 2) of sites at reference positions `points` (M, 2)."""

    points: np.ndarray
    u: np.ndarray

    def __post_init__(self):
        p, u = as_points(self.points, "points"), as_points(self.u, "u")
        if p.shape != u.shape:
            raise ValueError(f"points {p.shape} and u {u.shape} must have the same shape")
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "u", u)

    def __len__(self) -> int:
        return len(self.points)


def follower_mask(kind) -> np.ndarray:
    """Boolean mask of the follower sites of a `kind` array (N,)."""
    kind = np.asarray(kind)
    if kind.ndim != 1:
        raise ValueError(f"kind must have shape (N,), got {kind.shape}")
    return kind == FOLLOWER


def follower_field(reference, positions, kind) -> SiteField:
    """The follower displacements of one configuration `positions` (N, 2)."""
    ref, pos = as_points(reference, "reference"), as_points(positions, "positions")
    if ref.shape != pos.shape:
        raise ValueError(f"reference {ref.shape} and positions {pos.shape} differ in shape")
    m = follower_mask(kind)
    if len(m) != len(ref):
        raise ValueError(f"kind has {len(m)} entries for {len(ref)} sites")
    return SiteField(ref[m], pos[m] - ref[m])


def follower_history(reference, positions, kind) -> np.ndarray:
    """Follower displacements of a stack of configurations (S, N, 2) -> (S, M, 2)."""
    ref = as_points(reference, "reference")
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3 or pos.shape[1:] != ref.shape:
        raise ValueError(f"positions must have shape (S, {len(ref)}, 2), got {pos.shape}")
    m = follower_mask(kind)
    return pos[:, m] - ref[m]


@dataclass(frozen=True, eq=False)
class MirrorMap:
    """Linear interpolation from sites to their mirror images, built once.

    The mirror is ``x_axis -> 2 centre - x_axis``; each mirror point is
    located in a Delaunay triangulation of the sites and interpolated with
    its barycentric weights, so that many fields on the same sites mirror
    at the cost of a gather. `inside` is False for mirror points outside
    the sites' hull.
    """

    axis: int
    centre: float
    vertices: np.ndarray  # (M, 3) site indices
    weights: np.ndarray  # (M, 3)
    inside: np.ndarray  # (M,)

    def mirrored(self, u) -> np.ndarray:
        """The field at the mirror points (M, 2), NaN outside the hull."""
        u = np.asarray(u, dtype=float)
        out = np.einsum("mk,mkc->mc", self.weights, u[self.vertices])
        out[~self.inside] = np.nan
        return out

    def defect(self, u, offset=(0.0, 0.0)) -> np.ndarray:
        """How far a site field u (M, 2) is from mirror symmetry:
        ``u(p) - R u(m(p)) - offset``, R the reflection of vectors matching
        the mirror m. A field symmetric under the problem's symmetry has
        defect 0; `offset` is the rigid motion the mirror adds (for a strip
        held at one end and pulled by d at the other, mirrored about its
        middle, ``offset = (d, 0)``). NaN rows where the mirror point falls
        outside the sites' hull."""
        r = np.ones(2)
        r[self.axis] = -1.0
        return np.asarray(u, dtype=float) - self.mirrored(u) * r - np.asarray(offset, dtype=float)


def mirror_map(points, *, axis: int, centre: float) -> MirrorMap:
    """The `MirrorMap` of sites `points` (M, 2) about ``x_axis = centre``.

    Points are located with matplotlib's trapezoid-map `TriFinder` on the
    Delaunay triangulation: scipy's `find_simplex` falls back to a brute
    force search for points outside a degenerate (lattice) triangulation,
    which takes seconds here.
    """
    p = as_points(points, "points")
    if axis not in (0, 1):
        raise ValueError(f"axis must be 0 (mirror x) or 1 (mirror y), got {axis!r}")
    m = p.copy()
    m[:, axis] = 2.0 * float(centre) - m[:, axis]
    tri = headless().tri.Triangulation(p[:, 0], p[:, 1])
    cell = np.asarray(tri.get_trifinder()(m[:, 0], m[:, 1]))
    inside = cell >= 0
    v = tri.triangles[np.where(inside, cell, 0)]  # (M, 3)
    a, b, c = p[v[:, 0]], p[v[:, 1]], p[v[:, 2]]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    l1 = ((m[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (m[:, 1] - a[:, 1])) / det
    l2 = ((b[:, 0] - a[:, 0]) * (m[:, 1] - a[:, 1]) - (m[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
    w = np.column_stack([1.0 - l1 - l2, l1, l2])
    return MirrorMap(int(axis), float(centre), v, w, inside)
