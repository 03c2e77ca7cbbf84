"""Body-fitted triangular meshes of the case shapes.

The default mesher, "triangle", places the points itself and has Triangle
(J. R. Shewchuk's, through the `triangle` package) triangulate them: the
shape's boundary is discretised at the target size (straight edges
exactly, arcs by vertices on the arc), the finite sides of the given boxes
(leader regions) are embedded as mesh lines where they cut the shape
(`shape_pslg`); `fem.placement` adds corner points, a boundary row and an
equilateral lattice, smooths a band near the boundary, and Triangle's
constrained Delaunay triangulation (no point added) joins them. Where that
mesh is not better than Triangle's own refinement can guarantee (smallest
angle `PLACED_MIN_ANGLE`, radius ratio `PLACED_RADIUS_RATIO`), Triangle's
quality refinement of the same boundary is used instead (minimum angle
`MIN_ANGLE`, maximum area `AREA_FACTOR` equilateral triangles of side h;
mesher "triangle-refine" takes it always), followed by a quality pass
(`_quality_pass`: the placement's smoothing over every vertex on no
segment, Triangle joining the points again, its subsegments and area bound
kept; method "smoothed"). So every element lies wholly
inside or wholly outside each box and a box's DOF set is exactly its
region. gmsh (the optional extra ``pip install .[gmsh]``) is the other
mesher behind `triangulate`. Measured (benchmarks/bench_fem.py): the placed
meshes of the catalogue's dog-bones reach 44.9 degrees where the refinement
has 34.0 and gmsh 38.6-41.2; on all 24 distinct meshes of the catalogue the
default mesher's smallest angle, 1 % quantile of the smallest angles and
worst radius ratio are each at least gmsh's.
Meshes are first order: P2 elements are built on them by scikit-fem.

Region tags: ``mesh.subdomains[name]`` are the elements inside box `name`,
``mesh.boundaries[name]`` the boundary facets inside it, and
``mesh.boundaries["boundary"]`` every boundary facet.

Meshes are memoised in the process and cached on disk (see `cache_dir`).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import threading
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import skfem

from ..geometry import Box, Segment

_GMSH_LOCK = threading.Lock()

#: Meshers `triangulate` knows: "triangle" (points placed, Triangle's
#: constrained Delaunay triangulation; the refinement, smoothed, where that is worse),
#: "triangle-refine" (Triangle's quality refinement alone), "gmsh".
MESHERS = ("triangle", "triangle-refine", "gmsh")
#: Triangle's quality bound: no angle below this (degrees) away from input
#: angles smaller than it (the shape's corners are all 90 degrees or more).
#: 34 is as high as Triangle goes reliably here: at 35 it did not finish in
#: 15 s on three of the catalogue's five distinct meshes (tensile_square_fracture,
#: astm_square, astm_square_rectangle; the other two took milliseconds), at
#: 36 on any of them; gmsh's meshes of the same shapes reach 40-41 (26.6 at
#: the square grips' corners), with the 1st percentile of their smallest
#: angles at 44-45 against Triangle's 34.5-34.8. Measured: benchmarks/bench_fem.py
#: (its catalogue quality table), the catalogue in tests/fem.
MIN_ANGLE = 34.0
#: Triangle's maximum area, in units of the equilateral triangle of side h:
#: chosen so that Triangle and gmsh (MeshSizeMax = h) give about the same
#: number of vertices for the same h (measured: benchmarks/bench_fem.py;
#: at MIN_ANGLE 34, ASTM Type I at 1e5 DOFs 55 598 vertices against gmsh's 51 811).
AREA_FACTOR = 1.8
#: Environment variable choosing the mesher when none is given (default "triangle").
MESHER_ENV = "PBD_VS_FEM_MESHER"
#: Environment variable naming the on-disk mesh cache directory; "off"
#: (or "0", "none", "") disables the cache.
CACHE_ENV = "PBD_VS_FEM_CACHE"
#: Part of every cache key: bump it when the meshes a version makes change.
MESH_FORMAT = 4
#: The placed mesh replaces the refinement's only with its smallest angle at
#: least PLACED_MIN_ANGLE (degrees) and its worst 2 r_in / R_circ at least
#: PLACED_RADIUS_RATIO: above the refinement's bounds (34; 0.567, the worst
#: radius ratio a triangle with no angle below 34 can have) and above every
#: refinement mesh measured on the catalogue (34.0-34.3; 0.567-0.601).
PLACED_MIN_ANGLE = 36.0
PLACED_RADIUS_RATIO = 0.65
#: A placed mesh below PLACED_GOOD_ANGLE (degrees) or PLACED_GOOD_RATIO, but
#: within the bounds above, is set against the smoothed refinement, and the
#: one with the larger smallest angle is taken (measured: the ASTM square
#: lattice's cell union, placed 37.4 / 40.2 / 0.658, smoothed 39.4 / 41.3 /
#: 0.735 in min angle / 1 % quantile / 2r/R; every other placed mesh of the
#: catalogue is above both, the dog-bones at 44.9 and 0.84 or more).
PLACED_GOOD_ANGLE = 40.0
PLACED_GOOD_RATIO = 0.75
#: Rounds of the quality pass over the refinement's mesh (the default
#: mesher's fallback, `_quality_pass`): ODT, max-min-angle search,
#: radius-ratio search. Measured on the catalogue's 12 refined meshes
#: (benchmarks/mesh_quality_study.py section 6): (3, 6, 1) is at least gmsh
#: on all three measures on all 12 (the 1 % quantile on the ASTM cell union
#: 42.9 against gmsh's 42.4); (4, 4, 2) loses that quantile (42.2), more ODT
#: rounds (8, 8, 0) pull a vertex out of place there (22.6 degrees), fewer
#: (2, 6, 1) leave the honeycomb's ratio below gmsh's (0.659 against 0.684).
QUALITY_ROUNDS = (3, 6, 1)


@dataclass(frozen=True)
class ShapeMesh:
    """A mesh of a shape.

    mesh : skfem.MeshTri, vertices ``p`` (2, Nv), triangles ``t`` (3, Ne),
        tagged as the module docstring says.
    h : target element size.
    deviation : an upper bound of the distance between the mesh boundary
        and the true boundary (sagitta of the boundary chords on arcs).
    min_angle : the smallest interior angle of any triangle (degrees).
    method : how it was made: "placed" or "smoothed" (mesher "triangle"),
        "refined" (mesher "triangle-refine"), "gmsh".
    """

    mesh: skfem.MeshTri
    h: float
    deviation: float
    min_angle: float = float("nan")
    method: str = ""


def _check_h(h) -> float:
    if isinstance(h, bool) or not isinstance(h, (int, float)) or not (h > 0) or not math.isfinite(h):
        raise ValueError(f"mesh size h must be a positive number, got {h!r}")
    return float(h)


def _cut_lines(boxes, bounds) -> list[tuple[tuple[float, float], tuple[float, float]]]:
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


# ---------------------------------------------------------------- the PSLG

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


def _seg_length(s: Segment) -> float:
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
        for pts in pieces(lambda f, s=s: _seg_point(s, f), _seg_length(s), cuts):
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


# ---------------------------------------------------------------- meshers

def _refined_triangles(shape, V: np.ndarray, S: np.ndarray, nb: int, h: float,
                       smoothed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Triangle's quality refinement of the PSLG (V, S) (`MIN_ANGLE`, area
    bound); `smoothed`: then its quality pass (`_quality_pass`)."""
    import triangle

    area = AREA_FACTOR * math.sqrt(3.0) / 4.0 * h * h
    # p: PSLG; q: quality; a: maximum area; Q: quiet. Triangle may split
    # segments, the boundary's included (beside a short boundary piece it
    # must, to reach MIN_ANGLE; forbidding it, -Y, left 25-27 degree
    # triangles at 33-34): segment k carries marker k + 2, so do the points
    # Triangle adds on it, and those on an arc's chord go onto the arc.
    opts = f"pq{MIN_ANGLE:g}a{area:.17g}Q"
    markers = (np.arange(len(S)) + 2)[:, None]
    try:
        out = triangle.triangulate({"vertices": V, "segments": S, "segment_markers": markers}, opts)
    except Exception as e:  # Triangle reports failures as bare exceptions
        raise ValueError(
            f"Triangle could not mesh the shape with h = {h!r} ({e}); accepted: another mesh size h"
        ) from None
    t = out.get("triangles")
    if t is None or len(t) == 0:
        raise ValueError(f"Triangle produced no triangles for mesh size h = {h!r}")
    p = np.asarray(out["vertices"], dtype=float)
    _onto_arcs(shape, V, S[:nb], p, np.asarray(out["vertex_markers"]).ravel(), len(V))
    t = np.asarray(t, dtype=np.int64)
    if smoothed:
        return _quality_pass(p, t, np.asarray(out["segments"], dtype=np.int64), area)
    return p, t


