"""Body-fitted triangular meshes of the case shapes (gmsh, OCC kernel).

The mesh meets the shape's straight edges exactly and puts its boundary
vertices on the arcs; the finite sides of the given boxes (leader regions)
are embedded as mesh lines where they cut the shape, so every element lies
wholly inside or wholly outside each box and a box's DOF set is exactly
its region. Meshes are first order: P2 elements are built on them by
scikit-fem (an order-2 gmsh file loses its tags in scikit-fem).

Region tags: ``mesh.subdomains[name]`` are the elements inside box `name`,
``mesh.boundaries[name]`` the boundary facets inside it, and
``mesh.boundaries["boundary"]`` every boundary facet.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import skfem

from ..geometry import Box, Segment

_GMSH_LOCK = threading.Lock()


@dataclass(frozen=True)
class ShapeMesh:
    """A mesh of a shape.

    mesh : skfem.MeshTri, vertices ``p`` (2, Nv), triangles ``t`` (3, Ne),
        tagged as the module docstring says.
    h : target element size.
    deviation : an upper bound of the distance between the mesh boundary
        and the true boundary (sagitta of the boundary chords on arcs).
    """

    mesh: skfem.MeshTri
    h: float
    deviation: float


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


def _gmsh_triangles(segments: tuple[Segment, ...], lines, h: float):
    import gmsh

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


def _bandwidth_order(p: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Renumber the vertices by reverse Cuthill-McKee.

    gmsh numbers vertices in the order it creates them, which scatters
    neighbours across memory; a banded numbering makes assembly, the
    sparse products and the AMG hierarchy cache-friendly (at 1e6 DOFs the
    AMG solve is about a third faster, with fewer CG iterations).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    n = len(p)
    a, b = t[:, [0, 1, 2]].ravel(), t[:, [1, 2, 0]].ravel()
    G = csr_matrix((np.ones(2 * len(a), dtype=np.int8), (np.r_[a, b], np.r_[b, a])), shape=(n, n))
    perm = reverse_cuthill_mckee(G, symmetric_mode=True)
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


def tag_regions(mesh: skfem.MeshTri, regions: dict[str, Box]) -> skfem.MeshTri:
    """The mesh with subdomains and boundaries named after `regions`.

    An element belongs to a region when its centroid does; a boundary facet
    when its midpoint does (exact on a mesh conforming to the boxes).
    """
    centroids = mesh.p[:, mesh.t].mean(axis=1).T
    bf = mesh.boundary_facets()
    mids = mesh.p[:, mesh.facets[:, bf]].mean(axis=1).T
    sub = {name: np.flatnonzero(box.contains(centroids)) for name, box in regions.items()}
    bnd = {name: bf[box.contains(mids)] for name, box in regions.items()}
    bnd["boundary"] = bf
    return mesh.with_subdomains(sub).with_boundaries(bnd)


@lru_cache(maxsize=32)
def _mesh_cached(shape, h: float, boxes: tuple[tuple[str, Box], ...]) -> ShapeMesh:
    segments = shape.boundary()
    p, t = _gmsh_triangles(segments, _cut_lines([b for _, b in boxes], shape.bounds), h)
    p, t = _bandwidth_order(p, _oriented(p, t))
    mesh = skfem.MeshTri(np.ascontiguousarray(p.T), np.ascontiguousarray(t.T), sort_t=False)
    mesh = tag_regions(mesh, dict(boxes))
    bf = mesh.boundary_facets()
    ends = mesh.p[:, mesh.facets[:, bf]]
    lmax = float(np.max(np.linalg.norm(ends[:, 0] - ends[:, 1], axis=0)))
    dev = 0.0
    for s in segments:
        if s.kind == "arc":
            r = math.hypot(s.start[0] - s.centre[0], s.start[1] - s.centre[1])
            half = min(0.5 * lmax, r)
            dev = max(dev, r - math.sqrt(r * r - half * half))
    return ShapeMesh(mesh=mesh, h=h, deviation=dev)


def mesh_shape(shape, h: float, regions: dict[str, Box] | None = None) -> ShapeMesh:
    """Mesh `shape` (Rectangle, ASTMD638, Polygon) with element size `h`.

    The finite sides of each box in `regions` (name -> Box) are embedded
    where they cut the shape, and the mesh is tagged with the region names.
    Results are cached on (shape, h, regions): meshing the same case for
    many Poisson ratios costs one gmsh run.
    """
    h = _check_h(h)
    boxes = tuple((regions or {}).items())
    for name, b in boxes:
        if not isinstance(b, Box):
            raise ValueError(f"region {name!r} must be a Box, got {type(b).__name__}")
    x0, y0, x1, y1 = shape.bounds
    n_est = (x1 - x0) * (y1 - y0) / (0.433 * h * h)
    if n_est > 2e7:
        raise ValueError(f"mesh size h = {h!r} would give about {n_est:.1e} triangles; accepted: at most 2e7")
    return _mesh_cached(shape, h, boxes)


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
