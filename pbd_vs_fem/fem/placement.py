"""Point placement for the default mesher: an equilateral lattice with
explicit boundary rows, smoothed near the boundary, triangulated by Triangle.

`placed_triangles(shape, V, S, h)` meshes the planar straight-line graph
(V, S) of `fem.pslg.shape_pslg` (vertices on the boundary, on its arcs and
on the embedded box sides; segments between them):

1. points: the PSLG's vertices (kept where they are); one point on the
   bisector of each corner narrower than 150 degrees between PSLG segments;
   one point at the apex of the equilateral triangle on each segment, on
   each side inside the shape (the boundary row; apexes nearer than `THIN` h
   merged in pairs); an equilateral lattice aligned with the longest
   straight piece of the boundary (a lattice row through it, the lattice's
   spacing that piece's division), its points farther than `GAP` h from
   the PSLG and `THIN` h from the apexes;
2. the band: the points nearer than `BAND` h to the PSLG move, a collar of
   lattice points beyond it holds them; rounds of {each band point but the
   corners' to the area-weighted mean of its triangles' circumcentres
   (optimal Delaunay triangulation, ODT); constrained Delaunay of the band
   and collar (Triangle ``p``: no point added)}, then rounds of a local
   search moving each band point to where the smallest angle of its
   triangles is largest (`fem.star_search`, one point at a time; compiled
   by numba where installed, `fem.fast.star_search`), each followed by the
   constrained Delaunay triangulation again (it maximises the smallest
   angle over all triangulations of the points, so no round loses angle),
   then rounds of the same search for the largest smallest radius ratio
   2 r_in / R_circ of its triangles, no star's smallest angle falling
   (`smooth`, which the fallback's quality pass over Triangle's
   refinement, `fem.meshers._quality_pass`, uses as well);
3. the whole: Triangle ``p`` on every point, the segments constrained.

The interior lattice is not touched: its triangles are equilateral. The
PSLG's vertices are vertices of the result and its segments are edges of it
(Triangle ``p`` adds no point), so arcs keep their vertices on the arcs and
the box sides stay mesh lines.
"""

from __future__ import annotations

import math

import numpy as np
import triangle
from scipy.spatial import cKDTree

from . import fast, star_search

#: Lattice points nearer than GAP h to the PSLG are dropped (the boundary
#: row, at about 0.87 h, takes their place).
GAP = 1.3
#: Apex and lattice points nearer than THIN h to an apex are dropped.
THIN = 0.65
#: The lattice follows the longest straight run of boundary segments at
#: least MIN_SPACING h long (measured: 0.97-1.0 h on the catalogue's placed
#: meshes; the cell unions' staircases have runs of 0.3-0.6 h).
MIN_SPACING = 0.75
#: Sectors between PSLG segments narrower than this (radians; 150 degrees)
#: get a point on their bisector, CORNER_R times the mean length of the
#: two segments from the vertex; apexes nearer than CORNER_THIN h to it go.
#: (Measured on the catalogue: 0.85 and 0.6 lift tensile_oblique_fracture
#: from 39.0 to 44.8 degrees, 1.0 and 0.65 leave the corner's ear.)
CORNER = 5 * math.pi / 6
CORNER_R = 0.85
CORNER_THIN = 0.6
#: The max-min search's quality per round (cycled): 0 the smallest angle,
#: 1 the radius ratio, 2 the smaller of the two normalised. The radius
#: ratio first raised 2r/R on the dog-bone to 0.87 but lowered the smallest
#: angle elsewhere (tensile_oblique_fracture 38.5-39.0): the angle it is.
QUALITY = (0,)
#: Points nearer than BAND h to the PSLG are smoothed; COLLAR h more of
#: lattice holds them in the band's triangulation.
BAND = 4.0
COLLAR = 2.5
#: Rounds of ODT + constrained Delaunay, then of max-min-angle search + constrained Delaunay.
ODT_ROUNDS = 4
SEARCH_ROUNDS = 4
#: The search leaves a point alone whose triangles' quality is at least GOOD
#: (mode 0: sine of the smallest angle over sin 60, 0.94: 54.5 degrees; 2.0
#: searches every point). Measured: the catalogue's and the 1e6 dog-bone's
#: smallest angles unchanged, 1 % quantiles within 0.2 degree, 0.27 s less at 1e6.
GOOD = 0.94
#: Rounds of the radius-ratio search (each point to where its triangles'
#: smallest 2 r_in / R_circ is largest, their smallest angle kept), after
#: the max-min rounds; a star with ratio at least GOOD_RATIO is left alone.
#: Measured: one round lifts the worst 2r/R of the catalogue's placed
#: rectangles from 0.843 to 0.862-0.864 (gmsh 0.848-0.853) and of the 1e6
#: dog-bone from 0.835 to 0.855, smallest angles and 1 % quantiles not
#: lower; the second adds up to 0.0013; about 0.04 s a round at 1e6.
RATIO_ROUNDS = 2
GOOD_RATIO = 0.9
#: The ratio search keeps a star's smallest angle at least the smaller of
#: its own and this (a sine over sin 60 degrees; 1: its own, so no star's
#: smallest angle falls).
RATIO_FLOOR = 1.0
#: Sweeps over the band per search round; pattern-search steps per point.
SWEEPS = 2
STEPS = 6
#: Part of the mesh cache key: every parameter the placed meshes depend on.
ALGORITHM = ("lattice-odt-maxmin-ratio", 4, GAP, THIN, MIN_SPACING, CORNER, CORNER_R, CORNER_THIN, QUALITY, BAND, COLLAR, ODT_ROUNDS,
             SEARCH_ROUNDS, SWEEPS, STEPS, GOOD, RATIO_ROUNDS, GOOD_RATIO, RATIO_FLOOR)