def _quality_pass(p: np.ndarray, t: np.ndarray, segments: np.ndarray, area: float) -> tuple[np.ndarray, np.ndarray]:
    """The refinement's mesh (p, t) smoothed: every vertex that is on no
    (sub)segment moves (`placement.smooth`: ODT, the max-min-angle search,
    the radius-ratio search, each round followed by Triangle's constrained
    Delaunay triangulation of the same points with the subsegments kept, no
    point added, no triangle larger than the refinement's bound `area`);
    the vertices on the boundary and on the embedded box sides stay where
    Triangle put them. Kept where it is a valid mesh of all the points whose
    smallest angle and worst radius ratio are at least the refinement's
    (the refinement's mesh otherwise)."""
    from . import placement

    free = np.ones(len(p), bool)
    free[segments.ravel()] = False
    try:
        odt_rounds, search_rounds, ratio_rounds = QUALITY_ROUNDS
        q, u = placement.smooth(p, t, segments, free, odt_rounds=odt_rounds, search_rounds=search_rounds,
                                ratio_rounds=ratio_rounds, amax=2.0 * area)
    except Exception:  # Triangle's bare exceptions: the refinement's mesh stands
        return p, t
    if len(u) == 0 or np.bincount(u.ravel(), minlength=len(q)).min() == 0:
        return p, t
    s0, r0, _ = placement.worst(p, t)
    s1, r1, c1 = placement.worst(q, u)
    if c1 > 0 and s1 >= s0 and r1 >= r0:
        return q, u
    return p, t


