"""Shapes and regions shared by both engines.

A shape is a closed region of the plane in lattice units. The PBD engine
asks it which lattice sites lie inside (`contains`); the FEM mesher asks it
for its exact boundary (`boundary`: straight segments and circular arcs, in
counter-clockwise order). Both ask a `Box` which points belong to a leader
region or to the gauge section.

All shapes are frozen dataclasses of plain numbers, so a case can be written
to and read from TOML without loss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence, Union

import numpy as np

#: Tolerance (lattice units) within which a point on the boundary is inside.
BOUNDARY_TOL = 1e-9


@dataclass(frozen=True)
class Segment:
    """A piece of a shape's boundary, traversed from `start` to `end`.

    `kind` is ``"line"`` or ``"arc"``; an arc is the circle through `start`
    and `end` about `centre`, shorter than a half-turn.
    """

    kind: str
    start: tuple[float, float]
    end: tuple[float, float]
    centre: tuple[float, float] | None = None

    def points(self, max_angle: float = math.radians(5)) -> np.ndarray:
        """Points along the segment, `start` included, `end` excluded."""
        if self.kind == "line":
            return np.asarray([self.start], dtype=float)
        c = np.asarray(self.centre, float)
        a0 = math.atan2(self.start[1] - c[1], self.start[0] - c[0])
        a1 = math.atan2(self.end[1] - c[1], self.end[0] - c[0])
        da = (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
        r = math.hypot(self.start[0] - c[0], self.start[1] - c[1])
        n = max(1, math.ceil(abs(da) / max_angle))
        ang = a0 + da * np.arange(n) / n
        return c + r * np.column_stack([np.cos(ang), np.sin(ang)])


def as_points(points, name: str = "points") -> np.ndarray:
    """`points` as a float (N, 2) array; ValueError naming `name` otherwise."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {p.shape}")
    return p


