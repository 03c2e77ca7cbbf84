"""What limits Triangle's minimum angle on the catalogue's meshes (issue 13).

A study, not part of the mesher. For every distinct mesh of the catalogue
(shape, leader regions, h) it prints:

1. the PSLG `fem.pslg.shape_pslg` hands Triangle: its smallest input angle,
   its shortest segment (in units of h) and the smallest distance from a
   vertex to a segment it does not end (the features that can stall
   Delaunay refinement);
2. whether Triangle's quality refinement finishes within `--timeout` s at
   minimum angles 35 and 36, with the region box sides, without them, and
   without the area bound (a stall without boxes or area bound is not an
   artefact of the embedded box sides);
3. Triangle's mesh (fem.mesh's settings) beside gmsh's: minimum angle, where
   the worst triangle lies (touching the boundary or inside), the share of
   triangles below 36 and 40 degrees and the share of interior vertices of
   valence 6 (5 and 7 beside it);
4. a point-placement prototype: the PSLG's vertices, one point at the apex of
   the equilateral triangle on each segment (inside the shape), an
   equilateral lattice of side h further than 1.5 h from the PSLG, then
   `--rounds` rounds of {each interior vertex to the area-weighted mean of
   its triangles' circumcentres (ODT); constrained Delaunay of the same
   points (Triangle `p`, no `q`)}, the best round kept; its minimum angle,
   1st percentile and worst triangles' places, and a Triangle `pq34`
   clean-up pass over it (minimum angle 34 and 36 tried);
5. the point placement the default mesher uses (`fem.placement`: corner
   points on the bisectors, boundary rows, an aligned lattice, smoothing in
   a band near the boundary only), forced on every distinct mesh of the
   catalogue (the boxes as written and as compare_case clamps them, on the
   shape and on the union of lattice cells) whether or not `fem.mesh`
   keeps it: its quality, the worst triangles' places, and the method the
   default mesher takes;
6. the fallback's quality pass (`fem.meshers._quality_pass`: Triangle's
   refinement, then rounds of ODT, max-min-angle search and radius-ratio
   search over every vertex on no subsegment) on every distinct mesh the
   placement is refused on, for several (ODT, max-min, ratio) round counts
   beside gmsh's mesh: min angle / 1 % / worst 2r/R, and on how many of
   them all three are at least gmsh's (`--rounds-grid`).

Run: python benchmarks/mesh_quality_study.py [--timeout 4] [--rounds 8] [--astm-dofs 1e5,1e6] [--sections 1,2,3,4,5,6]
     [--rounds-grid "3,6,1 4,4,2 4,8,0 2,6,1 8,8,0"]
"""
from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import time
from collections import defaultdict

import numpy as np