def _placed_quality(p: np.ndarray, t: np.ndarray) -> tuple[float, float] | None:
    """The smallest angle (degrees) and worst 2 r / R of a valid mesh of its
    points (every point a vertex, no two points at one place,
    counter-clockwise); None for an invalid one."""
    from .placement import worst

    if len(t) == 0 or np.bincount(t.ravel(), minlength=len(p)).min() == 0:
        return None
    sine, ratio, cross = worst(p, t)
    if not cross > 0:
        return None
    return math.degrees(math.asin(min(sine, 1.0))), ratio


def _placed_quality_ok(p: np.ndarray, t: np.ndarray, min_angle: float = PLACED_MIN_ANGLE,
                       radius_ratio: float = PLACED_RADIUS_RATIO, quality=None) -> bool:
    """The placed mesh is kept when it is a valid mesh of its points (every
    point a vertex, no two points at one place, counter-clockwise) and beats
    the refinement's bounds: smallest angle at least `min_angle` (degrees;
    default `PLACED_MIN_ANGLE`), worst 2 r / R at least `radius_ratio`
    (default `PLACED_RADIUS_RATIO`). `quality`: `_placed_quality`'s answer,
    where known."""
    q = _placed_quality(p, t) if quality is None else quality
    return q is not None and q[0] >= min_angle and q[1] >= radius_ratio