@dataclass(frozen=True)
class Box:
    """An axis-aligned region ``xmin <= x <= xmax, ymin <= y <= ymax``.

    Unbounded sides are infinite. Used for leader regions (grips, edge
    columns) and for the gauge section.
    """

    xmin: float = -math.inf
    xmax: float = math.inf
    ymin: float = -math.inf
    ymax: float = math.inf

    def __post_init__(self):
        for name in ("xmin", "xmax", "ymin", "ymax"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or math.isnan(v):
                raise ValueError(f"Box.{name} must be a number, got {v!r}")
        if self.xmin > self.xmax or self.ymin > self.ymax:
            raise ValueError(
                f"Box is empty: x in [{self.xmin}, {self.xmax}], "
                f"y in [{self.ymin}, {self.ymax}]; need xmin <= xmax and ymin <= ymax"
            )

    def contains(self, points, tol: float = BOUNDARY_TOL) -> np.ndarray:
        """Boolean mask of the points inside the box (boundary included)."""
        p = as_points(points)
        return (
            (p[:, 0] >= self.xmin - tol)
            & (p[:, 0] <= self.xmax + tol)
            & (p[:, 1] >= self.ymin - tol)
            & (p[:, 1] <= self.ymax + tol)
        )


@dataclass(frozen=True)
class Rectangle:
    """The rectangle ``[0, width] x [0, height]``."""

    width: float
    height: float

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise ValueError(f"Rectangle.{name} must be a positive number, got {v!r}")

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (0.0, 0.0, float(self.width), float(self.height))

    @property
    def area(self) -> float:
        return float(self.width * self.height)

    def contains(self, points, tol: float = BOUNDARY_TOL) -> np.ndarray:
        return Box(0.0, self.width, 0.0, self.height).contains(points, tol)

    def boundary(self) -> tuple[Segment, ...]:
        w, h = float(self.width), float(self.height)
        return _polyline([(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)])

    def gauge(self) -> Box:
        """The central half of the length, full height."""
        w = float(self.width)
        return Box(0.25 * w, 0.75 * w, 0.0, float(self.height))

    def polygon(self, max_angle: float = math.radians(5)) -> np.ndarray:
        return _outline(self.boundary(), max_angle)


def _polyline(vertices) -> tuple[Segment, ...]:
    v = [tuple(map(float, p)) for p in vertices]
    return tuple(Segment("line", v[i], v[(i + 1) % len(v)]) for i in range(len(v)))


def _outline(segments: Sequence[Segment], max_angle: float) -> np.ndarray:
    return np.concatenate([s.points(max_angle) for s in segments])


#: ASTM D638 specimen dimensions in mm: W, L, W0, L0, G, D, R, outer R.
ASTM_D638 = {
    "I": dict(W=13.0, L=57.0, W0=19.0, L0=165.0, G=50.0, D=115.0, R=76.0, RO=None),
    "IV": dict(W=6.0, L=33.0, W0=19.0, L0=115.0, G=25.0, D=64.0, R=14.0, RO=25.0),
    "V": dict(W=3.18, L=9.53, W0=9.53, L0=63.5, G=7.62, D=25.4, R=12.7, RO=None),
}


@dataclass(frozen=True)
class ASTMD638:
    """An ASTM D638 dog-bone (Type I, IV or V), `scale` lattice units per mm.

    The specimen lies along x with its lower-left corner at the origin: the
    overall length L0 along x, the overall width W0 along y. The narrow
    section (W x L) is centred; fillets of radius R join it tangentially to
    the wide ends (Type IV adds the outer radius RO, tangent to the wide
    edge and to the inner fillet).
    """

    type: str = "I"
    scale: float = 1.0

    def __post_init__(self):
        if self.type not in ASTM_D638:
            raise ValueError(
                f"unknown ASTM D638 type {self.type!r}; accepted: {', '.join(ASTM_D638)}"
            )
        if not (isinstance(self.scale, (int, float)) and self.scale > 0 and math.isfinite(self.scale)):
            raise ValueError(f"ASTMD638.scale must be a positive number, got {self.scale!r}")

    def dim(self, name: str) -> float:
        """A dimension of the standard (W, L, W0, L0, G, D, R, RO) in lattice units."""
        v = ASTM_D638[self.type][name]
        return None if v is None else v * float(self.scale)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (0.0, 0.0, self.dim("L0"), self.dim("W0"))

    # The profile: half-width about the centre line as a function of x on
    # the left half, x in [0, L0/2]; the right half mirrors it.
    def _transition(self):
        W, W0, L, L0 = self.dim("W"), self.dim("W0"), self.dim("L"), self.dim("L0")
        R, RO = self.dim("R"), self.dim("RO")
        xn = 0.5 * (L0 - L)  # where the narrow section starts
        rise = 0.5 * (W0 - W)
        c1 = np.array([xn, 0.5 * W + R])  # inner fillet centre (half-width coordinates)
        if RO is None:
            if rise > R:
                raise ValueError(f"ASTM D638 type {self.type}: fillet radius smaller than the rise")
            run = math.sqrt(R * R - (R - rise) ** 2)
            return dict(xn=xn, xw=xn - run, c1=c1, c2=None, xt=xn - run)
        dy = c1[1] - (0.5 * W0 - RO)
        dx = math.sqrt((R + RO) ** 2 - dy * dy)
        c2 = np.array([xn - dx, 0.5 * W0 - RO])
        t = c1 + R * (c2 - c1) / (R + RO)  # tangent point of the two arcs
        return dict(xn=xn, xw=xn - dx, c1=c1, c2=c2, xt=float(t[0]))

    def half_width(self, x) -> np.ndarray:
        """Half-width of the specimen about its centre line at abscissa x."""
        x = np.asarray(x, dtype=float)
        L0, W, W0 = self.dim("L0"), self.dim("W"), self.dim("W0")
        R, RO = self.dim("R"), self.dim("RO")
        tr = self._transition()
        xl = np.minimum(x, L0 - x)  # fold onto the left half
        hw = np.full(xl.shape, 0.5 * W)
        hw = np.where(xl <= tr["xw"], 0.5 * W0, hw)
        inner = (xl > tr["xt"]) & (xl < tr["xn"])
        hw = np.where(
            inner, 0.5 * W + R - np.sqrt(np.maximum(R * R - (xl - tr["xn"]) ** 2, 0.0)), hw
        )
        if RO is not None:
            outer = (xl > tr["xw"]) & (xl <= tr["xt"])
            cx = tr["c2"][0]
            hw = np.where(
                outer, 0.5 * W0 - RO + np.sqrt(np.maximum(RO * RO - (xl - cx) ** 2, 0.0)), hw
            )
        return hw

    @property
    def area(self) -> float:
        L0 = self.dim("L0")
        x = np.linspace(0.0, L0, 200001)
        return float(np.trapezoid(2 * self.half_width(x), x))

    def contains(self, points, tol: float = BOUNDARY_TOL) -> np.ndarray:
        p = as_points(points)
        L0, W0 = self.dim("L0"), self.dim("W0")
        x = np.clip(p[:, 0], 0.0, L0)
        # Near a vertical edge of the profile (where arcs meet straight
        # edges) test the half-width at the x within tol that is widest.
        hw = np.maximum.reduce([self.half_width(np.clip(x + d, 0, L0)) for d in (-tol, 0.0, tol)])
        return (
            (p[:, 0] >= -tol)
            & (p[:, 0] <= L0 + tol)
            & (np.abs(p[:, 1] - 0.5 * W0) <= hw + tol)
        )

    def boundary(self) -> tuple[Segment, ...]:
        L0, W, W0 = self.dim("L0"), self.dim("W"), self.dim("W0")
        tr = self._transition()
        ym = 0.5 * W0

        def pt(x, hw, top):
            return (float(x), float(ym + hw if top else ym - hw))

        def cen(c, top, right):
            cx = L0 - c[0] if right else c[0]
            return (float(cx), float(ym + c[1] if top else ym - c[1]))

        def transition(top: bool, right: bool):
            """Segments from the wide edge to the narrow section (left side, bottom)."""
            x = (lambda v: L0 - v) if right else (lambda v: v)
            segs = []
            xs = [tr["xw"]]
            arcs = []
            if tr["c2"] is not None:
                xs.append(tr["xt"])
                arcs.append(tr["c2"])
            xs.append(tr["xn"])
            arcs.append(tr["c1"])
            for i, c in enumerate(arcs):
                a, b = xs[i], xs[i + 1]
                segs.append(
                    Segment(
                        "arc",
                        pt(x(a), float(self.half_width(a)), top),
                        pt(x(b), float(self.half_width(b)), top),
                        cen(c, top, right),
                    )
                )
            return segs

        def reverse(segs):
            return [Segment(s.kind, s.end, s.start, s.centre) for s in reversed(segs)]

        segs: list[Segment] = []
        # bottom edge, left to right
        segs.append(Segment("line", pt(0, 0.5 * W0, False), pt(tr["xw"], 0.5 * W0, False)))
        segs += transition(False, False)
        segs.append(Segment("line", pt(tr["xn"], 0.5 * W, False), pt(L0 - tr["xn"], 0.5 * W, False)))
        segs += reverse(transition(False, True))
        segs.append(Segment("line", pt(L0 - tr["xw"], 0.5 * W0, False), pt(L0, 0.5 * W0, False)))
        # right edge
        segs.append(Segment("line", pt(L0, 0.5 * W0, False), pt(L0, 0.5 * W0, True)))
        # top edge, right to left
        segs.append(Segment("line", pt(L0, 0.5 * W0, True), pt(L0 - tr["xw"], 0.5 * W0, True)))
        segs += transition(True, True)
        segs.append(Segment("line", pt(L0 - tr["xn"], 0.5 * W, True), pt(tr["xn"], 0.5 * W, True)))
        segs += reverse(transition(True, False))
        segs.append(Segment("line", pt(tr["xw"], 0.5 * W0, True), pt(0, 0.5 * W0, True)))
        # left edge
        segs.append(Segment("line", pt(0, 0.5 * W0, True), pt(0, 0.5 * W0, False)))
        return tuple(segs)

    def gauge(self) -> Box:
        """The gauge length G, centred, over the full width."""
        L0, G = self.dim("L0"), self.dim("G")
        return Box(0.5 * (L0 - G), 0.5 * (L0 + G), 0.0, self.dim("W0"))

    def grips(self) -> tuple[Box, Box]:
        """The clamped ends: from each end to the distance between grips."""
        L0, D = self.dim("L0"), self.dim("D")
        g = 0.5 * (L0 - D)
        return Box(xmax=g), Box(xmin=L0 - g)

    def polygon(self, max_angle: float = math.radians(2)) -> np.ndarray:
        return _outline(self.boundary(), max_angle)


def _segments_intersect(p, q, r, s) -> bool:
    """Whether closed segments pq and rs intersect (collinear overlap included)."""

    def orient(a, b, c):
        v = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        return 0 if abs(v) < 1e-12 else (1 if v > 0 else -1)

    def on(a, b, c):
        return min(a[0], b[0]) - 1e-12 <= c[0] <= max(a[0], b[0]) + 1e-12 and min(
            a[1], b[1]
        ) - 1e-12 <= c[1] <= max(a[1], b[1]) + 1e-12

    o1, o2, o3, o4 = orient(p, q, r), orient(p, q, s), orient(r, s, p), orient(r, s, q)
    if o1 != o2 and o3 != o4:
        return True
    return (
        (o1 == 0 and on(p, q, r))
        or (o2 == 0 and on(p, q, s))
        or (o3 == 0 and on(r, s, p))
        or (o4 == 0 and on(r, s, q))
    )


@dataclass(frozen=True)
class Polygon:
    """A simple polygon given by its vertices (either orientation)."""

    vertices: tuple[tuple[float, float], ...] = field(default=())

    def __post_init__(self):
        try:
            v = np.asarray(self.vertices, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"Polygon.vertices must be a list of [x, y] pairs, got {self.vertices!r}")
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
            raise ValueError(
                f"Polygon.vertices must be at least 3 [x, y] pairs, got shape {v.shape}"
            )
        if not np.all(np.isfinite(v)):
            raise ValueError("Polygon.vertices must be finite numbers")
        n = len(v)
        for i in range(n):
            for j in range(i + 1, n):
                if j == i + 1 or (i == 0 and j == n - 1):
                    continue
                if _segments_intersect(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]):
                    raise ValueError(
                        f"Polygon is not simple: edge {i} crosses edge {j}"
                    )
        area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
        if abs(area) < 1e-12:
            raise ValueError("Polygon has zero area")
        if area < 0:
            v = v[::-1]
        object.__setattr__(self, "vertices", tuple((float(a), float(b)) for a, b in v))

    @property
    def _v(self) -> np.ndarray:
        return np.asarray(self.vertices, dtype=float)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        v = self._v
        return (float(v[:, 0].min()), float(v[:, 1].min()), float(v[:, 0].max()), float(v[:, 1].max()))

    @property
    def area(self) -> float:
        v = self._v
        return float(0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))

    def contains(self, points, tol: float = BOUNDARY_TOL) -> np.ndarray:
        p = as_points(points)
        a = self._v
        b = np.roll(a, -1, axis=0)
        px, py = p[:, :1], p[:, 1:]
        # even-odd ray casting, vectorised over points x edges
        cond = (a[:, 1] > py) != (b[:, 1] > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        inside = np.count_nonzero(cond & (px < xint), axis=1) % 2 == 1
        # distance to the edges, for points on the boundary
        d = b - a
        L2 = np.sum(d * d, axis=1)
        t = np.clip(((px - a[:, 0]) * d[:, 0] + (py - a[:, 1]) * d[:, 1]) / L2, 0.0, 1.0)
        dist2 = (px - a[:, 0] - t * d[:, 0]) ** 2 + (py - a[:, 1] - t * d[:, 1]) ** 2
        return inside | (dist2.min(axis=1) <= tol * tol)

    def boundary(self) -> tuple[Segment, ...]:
        return _polyline(self.vertices)

    def gauge(self) -> Box:
        """The central half of the bounding box's length, full height."""
        x0, y0, x1, y1 = self.bounds
        w = x1 - x0
        return Box(x0 + 0.25 * w, x0 + 0.75 * w, y0, y1)

    def polygon(self, max_angle: float = math.radians(5)) -> np.ndarray:
        return self._v.copy()


Shape = Union[Rectangle, ASTMD638, Polygon]
