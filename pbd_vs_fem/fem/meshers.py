"""The meshers behind `triangulate`, the one place a mesher is called.

"triangle" (the default): `fem.placement` places the points (corner
points, a boundary row, an equilateral lattice, a smoothed band) and
Triangle's constrained Delaunay triangulation joins them; where that mesh
is not better than Triangle's own refinement can guarantee (smallest angle
`PLACED_MIN_ANGLE`, radius ratio `PLACED_RADIUS_RATIO`), Triangle's
quality refinement of the same boundary is used instead (minimum angle
`MIN_ANGLE`, maximum area `AREA_FACTOR` equilateral triangles of side h),
followed by a quality pass (`_quality_pass`; method "smoothed").
"triangle-refine" takes the refinement always; "gmsh" (the optional extra
``pip install .[gmsh]``) is the other mesher.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import triangle

from . import placement
from .placement import worst
from .pslg import shape_pslg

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


def _refined_triangles(shape, V: np.ndarray, S: np.ndarray, nb: int, h: float,
                       smoothed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Triangle's quality refinement of the PSLG (V, S) (`MIN_ANGLE`, area
    bound); `smoothed`: then its quality pass (`_quality_pass`)."""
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
    s0, r0, _ = worst(p, t)
    s1, r1, c1 = worst(q, u)
    if c1 > 0 and s1 >= s0 and r1 >= r0:
        return q, u
    return p, t


def _placed_quality(p: np.ndarray, t: np.ndarray) -> tuple[float, float] | None:
    """The smallest angle (degrees) and worst 2 r / R of a valid mesh of its
    points (every point a vertex, no two points at one place,
    counter-clockwise); None for an invalid one."""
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
        try:
            p, t = placement.placed_triangles(shape, V, S, nb, h)
        except Exception:  # Triangle's bare exceptions, a point lost: the refinement is the fallback
            p = t = None
        grade = _placed_quality(p, t) if p is not None and method == "auto" else None
        ok = p is not None and (method == "placed" or _placed_quality_ok(p, t, quality=grade))
        if ok and method == "auto" and not _placed_quality_ok(p, t, PLACED_GOOD_ANGLE, PLACED_GOOD_RATIO, grade):
            # a placed mesh between the bounds: the smoothed refinement where its smallest angle is larger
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
        import gmsh  # lazy: optional (the [gmsh] extra)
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