def _triangle_triangles(shape, lines, h: float, method: str = "auto", info: dict | None = None):
    """Triangle's mesh of the shape: `method` "placed" (points placed by
    `fem.placement`, Triangle's constrained Delaunay triangulation of them),
    "refined" (Triangle's quality refinement) or "auto" (placed where it
    passes `_placed_quality_ok`, otherwise the refinement with its quality
    pass: "smoothed")."""
    V, S, nb = shape_pslg(shape, lines, h)
    if method in ("auto", "placed"):
        from . import placement

        try:
            p, t = placement.placed_triangles(shape, V, S, nb, h)
        except Exception:  # Triangle's bare exceptions, a point lost: the refinement is the fallback
            p = t = None
        grade = _placed_quality(p, t) if p is not None and method == "auto" else None
        ok = p is not None and (method == "placed" or _placed_quality_ok(p, t, quality=grade))
        if ok and method == "auto" and not _placed_quality_ok(p, t, PLACED_GOOD_ANGLE, PLACED_GOOD_RATIO, grade):
            # a placed mesh between the bounds: the smoothed refinement where its smallest angle is larger
            from .placement import worst

            q, u = _refined_triangles(shape, V, S, nb, h, smoothed=True)
            if worst(q, u)[0] > worst(p, t)[0]:
                if info is not None:
                    info["method"] = "smoothed"
                return q, u
        if ok:
            if info is not None:
                info["method"] = "placed"
            return p, t
        if method == "placed":
            raise ValueError(f"the point placement could not mesh the shape with h = {h!r}; "
                             "accepted: another mesh size h, or mesher 'triangle-refine'")
    if info is not None:
        info["method"] = "refined" if method == "refined" else "smoothed"
    return _refined_triangles(shape, V, S, nb, h, smoothed=method != "refined")


def _onto_arcs(shape, V: np.ndarray, S: np.ndarray, p: np.ndarray, markers: np.ndarray, n_input: int) -> None:
    """Move the vertices Triangle added on the boundary pieces of arcs (their
    chords) radially onto the arcs, in place. `S` are the boundary segments
    (marker k + 2 for segment k), the first `n_input` vertices the PSLG's."""
    new = np.arange(n_input, len(p))
    seg = markers[new] - 2
    on_boundary = (seg >= 0) & (seg < len(S))
    new, seg = new[on_boundary], seg[on_boundary]
    if not len(new):
        return
    x0, y0, x1, y1 = shape.bounds
    eps = 1e-9 * max(x1 - x0, y1 - y0)
    a, b = V[S[:, 0]], V[S[:, 1]]
    for s in shape.boundary():
        if s.kind != "arc":
            continue
        c = np.asarray(s.centre, dtype=float)
        r = math.hypot(s.start[0] - c[0], s.start[1] - c[1])
        chord = (np.abs(np.hypot(*(a - c).T) - r) < eps) & (np.abs(np.hypot(*(b - c).T) - r) < eps)
        k = new[chord[seg]]
        d = p[k] - c
        p[k] = c + r * d / np.hypot(*d.T)[:, None]