def smallest_angles(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Each triangle's smallest angle (degrees); p (N, 2), t (M, 3)."""
    x = p[t]
    L = np.stack([np.linalg.norm(x[:, (k + 1) % 3] - x[:, (k + 2) % 3], axis=1) for k in range(3)], 1)
    a = np.sort(L, 1)
    return np.degrees(np.arccos(np.clip((a[:, 1] ** 2 + a[:, 2] ** 2 - a[:, 0] ** 2) / (2 * a[:, 1] * a[:, 2]), -1, 1)))


def distinct_meshes(kinds=("box",)):
    """(label, shape, boxes, h) of every distinct mesh of the catalogue.

    kinds: "box" the cases' leader boxes as written (`fem` on a case);
    "compare" the meshes `compare_case` builds: the boxes clamped on the
    outermost leader sites (`continuum.CLAMP`) on the shape, and on the union
    of lattice cells (the continuum limit's domain)."""
    from pbd_vs_fem import catalogue as C

    seen = {}

    def add(label, shape, boxes, h):
        key = (repr(shape), tuple((n, repr(b)) for n, b in boxes), h)
        seen.setdefault(key, (label, shape, boxes, h))

    for name in C.CASES:
        c = C.get_case(name)
        if "box" in kinds:
            add(name, c.shape, tuple((r.name, r.region) for r in c.leaders), c.fem.h)
        if "compare" in kinds:
            from pbd_vs_fem.comparisons.measures import engines
            from pbd_vs_fem.comparisons.measures.continuum import CLAMP
            from pbd_vs_fem.comparisons.measures.continuum import cells_domain, clamp_case

            model = engines.pbd().build_model(c)
            fc = clamp_case(model, CLAMP)
            boxes = tuple((r.name, r.region) for r in fc.leaders)
            add(f"{name} (clamped)", fc.shape, boxes, c.fem.h)
            add(f"{name} (cells)", cells_domain(model), boxes, c.fem.h)
    yield from seen.values()


def pslg(shape, boxes, h):
    from pbd_vs_fem.fem import mesh as M
    from pbd_vs_fem.fem import meshers as MS
    from pbd_vs_fem.fem import pslg as PS

    lines = PS.cut_lines([b for _, b in boxes], shape.bounds) if boxes else []
    return PS.shape_pslg(shape, lines, h)


def pslg_report(name, shape, boxes, h) -> None:
    V, S, nb = pslg(shape, boxes, h)
    L = np.hypot(*(V[S[:, 0]] - V[S[:, 1]]).T)
    inc = defaultdict(list)
    for a, b in S:
        inc[a].append(b)
        inc[b].append(a)
    smallest = 360.0
    for v, nbrs in inc.items():
        d = V[nbrs] - V[v]
        th = np.sort(np.arctan2(d[:, 1], d[:, 0]))
        gaps = np.diff(np.concatenate([th, [th[0] + 2 * np.pi]]))
        g = gaps[gaps < np.pi - 1e-9]
        if len(g):
            smallest = min(smallest, float(np.degrees(g.min())))
    A, B = V[S[:, 0]], V[S[:, 1]]
    d = B - A
    clear = np.inf
    for v in range(len(V)):  # a few hundred vertices: a study, not a hot path
        f = np.clip(((V[v] - A) * d).sum(1) / (d * d).sum(1), 0, 1)
        dist = np.hypot(*(V[v] - A - f[:, None] * d).T)
        clear = min(clear, dist[(S[:, 0] != v) & (S[:, 1] != v)].min())
    print(f"  {name:26s} h {h:<4g} {len(V):4d} vertices {len(S):4d} segments; smallest input angle {smallest:5.1f}; "
          f"shortest segment {L.min() / h:.3f} h; vertex-segment clearance {clear / h:.3f} h", flush=True)


def _triangle_run(args):
    import triangle

    from pbd_vs_fem.fem import mesh as M
    from pbd_vs_fem.fem import meshers as MS
    from pbd_vs_fem.fem import pslg as PS

    shape, boxes, h, q, with_area = args
    V, S, _ = pslg(shape, boxes, h)
    area = MS.AREA_FACTOR * math.sqrt(3.0) / 4.0 * h * h
    opts = f"pq{q:g}" + (f"a{area:.17g}" if with_area else "") + "Q"
    t0 = time.perf_counter()
    out = triangle.triangulate({"vertices": V, "segments": S}, opts)
    s = smallest_angles(np.asarray(out["vertices"]), np.asarray(out["triangles"]))
    return f"{s.min():5.2f} in {time.perf_counter() - t0:.2f} s"


def with_timeout(fn, args, timeout):
    pool = mp.Pool(1)
    try:
        return pool.apply_async(fn, (args,)).get(timeout=timeout)
    except mp.TimeoutError:
        return f"no end in {timeout:g} s"
    finally:
        pool.terminate()


def stall_report(name, shape, boxes, h, timeout) -> None:
    cells = []
    for q in (35, 36):
        for label, b, area in (("boxes+area", boxes, True), ("no boxes", (), True), ("no area", boxes, False)):
            cells.append(f"q{q} {label}: {with_timeout(_triangle_run, (shape, b, h, q, area), timeout)}")
    print(f"  {name:26s} " + "; ".join(cells), flush=True)


def topology_report(name, shape, boxes, h, meshers) -> None:
    from pbd_vs_fem.fem import mesh as M
    from pbd_vs_fem.fem import meshers as MS
    from pbd_vs_fem.fem import pslg as PS

    for mesher in meshers:
        M._mesh_cached.cache_clear()
        m = M._build(shape, h, boxes, mesher).mesh
        p, t = m.p.T, m.t.T
        s = smallest_angles(p, t)
        bv = np.zeros(len(p), bool)
        bv[m.boundary_nodes()] = True
        bt = bv[t].any(1)
        val = np.bincount(t.ravel(), minlength=len(p))[~bv]
        print(f"  {name:26s} {mesher:8s} {len(t):5d} triangles, min {s.min():5.2f} (touching the boundary "
              f"{s[bt].min():5.2f}, inside {s[~bt].min():5.2f}); below 36: {100 * (s < 36).mean():4.1f} %, "
              f"below 40: {100 * (s < 40).mean():4.1f} %; interior valence 6 / 5 / 7: {100 * (val == 6).mean():.0f} / "
              f"{100 * (val == 5).mean():.0f} / {100 * (val == 7).mean():.0f} %", flush=True)


def odt_cdt(p, segs, fixed, rounds):
    """`rounds` rounds of ODT moves of the free vertices and constrained
    Delaunay of the same points; the round with the largest minimum angle."""
    import triangle

    out = triangle.triangulate({"vertices": p, "segments": segs}, "pQ")
    p, t = np.asarray(out["vertices"]), np.asarray(out["triangles"])
    best = None
    free = ~fixed
    for r in range(rounds + 1):
        m = smallest_angles(p, t).min()
        if best is None or m > best[0]:
            best = (m, p, t, r)
        if r == rounds:
            break
        x = p[t]
        ax, ay, bx, by, cx, cy = x[:, 0, 0], x[:, 0, 1], x[:, 1, 0], x[:, 1, 1], x[:, 2, 0], x[:, 2, 1]
        A = 0.5 * np.abs((bx - ax) * (cy - ay) - (cx - ax) * (by - ay))
        d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
        a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
        ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
        uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
        w, idx = np.repeat(A, 3), t.ravel()
        W = np.bincount(idx, w, len(p))
        q = p.copy()
        q[free, 0] = (np.bincount(idx, w * np.repeat(ux, 3), len(p)) / W)[free]
        q[free, 1] = (np.bincount(idx, w * np.repeat(uy, 3), len(p)) / W)[free]
        out = triangle.triangulate({"vertices": q, "segments": segs}, "pQ")
        p, t = np.asarray(out["vertices"]), np.asarray(out["triangles"])
    return best


def placed_points(shape, boxes, h, gap=1.5, thin=0.75):
    from scipy.spatial import cKDTree

    V, S, _ = pslg(shape, boxes, h)
    A, B = V[S[:, 0]], V[S[:, 1]]
    mid, d = 0.5 * (A + B), B - A
    nrm = np.column_stack([-d[:, 1], d[:, 0]]) * (math.sqrt(3) / 2)
    apex = np.concatenate([mid + nrm, mid - nrm])
    apex = apex[shape.contains(apex, tol=0.0)]
    f = np.linspace(0, 1, 9)[1:-1]
    tree = cKDTree(np.concatenate([V] + [A + ff * d for ff in f]))
    apex = apex[tree.query(apex)[0] > 0.6 * h]
    keep = np.ones(len(apex), bool)
    pairs = cKDTree(apex).query_pairs(thin * h, output_type="ndarray")
    for _ in range(5):
        both = keep[pairs[:, 0]] & keep[pairs[:, 1]]
        if not both.any():
            break
        keep[np.unique(pairs[both, 1])] = False
    apex = apex[keep]
    x0, y0, x1, y1 = shape.bounds
    dy = h * math.sqrt(3) / 2
    J, I = np.mgrid[0:int((y1 - y0) / dy) + 2, 0:int((x1 - x0) / h) + 2]
    L = np.column_stack([(x0 + (I + 0.5 * (J % 2)) * h).ravel(), (y0 + J * dy).ravel()])
    L = L[shape.contains(L, tol=0.0)]
    L = L[tree.query(L)[0] > gap * h]
    if len(apex):
        L = L[cKDTree(apex).query(L)[0] > thin * h]
    P = np.concatenate([V, apex, L])
    fixed = np.zeros(len(P), bool)
    fixed[: len(V)] = True
    return P, S, fixed


def _cleanup(args):
    import triangle

    p, S, q = args
    out = triangle.triangulate({"vertices": p, "segments": S}, f"pq{q:g}Q")
    s = smallest_angles(np.asarray(out["vertices"]), np.asarray(out["triangles"]))
    return f"{s.min():5.2f} / {np.percentile(s, 1):5.2f} ({len(out['vertices'])} v)"


def prototype_report(name, shape, boxes, h, rounds, timeout, cleanup=True) -> None:
    t0 = time.perf_counter()
    P, S, fixed = placed_points(shape, boxes, h)
    m, p, t, r = odt_cdt(P, S, fixed, rounds)
    dt = time.perf_counter() - t0
    s = smallest_angles(p, t)
    worst = np.argsort(s)[:3]
    places = ", ".join(f"({p[t[k]].mean(0)[0]:.1f}, {p[t[k]].mean(0)[1]:.1f}) {s[k]:.1f}"
                       f"{' on the boundary' if fixed[t[k]].any() else ''}" for k in worst)
    line = (f"  {name:26s} {len(p):7d} v, min {m:5.2f} / 1% {np.percentile(s, 1):5.2f} (best round {r}); "
            f"{dt:.2f} s; worst: {places}")
    if cleanup:
        line += "; + Triangle " + ", ".join(f"q{q}: {with_timeout(_cleanup, (p, S, q), timeout)}" for q in (34, 36))
    print(line, flush=True)


def placement_report(name, shape, boxes, h) -> None:
    from pbd_vs_fem.fem import mesh as M
    from pbd_vs_fem.fem import meshers as MS
    from pbd_vs_fem.fem import pslg as PS
    from pbd_vs_fem.fem import placement as PL

    lines = PS.cut_lines([b for _, b in boxes], shape.bounds) if boxes else []
    V, S, nb = PS.shape_pslg(shape, lines, h)
    t0 = time.perf_counter()
    p, t = PL.placed_triangles(shape, V, S, nb, h)
    dt = time.perf_counter() - t0
    q = M.angle_quality(p.T, t.T)
    s = smallest_angles(p, t)
    worst = np.argsort(s)[:2]
    places = ", ".join(f"({p[t[k]].mean(0)[0]:.1f}, {p[t[k]].mean(0)[1]:.1f}) {s[k]:.1f}"
                       f"{' on the PSLG' if (t[k] < len(V)).all() else ''}" for k in worst)
    info = {}
    M.triangulate(shape, lines, h, "triangle", info)
    kept = info["method"]
    print(f"  {name:40s} {len(p):6d} v {q['min_angle']:5.2f} / {q['angle_p1']:5.2f} / {q['radius_ratio']:.3f} "
          f"in {dt:.2f} s; worst {places}; the default mesher takes: {kept}", flush=True)


def quality_pass_report(grid) -> None:
    """Section 6: the quality pass's round counts on the refused meshes."""
    import triangle

    from pbd_vs_fem.fem import mesh as M
    from pbd_vs_fem.fem import meshers as MS
    from pbd_vs_fem.fem import pslg as PS
    from pbd_vs_fem.fem import placement as PL

    def fmt(q):
        return f"{q['min_angle']:5.2f} / {q['angle_p1']:5.2f} / {q['radius_ratio']:.3f}"

    rows = []
    for name, shape, boxes, h in distinct_meshes(("box", "compare")):
        lines = PS.cut_lines([b for _, b in boxes], shape.bounds) if boxes else []
        V, S, nb = PS.shape_pslg(shape, lines, h)
        try:
            ok = MS._placed_quality_ok(*PL.placed_triangles(shape, V, S, nb, h))
        except Exception:
            ok = False
        if ok:
            continue
        area = MS.AREA_FACTOR * math.sqrt(3.0) / 4.0 * h * h
        markers = (np.arange(len(S)) + 2)[:, None]
        out = triangle.triangulate({"vertices": V, "segments": S, "segment_markers": markers},
                                   f"pq{MS.MIN_ANGLE:g}a{area:.17g}Q")
        p = np.asarray(out["vertices"], float)
        t = np.asarray(out["triangles"], np.int64)
        MS._onto_arcs(shape, V, S[:nb], p, np.asarray(out["vertex_markers"]).ravel(), len(V))
        gp, gt = M.triangulate(shape, lines, h, "gmsh")
        rows.append((name, p, t, np.asarray(out["segments"], np.int64), area, M.angle_quality(gp.T, gt.T)))
    for odt_rounds, search_rounds, ratio_rounds in grid:
        print(f"  rounds (ODT, max-min, ratio) = ({odt_rounds}, {search_rounds}, {ratio_rounds}):")
        n_ok, dt = 0, 0.0
        for name, p, t, seg, area, g in rows:
            free = np.ones(len(p), bool)
            free[seg.ravel()] = False
            t0 = time.perf_counter()
            q, u = PL.smooth(p, t, seg, free, odt_rounds=odt_rounds, search_rounds=search_rounds,
                             ratio_rounds=ratio_rounds, amax=2.0 * area)
            dt += time.perf_counter() - t0
            a = M.angle_quality(q.T, u.T)
            ok = all(a[k] >= g[k] - 1e-9 for k in g)
            n_ok += ok
            print(f"    {name:40s} smoothed {fmt(a)}  {'>=' if ok else '< '} gmsh {fmt(g)}  "
                  f"(refinement {fmt(M.angle_quality(p.T, t.T))})", flush=True)
        print(f"    at least gmsh on all three: {n_ok} of {len(rows)}; {dt:.2f} s in all", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--timeout", type=float, default=4.0)
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--astm-dofs", default="1e5,1e6")
    ap.add_argument("--sections", default="1,2,3,4,5,6")
    ap.add_argument("--rounds-grid", default="3,6,1 4,4,2 4,8,0 2,6,1 8,8,0",
                    help="section 6's (ODT, max-min, ratio) round counts")
    a = ap.parse_args()
    sections = {int(x) for x in a.sections.split(",") if x}
    try:
        import gmsh  # noqa: F401
        meshers = ("triangle", "gmsh")
    except ImportError:
        meshers = ("triangle",)
    meshes = list(distinct_meshes())
    if 1 in sections:
        print("== 1. the PSLG Triangle meshes ==")
        for m in meshes:
            pslg_report(*m)
    if 2 in sections:
        print(f"== 2. Triangle's refinement at q35 / q36 (minimum angle reached, or no end within {a.timeout:g} s) ==")
        for m in meshes:
            stall_report(*m, a.timeout)
    if 3 in sections:
        print("== 3. where the small angles are: Triangle's refinement against gmsh ==")
        for m in meshes:
            topology_report(*m, tuple("triangle-refine" if x == "triangle" else x for x in meshers))
    import sys
    sys.path.insert(0, __file__.rsplit("/", 1)[0])
    from bench_fem import astm, h_for

    s, (gl, gr) = astm()
    if 4 in sections:
        print(f"== 4. point placement (apexes + lattice) with {a.rounds} rounds of ODT + constrained Delaunay ==")
        for m in meshes:
            prototype_report(*m, a.rounds, a.timeout)
        for dofs in [float(x) for x in a.astm_dofs.split(",") if x]:
            prototype_report(f"ASTM I {dofs:.0e} DOFs", s, (("l", gl), ("r", gr)), h_for(int(dofs)), a.rounds,
                             a.timeout, cleanup=dofs <= 2e5)
    if 5 in sections:
        print("== 5. the default mesher's point placement (fem.placement), forced: min angle / 1% / worst 2r/R ==")
        for m in distinct_meshes(("box", "compare")):
            placement_report(*m)
        for dofs in [float(x) for x in a.astm_dofs.split(",") if x]:
            placement_report(f"ASTM I {dofs:.0e} DOFs", s, (("l", gl), ("r", gr)), h_for(int(dofs)))
    if 6 in sections and "gmsh" in meshers:
        print("== 6. the fallback's quality pass over Triangle's refinement, on the meshes the placement is refused on: "
              "min angle / 1% / worst 2r/R ==")
        quality_pass_report([tuple(int(x) for x in g.split(",")) for g in a.rounds_grid.split()])


if __name__ == "__main__":
    main()
