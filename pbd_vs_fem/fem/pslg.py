"""The planar straight-line graph (PSLG) a mesher meets: the shape's
boundary and the finite sides of the leader boxes where they cut it.

`cut_lines` clips the boxes' sides to the shape; `shape_pslg` splits the
boundary where they cross it and divides every piece at the target size
(straight edges exactly, arcs by vertices on the arc).
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry import Segment


def cut_lines(boxes, bounds) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Finite sides of the boxes, clipped to (a margin around) the shape's bounds."""
    x0, y0, x1, y1 = bounds
    m = 0.01 * max(x1 - x0, y1 - y0)
    X0, Y0, X1, Y1 = x0 - m, y0 - m, x1 + m, y1 + m
    lines = []
    for b in boxes:
        ya, yb = max(b.ymin, Y0), min(b.ymax, Y1)
        xa, xb = max(b.xmin, X0), min(b.xmax, X1)
        for x in (b.xmin, b.xmax):
            if math.isfinite(x) and x0 < x < x1 and ya < yb:
                lines.append(((x, ya), (x, yb)))
        for y in (b.ymin, b.ymax):
            if math.isfinite(y) and y0 < y < y1 and xa < xb:
                lines.append(((xa, y), (xb, y)))
    return lines



def _arc_angles(s: Segment) -> tuple[float, float, float]:
    """Start angle, signed sweep (|sweep| < pi) and radius of an arc segment."""
    cx, cy = s.centre
    a0 = math.atan2(s.start[1] - cy, s.start[0] - cx)
    a1 = math.atan2(s.end[1] - cy, s.end[0] - cx)
    da = (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
    return a0, da, math.hypot(s.start[0] - cx, s.start[1] - cy)


def _seg_point(s: Segment, f: np.ndarray) -> np.ndarray:
    """Points (k, 2) at fractions f (k,) of segment s (arc length on arcs)."""
    f = np.asarray(f, dtype=float)
    if s.kind == "line":
        a, b = np.asarray(s.start), np.asarray(s.end)
        return a + f[:, None] * (b - a)
    a0, da, r = _arc_angles(s)
    ang = a0 + da * f
    return np.asarray(s.centre) + r * np.column_stack([np.cos(ang), np.sin(ang)])


def segment_length(s: Segment) -> float:
    """The length of a segment (arc length on arcs)."""
    if s.kind == "line":
        return math.hypot(s.end[0] - s.start[0], s.end[1] - s.start[1])
    _, da, r = _arc_angles(s)
    return abs(da) * r


def _crossings(s: Segment, line, eps: float) -> list[tuple[float, float]]:
    """(fraction along s, fraction along the axis-aligned `line`) of their crossings."""
    (px, py), (qx, qy) = line
    vertical = px == qx
    c = px if vertical else py  # the line is {coord[axis] = c}
    axis, other = (0, 1) if vertical else (1, 0)
    lo, hi = (py, qy) if vertical else (px, qx)
    out = []
    if s.kind == "line":
        a, b = np.asarray(s.start, float), np.asarray(s.end, float)
        da = b[axis] - a[axis]
        if abs(da) <= eps:  # parallel (collinear pieces are dropped later)
            return out
        f = (c - a[axis]) / da
        if -eps <= f <= 1 + eps:
            f = min(max(f, 0.0), 1.0)
            o = a[other] + f * (b[other] - a[other])
            if lo - eps <= o <= hi + eps:
                out.append((f, (o - lo) / (hi - lo)))
        return out
    a0, sweep, r = _arc_angles(s)
    cen = s.centre
    d = c - cen[axis]
    if abs(d) > r:
        return out
    w = math.sqrt(max(r * r - d * d, 0.0))
    for o in (cen[other] - w, cen[other] + w):
        pt = [0.0, 0.0]
        pt[axis], pt[other] = c, o
        ang = math.atan2(pt[1] - cen[1], pt[0] - cen[0])
        f = ((ang - a0 + math.pi) % (2 * math.pi) - math.pi) / sweep
        if -eps <= f <= 1 + eps and lo - eps <= o <= hi + eps:
            out.append((min(max(f, 0.0), 1.0), (o - lo) / (hi - lo)))
    return out


def _on_boundary(segments, q: np.ndarray, eps: float) -> bool:
    for s in segments:
        if s.kind == "line":
            a, b = np.asarray(s.start, float), np.asarray(s.end, float)
            d = b - a
            t = np.clip(np.dot(q - a, d) / np.dot(d, d), 0.0, 1.0)
            if np.linalg.norm(q - a - t * d) <= eps:
                return True
        else:
            a0, sweep, r = _arc_angles(s)
            v = q - np.asarray(s.centre)
            ang = math.atan2(v[1], v[0])
            f = ((ang - a0 + math.pi) % (2 * math.pi) - math.pi) / sweep
            if abs(np.linalg.norm(v) - r) <= eps and -1e-12 <= f <= 1 + 1e-12:
                return True
    return False


def shape_pslg(shape, lines, h: float) -> tuple[np.ndarray, np.ndarray, int]:
    """The planar straight-line graph Triangle meshes.

    The boundary, split where the `lines` cross it, with every piece
    divided into ceil(length / h) equal parts (equal angles on arcs, so the
    vertices lie on the arcs), and the pieces of the lines inside the shape,
    divided the same way. Returns vertices (M, 2), segments (K, 2) and the
    number of boundary segments (they come first).
    """
    segments = shape.boundary()
    x0, y0, x1, y1 = shape.bounds
    size = max(x1 - x0, y1 - y0)
    eps = 1e-10 * size
    cuts_on_seg: list[list[float]] = [[0.0, 1.0] for _ in segments]
    cuts_on_line: list[list[float]] = [[0.0, 1.0] for _ in lines]
    for j, ln in enumerate(lines):
        for i, s in enumerate(segments):
            for fs, fl in _crossings(s, ln, eps):
                cuts_on_seg[i].append(fs)
                cuts_on_line[j].append(fl)
        for k, other in enumerate(lines):  # perpendicular lines cross each other
            (px, py), (qx, qy) = ln
            (ox, oy), (rx, ry) = other
            if (px == qx) and (oy == ry) and min(ox, rx) <= px <= max(ox, rx) and min(py, qy) <= oy <= max(py, qy):
                cuts_on_line[j].append((oy - py) / (qy - py))
            elif (py == qy) and (ox == rx) and min(oy, ry) <= py <= max(oy, ry) and min(px, qx) <= ox <= max(px, qx):
                cuts_on_line[j].append((ox - px) / (qx - px))

    registry: dict[tuple[int, int], int] = {}
    verts: list[np.ndarray] = []
    count = [0]
    quantum = 1e-9 * size

    def vertex(q) -> int:
        key = (round(q[0] / quantum), round(q[1] / quantum))
        if key not in registry:
            registry[key] = count[0]
            verts.append(np.asarray(q, dtype=float)[None])
            count[0] += 1
        return registry[key]

    edges: list[np.ndarray] = []

    def add_piece(pts: np.ndarray) -> None:
        """A polyline (k, 2) k >= 2: ends through the registry, inner points new."""
        a, b = vertex(pts[0]), vertex(pts[-1])
        inner = pts[1:-1]
        idx = np.arange(count[0], count[0] + len(inner))
        if len(inner):
            verts.append(inner)
            count[0] += len(inner)
        chain = np.concatenate([[a], idx, [b]])
        edges.append(np.column_stack([chain[:-1], chain[1:]]))

    def pieces(s_point, length: float, cuts) -> list[np.ndarray]:
        out = []
        f = np.unique(np.round(np.asarray(cuts), 14))
        for fa, fb in zip(f[:-1], f[1:]):
            if (fb - fa) * length <= eps:
                continue
            n = max(1, math.ceil((fb - fa) * length / h - 1e-9))
            out.append(s_point(fa + (fb - fa) * np.arange(n + 1) / n))
        return out

    for s, cuts in zip(segments, cuts_on_seg):
        for pts in pieces(lambda f, s=s: _seg_point(s, f), segment_length(s), cuts):
            add_piece(pts)
    n_boundary = sum(len(e) for e in edges)
    for ln, cuts in zip(lines, cuts_on_line):
        p, q = np.asarray(ln[0], float), np.asarray(ln[1], float)
        line_point = lambda f, p=p, q=q: p + np.asarray(f)[:, None] * (q - p)  # noqa: E731
        for pts in pieces(line_point, float(np.linalg.norm(q - p)), cuts):
            mid = 0.5 * (pts[0] + pts[-1])
            if len(pts) > 2:
                mid = pts[len(pts) // 2] if len(pts) % 2 else 0.5 * (pts[len(pts) // 2 - 1] + pts[len(pts) // 2])
            if shape.contains(mid[None], tol=0.0)[0] and not _on_boundary(segments, mid, 1e3 * eps):
                add_piece(pts)
    return np.concatenate(verts), np.concatenate(edges), n_boundary