def _gmsh_triangles(shape, lines, h: float):
    try:
        import gmsh
    except ImportError:
        raise ValueError("mesher 'gmsh' needs the gmsh package (pip install .[gmsh]); accepted: mesher 'triangle'") from None

    segments = shape.boundary()
    with _GMSH_LOCK:
        # gmsh installs a SIGINT handler unless told not to, which only a
        # process's main thread may do (Dask workers mesh from threads).
        main = threading.current_thread() is threading.main_thread()
        gmsh.initialize(["-noenv"], readConfigFiles=False, interruptible=main)
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            gmsh.option.setNumber("General.Verbosity", 0)
            gmsh.model.add("shape")
            occ = gmsh.model.occ
            pts = [occ.addPoint(s.start[0], s.start[1], 0.0) for s in segments]
            curves = []
            for i, s in enumerate(segments):
                a, b = pts[i], pts[(i + 1) % len(pts)]
                if s.kind == "line":
                    curves.append(occ.addLine(a, b))
                else:
                    c = occ.addPoint(s.centre[0], s.centre[1], 0.0)
                    curves.append(occ.addCircleArc(a, c, b))
            loop = occ.addCurveLoop(curves)
            surf = occ.addPlaneSurface([loop])
            if lines:
                cuts = [
                    occ.addLine(occ.addPoint(p[0], p[1], 0.0), occ.addPoint(q[0], q[1], 0.0))
                    for p, q in lines
                ]
                occ.fragment([(2, surf)], [(1, c) for c in cuts])
            occ.synchronize()
            # Line pieces that fell outside the body are free curves; drop them.
            in_surface = set()
            for _, s in gmsh.model.getEntities(2):
                _, down = gmsh.model.getAdjacencies(2, s)
                in_surface.update(int(d) for d in down)
                # curves embedded inside a surface by the fragment
                in_surface.update(int(c) for _, c in gmsh.model.mesh.getEmbedded(2, s) if _ == 1)
            free = [(1, c) for _, c in gmsh.model.getEntities(1) if c not in in_surface]
            if free:
                gmsh.model.removeEntities(free, recursive=True)
            gmsh.option.setNumber("Mesh.MeshSizeMax", h)
            gmsh.option.setNumber("Mesh.MeshSizeMin", 0.0)
            gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
            gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
            gmsh.option.setNumber("Mesh.Algorithm", 6)
            gmsh.option.setNumber("Mesh.ElementOrder", 1)
            try:
                gmsh.model.mesh.generate(2)
            except Exception as e:  # gmsh reports every failure as a bare Exception
                raise ValueError(
                    f"gmsh could not mesh the shape with h = {h!r} ({e}); accepted: another mesh size h"
                ) from None
            tags, coords, _ = gmsh.model.mesh.getNodes()
            etypes, _, enodes = gmsh.model.mesh.getElements(2)
        finally:
            gmsh.finalize()
    tri = [n for et, n in zip(etypes, enodes) if et == 2]
    if not tri:
        raise ValueError(f"gmsh produced no triangles for mesh size h = {h!r}")
    t = np.concatenate(tri).reshape(-1, 3)
    p = coords.reshape(-1, 3)[:, :2]
    # gmsh tags are arbitrary positive integers: renumber to 0..N-1 over used nodes
    lookup = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    lookup[tags.astype(np.int64)] = np.arange(len(tags))
    t = lookup[t.astype(np.int64)]
    used, t = np.unique(t, return_inverse=True)
    return p[used], t.reshape(-1, 3)


def triangulate(shape, lines, h: float, mesher: str = "triangle", info: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 2) and triangles (M, 3) of `shape` at size `h`, with the
    axis-aligned `lines` ((x0, y0), (x1, y1)) embedded where inside it.

    The one place a mesher is called: `mesher` is one of `MESHERS`. A dict
    `info` gets the method used under "method" ("placed", "smoothed",
    "refined", "gmsh").
    """
    if mesher == "triangle":
        return _triangle_triangles(shape, lines, h, "auto", info)
    if mesher == "triangle-refine":
        return _triangle_triangles(shape, lines, h, "refined", info)
    if mesher == "gmsh":
        if info is not None:
            info["method"] = "gmsh"
        return _gmsh_triangles(shape, lines, h)
    raise ValueError(f"unknown mesher {mesher!r}; accepted: {', '.join(MESHERS)}")


# ---------------------------------------------------------------- post-processing

def _bandwidth_order(p: np.ndarray, t: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Renumber the vertices into a banded order.

    Meshers number vertices in the order they create them, which scatters
    neighbours across memory; a banded numbering makes assembly, the
    sparse products and the AMG hierarchy cache-friendly (at 1e6 DOFs the
    AMG solve is about a third faster, with fewer CG iterations, than in
    gmsh's order). The vertices are sorted in strips of width h across the
    long axis of the shape, serpentine within the strips: the level sets
    reverse Cuthill-McKee finds on these elongated shapes, at the cost of
    one sort (RCM's graph search was a third of the meshing time at 1e6).
    """
    n = len(p)
    long_axis = int(np.ptp(p[:, 1]) > np.ptp(p[:, 0]))
    u, v = p[:, long_axis], p[:, 1 - long_axis]
    strip = np.floor((u - u.min()) / h).astype(np.int64)
    v = np.where(strip % 2 == 1, -v, v)
    perm = np.lexsort((v, strip))
    inverse = np.empty(n, dtype=np.int64)
    inverse[perm] = np.arange(n)
    return p[perm], inverse[t]