def _triangulate(p: np.ndarray, S: np.ndarray) -> np.ndarray:
    out = triangle.triangulate({"vertices": p, "segments": S}, "pQ") if len(S) else \
        triangle.triangulate({"vertices": p}, "Q")
    if len(out["vertices"]) != len(p):
        raise ValueError("constrained Delaunay added points (crossing segments?)")
    return np.asarray(out["triangles"], dtype=np.int64)


def _segment_samples(V, S, k=8):
    A, B = V[S[:, 0]], V[S[:, 1]]
    f = np.arange(1, k) / k
    return np.concatenate([V] + [A + ff * (B - A) for ff in f])


def _aligned_frame(V, S, nb, h):
    """Origin, unit direction and spacing of the longest run of equal,
    collinear, consecutive boundary segments of at least `MIN_SPACING` h
    (a staircase's short steps would make the lattice too fine); with none,
    the x axis through the lowest-left vertex at spacing h."""
    A, B = V[S[:nb, 0]], V[S[:nb, 1]]
    d = B - A
    L = np.hypot(d[:, 0], d[:, 1])
    u = d / L[:, None]
    same = np.ones(nb, bool)
    same[1:] = (np.abs(L[1:] - L[:-1]) <= 1e-9 * L.max()) & (np.abs(u[1:] - u[:-1]).max(axis=1) <= 1e-9) & \
        (np.abs(A[1:] - B[:-1]).max(axis=1) <= 1e-9 * L.max())
    same[0] = False
    run_id = np.cumsum(~same)
    total = np.bincount(run_id, np.where(L >= MIN_SPACING * h, L, 0.0))
    best = int(np.argmax(total))
    if total[best] == 0:
        return V[np.lexsort((V[:, 0], V[:, 1]))[0]], np.array([1.0, 0.0]), float(h)
    first = int(np.flatnonzero(run_id == best)[0])
    return A[first], u[first], float(L[first])


def _merge_close(x, r, rounds=6):
    """Points x (n, 2) with every pair nearer than r merged: a pair whose two
    points are in no other close pair becomes its midpoint (two boundary
    rows meeting at a corner give one point on the bisector), the later
    point of any other close pair is dropped."""
    x = x.copy()
    keep = np.ones(len(x), bool)
    for _ in range(rounds):
        live = np.flatnonzero(keep)
        if len(live) < 2:
            break
        pairs = cKDTree(x[live]).query_pairs(r, output_type="ndarray")
        if not len(pairs):
            break
        pairs = live[pairs]
        count = np.bincount(pairs.ravel(), minlength=len(x))
        single = (count[pairs[:, 0]] == 1) & (count[pairs[:, 1]] == 1)
        i, j = pairs[single, 0], pairs[single, 1]
        x[i] = 0.5 * (x[i] + x[j])
        keep[j] = False
        keep[np.unique(pairs[~single, 1])] = False
    return x[keep]


