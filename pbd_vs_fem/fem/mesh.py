"""Body-fitted triangular meshes of the case shapes.

`mesh_shape` meshes a shape at a target size h with the finite sides of
the given boxes (leader regions) embedded as mesh lines where they cut it
(`fem.pslg`), by one of the `fem.meshers` (default "triangle": points
placed by `fem.placement`, Triangle's constrained Delaunay triangulation;
Triangle's quality refinement, smoothed, where that is worse; or gmsh).
So every element lies wholly inside or wholly outside each box and a
box's DOF set is exactly its region. Measured (benchmarks/bench_fem.py):
the placed meshes of the catalogue's dog-bones reach 44.9 degrees where
the refinement has 34.0 and gmsh 38.6-41.2; on all 24 distinct meshes of
the catalogue the default mesher's smallest angle, 1 % quantile of the
smallest angles and worst radius ratio are each at least gmsh's.
Meshes are first order: P2 elements are built on them by scikit-fem.

Region tags: ``mesh.subdomains[name]`` are the elements inside box `name`,
``mesh.boundaries[name]`` the boundary facets inside it, and
``mesh.boundaries["boundary"]`` every boundary facet.

Meshes are memoised in the process and cached on disk (`fem.mesh_cache`:
keyed by all they depend on, checked when read back).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import skfem

from ..geometry import Box
from . import mesh_cache
from .meshers import MESHERS, triangulate
from .pslg import cut_lines

#: Environment variable choosing the mesher when none is given (default "triangle").
MESHER_ENV = "PBD_VS_FEM_MESHER"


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


def _build(shape, h: float, boxes: tuple[tuple[str, Box], ...], mesher: str) -> ShapeMesh:
    """The mesh: read from the disk cache where a checked one is there, else made and stored."""
    regions = dict(boxes)
    d = mesh_cache.cache_dir()
    key = mesh_cache.cache_key(shape, h, boxes, mesher)
    path = mesh_cache.cache_path(d, key) if d is not None else None
    if path is not None:
        hit = mesh_cache.load(path, key, shape, regions)
        if hit is not None:
            return ShapeMesh(_tagged_mesh(hit.p, hit.t, regions, hit.facets), h, hit.deviation, hit.min_angle,
                             hit.method)
    sm = _made(shape, h, boxes, mesher)
    if path is not None:
        mesh_cache.store(path, key, sm.mesh, regions, sm.deviation, sm.min_angle, sm.method)
    return sm


def _made(shape, h: float, boxes: tuple[tuple[str, Box], ...], mesher: str) -> ShapeMesh:
    """Mesh the shape: triangulate, orient, renumber, tag, measure."""
    info: dict = {}
    p, t = triangulate(shape, cut_lines([b for _, b in boxes], shape.bounds), h, mesher, info)
    if mesher == "gmsh":  # Triangle's triangles are counter-clockwise already
        t = _oriented(p, t)
    p, t = _bandwidth_order(p, t, h)
    p, t = np.ascontiguousarray(p.T), np.ascontiguousarray(t.T.astype(np.int32))
    mesh = _tagged_mesh(p, t, dict(boxes))
    return ShapeMesh(mesh=mesh, h=h, deviation=_deviation(shape, mesh), min_angle=min_angle(p, t),
                     method=info["method"])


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