def _oriented(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    t = t.copy()
    flip = det < 0
    t[flip, 1], t[flip, 2] = t[flip, 2].copy(), t[flip, 1].copy()
    return t


def min_angle(p: np.ndarray, t: np.ndarray) -> float:
    """The smallest interior angle (degrees) of triangles t (3, M) on vertices p (2, N)."""
    x, y = p[0][t], p[1][t]  # (3, M)
    l2 = [(x[(k + 1) % 3] - x[(k + 2) % 3]) ** 2 + (y[(k + 1) % 3] - y[(k + 2) % 3]) ** 2 for k in range(3)]
    # the smallest angle of a triangle is opposite its shortest edge (law of cosines)
    a2 = np.minimum(np.minimum(l2[0], l2[1]), l2[2])
    s = l2[0] + l2[1] + l2[2]
    bc = np.sqrt(np.maximum(l2[0] * l2[1], np.maximum(l2[1] * l2[2], l2[0] * l2[2])))
    b2c2 = s - a2
    # b c is the product of the two longer edges: the largest pairwise product
    cos = (b2c2 - a2) / (2.0 * bc)
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0).max())))


def angle_quality(p: np.ndarray, t: np.ndarray) -> dict:
    """Quality of triangles t (3, M) on vertices p (2, N).

    min_angle : the smallest interior angle (degrees);
    angle_p1 : the 1st percentile of the triangles' smallest angles;
    radius_ratio : the worst 2 r_in / R_circ (1 for the equilateral triangle).
    """
    x, y = p[0][t], p[1][t]
    L = np.stack([np.hypot(x[(k + 1) % 3] - x[(k + 2) % 3], y[(k + 1) % 3] - y[(k + 2) % 3]) for k in range(3)])
    a = np.sort(L, axis=0)  # the smallest angle is opposite the shortest edge
    smallest = np.degrees(np.arccos(np.clip((a[1] ** 2 + a[2] ** 2 - a[0] ** 2) / (2 * a[1] * a[2]), -1.0, 1.0)))
    s = 0.5 * L.sum(axis=0)
    area = np.sqrt(np.maximum(s * (s - L[0]) * (s - L[1]) * (s - L[2]), 0.0))
    # r_in = area / s, R_circ = abc / (4 area)
    ratio = 8.0 * area * area / (s * L[0] * L[1] * L[2])
    return {"min_angle": float(smallest.min()), "angle_p1": float(np.percentile(smallest, 1)),
            "radius_ratio": float(ratio.min())}