def _corner_points(shape, V, S, widest=CORNER):
    """One point on the bisector of every sector narrower than `widest`
    (radians) between consecutive PSLG segments at a vertex, inside the
    shape, at the mean length of the two segments from the vertex: the
    sector's two triangles then have the vertex's half-angle and two equal
    angles (45, 67.5, 67.5 at a right-angled corner) instead of one ear
    triangle of the corner and its two neighbours."""
    a = np.concatenate([S[:, 0], S[:, 1]])
    b = np.concatenate([S[:, 1], S[:, 0]])
    d = V[b] - V[a]
    ang = np.arctan2(d[:, 1], d[:, 0])
    length = np.hypot(d[:, 0], d[:, 1])
    order = np.lexsort((ang, a))
    a, ang, length = a[order], ang[order], length[order]
    start = np.flatnonzero(np.r_[True, a[1:] != a[:-1]])
    count = np.diff(np.r_[start, len(a)])
    # the next segment counter-clockwise around the same vertex (cyclic)
    nxt = np.arange(len(a)) + 1
    last = start + count - 1
    nxt[last] = start
    sector = (ang[nxt] - ang) % (2 * np.pi)
    sector[count[np.repeat(np.arange(len(start)), count)] == 1] = 2 * np.pi
    pick = np.flatnonzero((sector < widest) & (sector > 1e-9))
    if not len(pick):
        return np.zeros((0, 2))
    bis = ang[pick] + 0.5 * sector[pick]
    r = CORNER_R * 0.5 * (length[pick] + length[nxt[pick]])
    pts = V[a[pick]] + r[:, None] * np.column_stack([np.cos(bis), np.sin(bis)])
    probe = V[a[pick]] + 1e-3 * r[:, None] * np.column_stack([np.cos(bis), np.sin(bis)])
    return pts[shape.contains(probe, tol=0.0) & shape.contains(pts, tol=0.0)]


def placed_points(shape, V, S, nb, h):
    """The points of step 1 and, per point, its distance to the PSLG (0 for its vertices)."""
    A, B = V[S[:, 0]], V[S[:, 1]]
    mid, d = 0.5 * (A + B), B - A
    nrm = np.column_stack([-d[:, 1], d[:, 0]]) * (math.sqrt(3) / 2)
    apex = np.concatenate([mid + nrm, mid - nrm])
    apex = apex[shape.contains(apex, tol=0.0)]
    tree = cKDTree(_segment_samples(V, S))
    apex = _merge_close(apex, THIN * h)
    apex = apex[tree.query(apex)[0] > 0.6 * h]
    corner = _corner_points(shape, V, S)
    n_corner = 0
    if len(corner):
        # a corner's point replaces the apexes near it
        corner = _merge_close(corner, THIN * h)
        if len(apex):
            apex = apex[cKDTree(corner).query(apex)[0] > CORNER_THIN * h]
        apex = np.concatenate([corner, apex])
        n_corner = len(corner)
    o, u, hs = _aligned_frame(V, S, nb, h)
    w = np.array([-u[1], u[0]])
    s = hs * math.sqrt(3) / 2
    x0, y0, x1, y1 = shape.bounds
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) - o
    cu, cw = corners @ u, corners @ w
    i0, i1 = int(math.floor(cu.min() / hs)) - 1, int(math.ceil(cu.max() / hs)) + 1
    j0, j1 = int(math.floor(cw.min() / s)) - 1, int(math.ceil(cw.max() / s)) + 1
    # distance of every lattice point to the PSLG, up to (BAND + COLLAR + 1) h
    frame = np.array([o[0], o[1], u[0], u[1], w[0], w[1], hs, s])
    dl = lattice_distance(frame, i0, j0, i1 - i0 + 1, j1 - j0 + 1, A, B, (BAND + COLLAR + 1) * h)
    # inside the boundary's polygon (arcs as chords: the points between a
    # chord and its arc are nearer to the PSLG than GAP h anyway)
    inside = inside_rows(frame, i0, j0, i1 - i0 + 1, j1 - j0 + 1, A[:nb], B[:nb])
    J, I = np.nonzero(inside & (dl > GAP * h))
    dl = dl[J, I]
    J += j0
    I += i0
    uu = (I + 0.5 * (J % 2)) * hs
    ww = J * s
    L = o + uu[:, None] * u + ww[:, None] * w
    if len(apex):
        near = np.flatnonzero(dl < GAP * h + 2 * THIN * h + h)
        da = cKDTree(apex).query(L[near], distance_upper_bound=THIN * h)[0]
        keep = np.ones(len(L), bool)
        keep[near[da <= THIN * h]] = False
        L, dl = L[keep], dl[keep]
    P = np.concatenate([V, apex, L])
    dist = np.concatenate([np.zeros(len(V)), tree.query(apex)[0] if len(apex) else np.zeros(0), dl])
    return P, dist, n_corner