def facet_arrays(t: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """scikit-fem's ``facets`` (2, F), ``t2f`` (3, M) and ``f2t`` (2, F) of triangles t (3, M).

    The same arrays as ``MeshTri.facets/t2f/f2t`` (facets sorted, local
    facet k of a triangle joins its vertices [[0, 1], [1, 2], [0, 2]][k];
    ``f2t[1] == -1`` on the boundary), from one sort of integer keys
    instead of scikit-fem's column-wise ``np.unique(axis=1)``.
    """
    t = np.asarray(t)
    m = t.shape[1]
    a = np.concatenate([t[0], t[1], t[0]]).astype(np.int64)
    b = np.concatenate([t[1], t[2], t[2]]).astype(np.int64)
    key = np.minimum(a, b)
    key *= n_vertices
    key += np.maximum(a, b)
    del a, b
    order = np.argsort(key)
    ks = key[order]
    del key
    first = np.empty(len(ks), dtype=bool)
    first[0] = True
    np.not_equal(ks[1:], ks[:-1], out=first[1:])
    start = np.flatnonzero(first)
    count = np.diff(np.r_[start, len(ks)])
    if count.max() > 2:
        raise ValueError("the triangles are not a valid mesh: a facet is shared by more than two triangles")
    # scikit-fem lists a facet's two triangles in local-facet-major order:
    # put each pair's occurrences in that order (the sort above is unstable)
    pair = start[count == 2]
    swap = pair[order[pair] > order[pair + 1]]
    order[swap], order[swap + 1] = order[swap + 1], order[swap].copy()
    fid = np.empty(len(ks), dtype=np.int32)
    fid[order] = np.cumsum(first, dtype=np.int32) - 1
    kf = ks[start]
    facets = np.vstack([kf // n_vertices, kf % n_vertices]).astype(np.int32)
    elem = (order % m).astype(np.int32)
    f2t = np.vstack([elem[start], np.where(count == 2, elem[np.minimum(start + 1, len(ks) - 1)], -1)])
    return facets, fid.reshape(3, m), f2t.astype(np.int32)


def _tagged_mesh(p: np.ndarray, t: np.ndarray, regions: dict[str, Box], facets=None) -> skfem.MeshTri:
    """A MeshTri of p (2, N), t (3, M) tagged with the regions, its facet
    arrays built once (`facets` = (facets, t2f, f2t) if known)."""
    if facets is None:
        facets = facet_arrays(t, p.shape[1])
    fa, t2f, f2t = facets
    bf = np.flatnonzero(f2t[1] == -1).astype(np.int32)
    centroids = p[:, t].mean(axis=1).T
    mids = p[:, fa[:, bf]].mean(axis=1).T
    sub = {name: np.flatnonzero(box.contains(centroids)) for name, box in regions.items()}
    bnd = {name: bf[box.contains(mids)] for name, box in regions.items()}
    bnd["boundary"] = bf
    mesh = skfem.MeshTri(p, t, _boundaries=bnd, _subdomains=sub, sort_t=False)
    # the facet arrays scikit-fem would otherwise rebuild on first use
    mesh._facets, mesh._t2f, mesh._f2t = fa, t2f, f2t
    return mesh


def tag_regions(mesh: skfem.MeshTri, regions: dict[str, Box]) -> skfem.MeshTri:
    """The mesh with subdomains and boundaries named after `regions`.

    An element belongs to a region when its centroid does; a boundary facet
    when its midpoint does (exact on a mesh conforming to the boxes).
    """
    return _tagged_mesh(mesh.p, mesh.t, regions)


def _deviation(shape, mesh: skfem.MeshTri) -> float:
    bf = mesh.boundaries["boundary"]
    ends = mesh.p[:, mesh.facets[:, bf]]
    lmax = float(np.max(np.linalg.norm(ends[:, 0] - ends[:, 1], axis=0)))
    dev = 0.0
    for s in shape.boundary():
        if s.kind == "arc":
            r = math.hypot(s.start[0] - s.centre[0], s.start[1] - s.centre[1])
            half = min(0.5 * lmax, r)
            dev = max(dev, r - math.sqrt(r * r - half * half))
    return dev


# ---------------------------------------------------------------- the disk cache

def cache_dir() -> Path | None:
    """Where meshes are cached on disk, or None when the cache is off.

    ``$PBD_VS_FEM_CACHE`` if set ("off", "0", "none" or empty: no cache),
    else ``$XDG_CACHE_HOME/pbd-vs-fem/meshes`` (``~/.cache`` without XDG).
    """
    v = os.environ.get(CACHE_ENV)
    if v is not None:
        if v.strip().lower() in ("", "0", "off", "none", "false"):
            return None
        return Path(v).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pbd-vs-fem" / "meshes"


def cache_key(shape, h: float, boxes, mesher: str) -> str:
    """The file name a mesh is cached under: a hash of everything it depends on."""
    import triangle

    from . import placement

    text = repr((MESH_FORMAT, mesher, MIN_ANGLE, AREA_FACTOR, getattr(triangle, "__version__", ""),
                 PLACED_MIN_ANGLE, PLACED_RADIUS_RATIO, PLACED_GOOD_ANGLE, PLACED_GOOD_RATIO, QUALITY_ROUNDS,
                 placement.ALGORITHM, shape, float(h), tuple(boxes)))
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _cache_load(path: Path, regions: dict[str, Box]):
    try:
        with np.load(path, allow_pickle=False) as z:
            names = [str(n) for n in z["names"]]
            if names != list(regions):
                return None
            return (z["p"], z["t"], (z["facets"], z["t2f"], z["f2t"]), float(z["deviation"]),
                    float(z["min_angle"]), str(z["method"]))
    except Exception:  # missing, truncated or foreign file: mesh again
        return None


def _cache_store(path: Path, mesh: skfem.MeshTri, regions, deviation: float, angle: float, method: str) -> None:
    """Write atomically: a temporary in the same directory, then rename over."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, p=mesh.p, t=mesh.t, facets=mesh.facets, t2f=mesh.t2f, f2t=mesh.f2t,
                         names=np.array(list(regions), dtype=str), deviation=deviation, min_angle=angle,
                         method=np.array(method))
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
    except OSError:  # a read-only or full cache directory only costs the next run a re-mesh
        pass


# ---------------------------------------------------------------- public

def _build(shape, h: float, boxes: tuple[tuple[str, Box], ...], mesher: str) -> ShapeMesh:
    regions = dict(boxes)
    d = cache_dir()
    path = d / f"{cache_key(shape, h, boxes, mesher)}.npz" if d is not None else None
    if path is not None:
        hit = _cache_load(path, regions)
        if hit is not None:
            p, t, facets, dev, angle, method = hit
            return ShapeMesh(_tagged_mesh(p, t, regions, facets), h, dev, angle, method)
    info: dict = {}
    p, t = triangulate(shape, _cut_lines([b for _, b in boxes], shape.bounds), h, mesher, info)
    if mesher == "gmsh":  # Triangle's triangles are counter-clockwise already
        t = _oriented(p, t)
    p, t = _bandwidth_order(p, t, h)
    p, t = np.ascontiguousarray(p.T), np.ascontiguousarray(t.T.astype(np.int32))
    mesh = _tagged_mesh(p, t, regions)
    dev, angle = _deviation(shape, mesh), min_angle(p, t)
    if path is not None:
        _cache_store(path, mesh, regions, dev, angle, info["method"])
    return ShapeMesh(mesh=mesh, h=h, deviation=dev, min_angle=angle, method=info["method"])


@lru_cache(maxsize=32)
def _mesh_cached(shape, h: float, boxes: tuple[tuple[str, Box], ...], mesher: str) -> ShapeMesh:
    return _build(shape, h, boxes, mesher)


def mesh_shape(shape, h: float, regions: dict[str, Box] | None = None, mesher: str | None = None) -> ShapeMesh:
    """Mesh `shape` (Rectangle, ASTMD638, Polygon) with element size `h`.

    The finite sides of each box in `regions` (name -> Box) are embedded
    where they cut the shape, and the mesh is tagged with the region names.
    Results are memoised on (shape, h, regions, mesher) in the process and
    cached on disk (`cache_dir`): meshing the same case for many Poisson
    ratios, or in the next run, costs one meshing. `mesher` is one of
    `MESHERS`; None takes ``$PBD_VS_FEM_MESHER``, else "triangle".
    """
    h = _check_h(h)
    if mesher is None:
        mesher = os.environ.get(MESHER_ENV) or "triangle"
    if mesher not in MESHERS:
        raise ValueError(f"unknown mesher {mesher!r}; accepted: {', '.join(MESHERS)}")
    boxes = tuple((regions or {}).items())
    for name, b in boxes:
        if not isinstance(b, Box):
            raise ValueError(f"region {name!r} must be a Box, got {type(b).__name__}")
    x0, y0, x1, y1 = shape.bounds
    n_est = (x1 - x0) * (y1 - y0) / (0.433 * h * h)
    if n_est > 2e7:
        raise ValueError(f"mesh size h = {h!r} would give about {n_est:.1e} triangles; accepted: at most 2e7")
    return _mesh_cached(shape, h, boxes, mesher)


def case_mesh(case, h: float) -> ShapeMesh:
    """Mesh of a case's shape conforming to, and tagged with, its leader regions."""
    return mesh_shape(case.shape, h, {r.name: r.region for r in case.leaders})


def distorted_square(n: int, amplitude: float = 0.25, seed: int = 0, L: float = 1.0) -> skfem.MeshTri:
    """An n x n tensor mesh of [0, L]^2 with its interior vertices moved at random.

    Each interior vertex moves by up to `amplitude` * L / n in each direction
    (amplitude < 0.5 keeps every triangle valid); used by the patch test.
    """
    m = skfem.MeshTri.init_tensor(np.linspace(0, L, n + 1), np.linspace(0, L, n + 1))
    rng = np.random.default_rng(seed)
    p = m.p.copy()
    interior = m.interior_nodes()
    p[:, interior] += amplitude * (L / n) * rng.uniform(-1, 1, size=(2, len(interior)))
    return skfem.MeshTri(p, m.t)