# ---------------------------------------------------------------- lattice and mesh operations (numpy)

def _lattice_point(frame, I, J):
    ox, oy, ux, uy, wx, wy, hs, s = frame
    pu = (I + 0.5 * (J % 2)) * hs
    pw = J * s
    return ox + pu * ux + pw * wx, oy + pu * uy + pw * wy


def lattice_distance(frame, i0, j0, ni, nj, A, B, R):
    """(nj, ni) distances of the lattice points (i0 + i, j0 + j) to the
    segments A-B (K, 2), where below R (inf elsewhere): each segment visits
    the lattice points of its bounding box grown by R."""
    ox, oy, ux, uy, wx, wy, hs, s = frame
    au, aw = (A[:, 0] - ox) * ux + (A[:, 1] - oy) * uy, (A[:, 0] - ox) * wx + (A[:, 1] - oy) * wy
    bu, bw = (B[:, 0] - ox) * ux + (B[:, 1] - oy) * uy, (B[:, 0] - ox) * wx + (B[:, 1] - oy) * wy
    jlo = np.maximum(np.floor((np.minimum(aw, bw) - R) / s).astype(np.int64) - j0, 0)
    jhi = np.minimum(np.ceil((np.maximum(aw, bw) + R) / s).astype(np.int64) - j0, nj - 1)
    ilo = np.maximum(np.floor((np.minimum(au, bu) - R) / hs).astype(np.int64) - 1 - i0, 0)
    ihi = np.minimum(np.ceil((np.maximum(au, bu) + R) / hs).astype(np.int64) + 1 - i0, ni - 1)
    nI, nJ = np.maximum(ihi - ilo + 1, 0), np.maximum(jhi - jlo + 1, 0)
    count = nI * nJ
    seg = np.repeat(np.arange(len(A)), count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    j = jlo[seg] + local // nI[seg]
    i = ilo[seg] + local % nI[seg]
    px, py = _lattice_point(frame, i + i0, j + j0)
    ax, ay = A[seg, 0], A[seg, 1]
    ex, ey = B[seg, 0] - ax, B[seg, 1] - ay
    f = np.clip(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
    r = np.hypot(px - ax - f * ex, py - ay - f * ey)
    near = r < R
    d = np.full(nj * ni, np.inf)
    np.minimum.at(d, (j * ni + i)[near], r[near])
    return d.reshape(nj, ni)


def inside_rows(frame, i0, j0, ni, nj, A, B):
    """(nj, ni) mask of the lattice points (i0 + i, j0 + j) inside the
    closed polygon of the segments A-B (even-odd rule along each lattice
    row: the row's crossings with the segments, sorted, pair up)."""
    ox, oy, ux, uy, wx, wy, hs, s = frame
    au, aw = (A[:, 0] - ox) * ux + (A[:, 1] - oy) * uy, (A[:, 0] - ox) * wx + (A[:, 1] - oy) * wy
    bu, bw = (B[:, 0] - ox) * ux + (B[:, 1] - oy) * uy, (B[:, 0] - ox) * wx + (B[:, 1] - oy) * wy
    lo = np.floor(np.minimum(aw, bw) / s).astype(np.int64)
    hi = np.ceil(np.maximum(aw, bw) / s).astype(np.int64)
    count = hi - lo + 1
    seg = np.repeat(np.arange(len(A)), count)
    row = lo[seg] + np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    wr = row * s
    cross = (aw[seg] > wr) != (bw[seg] > wr)  # the half-open rule: a vertex on a row counts once
    seg, row, wr = seg[cross], row[cross], wr[cross]
    keep = (row >= j0) & (row < j0 + nj)
    seg, row, wr = seg[keep], row[keep], wr[keep]
    u = au[seg] + (wr - aw[seg]) * (bu[seg] - au[seg]) / (bw[seg] - aw[seg])
    order = np.lexsort((u, row))
    row, u = row[order], u[order]
    # consecutive crossings of a row bound the inside: (0, 1), (2, 3), ...
    start = np.flatnonzero(np.r_[True, row[1:] != row[:-1]])
    rank = np.arange(len(row)) - np.repeat(start, np.diff(np.r_[start, len(row)]))
    first = np.flatnonzero(rank % 2 == 0)
    first = first[first + 1 < len(row)]
    first = first[row[first + 1] == row[first]]
    r, c0, c1 = row[first], u[first], u[first + 1]
    shift = 0.5 * (r % 2)
    ilo = np.maximum(np.ceil(c0 / hs - shift).astype(np.int64) - i0, 0)
    ihi = np.minimum(np.floor(c1 / hs - shift).astype(np.int64) - i0, ni - 1)
    n = np.maximum(ihi - ilo + 1, 0)
    k = np.repeat(np.arange(len(n)), n)
    i = ilo[k] + np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    inside = np.zeros((nj, ni), bool)
    inside[r[k] - j0, i] = True
    return inside


def odt(p, t, free):
    """One Jacobi ODT move of the free points: each to the area-weighted
    mean of its triangles' circumcentres."""
    x = p[t]
    ax, ay, bx, by, cx, cy = x[:, 0, 0], x[:, 0, 1], x[:, 1, 0], x[:, 1, 1], x[:, 2, 0], x[:, 2, 1]
    d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    ok = d != 0
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
        uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    w = np.where(ok, 0.25 * np.abs(d), 0.0)
    ux, uy = np.where(ok, ux, 0.0), np.where(ok, uy, 0.0)
    idx, w3 = t.ravel(), np.repeat(w, 3)
    W = np.bincount(idx, w3, len(p))
    q = p.copy()
    move = free & (W > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        q[move, 0] = (np.bincount(idx, w3 * np.repeat(ux, 3), len(p)) / W)[move]
        q[move, 1] = (np.bincount(idx, w3 * np.repeat(uy, 3), len(p)) / W)[move]
    return q


def _cross_and_sides(p, t):
    """Each triangle's doubled signed area and squared side lengths (p (N, 2), t (M, 3))."""
    x = p[t]
    ux, uy = x[:, 1, 0] - x[:, 0, 0], x[:, 1, 1] - x[:, 0, 1]
    vx, vy = x[:, 2, 0] - x[:, 0, 0], x[:, 2, 1] - x[:, 0, 1]
    cr = ux * vy - uy * vx
    la = (x[:, 2, 0] - x[:, 1, 0]) ** 2 + (x[:, 2, 1] - x[:, 1, 1]) ** 2
    return cr, la, vx * vx + vy * vy, ux * ux + uy * uy


def _sines(cr, la, lb, lc):
    # the smallest angle's sine: |cross| over the product of its two longest sides
    return cr / np.sqrt(np.maximum(np.maximum(la * lb, lb * lc), la * lc))


def worst(p, t):
    """The smallest of the triangles' smallest-angle sines, of their radius
    ratios 2 r_in / R_circ and of their doubled signed areas (p (N, 2), t (M, 3))."""
    cr, la, lb, lc = _cross_and_sides(p, t)
    sine = np.abs(_sines(cr, la, lb, lc))
    la, lb, lc = np.sqrt(la), np.sqrt(lb), np.sqrt(lc)
    ratio = 4 * cr * cr / ((la + lb + lc) * la * lb * lc)
    return float(sine.min()), float(ratio.min()), float(cr.min())


# ---------------------------------------------------------------- the mesher

def smallest_sines(p, t):
    """Each triangle's smallest-angle sine, signed by its orientation."""
    return _sines(*_cross_and_sides(p, t))


def _searches():
    """The star searches: compiled (`fem.fast.star_search`) where numba is
    installed, else their plain twin (`fem.star_search`), the same code.
    Measured on a cold astm_square mesh (benchmarks/bench_fem.py --twins,
    load 8): 1.7 s compiled against 9.8 s plain, the same mesh."""
    found = fast.compiled()
    k = star_search if found is None else found.star_search
    return k._maxmin_sweeps, k._ratio_sweeps


def smooth(q, t, S, free, free_odt=None, odt_rounds=ODT_ROUNDS, search_rounds=SEARCH_ROUNDS,
           ratio_rounds=RATIO_ROUNDS, amax=math.inf):
    """The points q (N, 2) of the constrained Delaunay triangulation t of
    (q, S), their `free` ones moved: `odt_rounds` rounds of {ODT of the
    `free_odt` points (default `free`); constrained Delaunay}, then
    `search_rounds` rounds of {the max-min-angle search; constrained
    Delaunay}, then `ratio_rounds` rounds of {the radius-ratio search (no
    star's smallest angle falls); constrained Delaunay}. With a finite
    `amax` no triangle's doubled area exceeds it (t's do not): the searches
    refuse such moves, an ODT round takes back the moves of the points of
    a triangle that grows past it (three tries), and a round whose
    triangulation still has one is dropped with the rounds after it.
    Returns the moved points and their triangles (the constrained Delaunay
    triangulation: no point added, every segment an edge)."""
    _maxmin_sweeps, _ratio_sweeps = _searches()
    if free_odt is None:
        free_odt = free
    capped = math.isfinite(amax)
    if capped:  # the triangles given are within it
        amax = max(amax, float(_cross_and_sides(q, t)[0].max()))

    def over(x, u):
        return _cross_and_sides(x, u)[0] > amax

    for _round in range(odt_rounds):
        q1 = odt(q, t, free_odt)
        t1 = _triangulate(q1, S)
        for _ in range(3 if capped else 0):
            big = over(q1, t1)
            if not big.any():
                break
            back = np.zeros(len(q), bool)
            back[t1[big].ravel()] = True
            back &= free_odt
            q1[back] = q[back]
            t1 = _triangulate(q1, S)
        if capped and over(q1, t1).any():
            break
        q, t = q1, t1
    rounds = [lambda x, u, r=r: _maxmin_sweeps(x, u, free, SWEEPS, STEPS, QUALITY[r % len(QUALITY)], GOOD, amax)
              for r in range(search_rounds)]
    rounds += [lambda x, u: _ratio_sweeps(x, u, free, SWEEPS, STEPS, RATIO_FLOOR, GOOD_RATIO, amax)
               for _ in range(ratio_rounds)]
    for move in rounds:
        q1 = move(q, t)
        t1 = _triangulate(q1, S)
        if capped and over(q1, t1).any():
            break
        q, t = q1, t1
    return q, t


def placed_triangles(shape, V, S, nb, h):
    """Vertices (N, 2) and counter-clockwise triangles (M, 3) of the PSLG (V, S)."""
    P, dist, n_corner = placed_points(shape, V, S, nb, h)
    nv = len(V)
    band = np.flatnonzero((dist < (BAND + COLLAR) * h))
    band = band[band >= nv]
    sub = np.concatenate([np.arange(nv), band])
    q = P[sub]
    free = np.zeros(len(sub), bool)
    free[nv:] = dist[band] < BAND * h
    # the corners' points stay where they are for the ODT moves (which would
    # pull them off the bisectors), and move in the max-min search
    free_odt = free.copy()
    free_odt[nv:nv + n_corner] = False
    q, _ = smooth(q, _triangulate(q, S), S, free, free_odt)
    P = P.copy()
    P[sub] = q
    return P, _triangulate(P, S)
