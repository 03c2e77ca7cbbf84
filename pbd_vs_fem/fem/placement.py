"""Point placement for the default mesher: an equilateral lattice with
explicit boundary rows, smoothed near the boundary, triangulated by Triangle.

`placed_triangles(shape, V, S, h)` meshes the planar straight-line graph
(V, S) of `fem.mesh.shape_pslg` (vertices on the boundary, on its arcs and
on the embedded box sides; segments between them):

1. points: the PSLG's vertices (kept where they are); one point at the apex
   of the equilateral triangle on each segment, on each side inside the
   shape (the boundary row); an equilateral lattice aligned with the
   longest straight piece of the boundary (a lattice row through it, the
   lattice's spacing that piece's division), its points farther than
   `GAP` h from the PSLG and `THIN` h from the apexes;
2. the band: the points nearer than `BAND` h to the PSLG move, a collar of
   lattice points beyond it holds them; rounds of {each band point to the
   area-weighted mean of its triangles' circumcentres (optimal Delaunay
   triangulation, ODT); constrained Delaunay of the band and collar
   (Triangle ``p``: no point added)}, then rounds of a local search moving
   each band point to where the smallest angle of its triangles is largest
   (numba, one point at a time), each followed by the constrained Delaunay
   triangulation again (it maximises the smallest angle over all
   triangulations of the points, so no round loses angle);
3. the whole: Triangle ``p`` on every point, the segments constrained.

The interior lattice is not touched: its triangles are equilateral. The
PSLG's vertices are vertices of the result and its segments are edges of it
(Triangle ``p`` adds no point), so arcs keep their vertices on the arcs and
the box sides stay mesh lines.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Lattice points nearer than GAP h to the PSLG are dropped (the boundary
#: row, at about 0.87 h, takes their place).
GAP = 1.3
#: Apex and lattice points nearer than THIN h to an apex are dropped.
THIN = 0.65
#: Points nearer than BAND h to the PSLG are smoothed; COLLAR h more of
#: lattice holds them in the band's triangulation.
BAND = 4.0
COLLAR = 2.5
#: Rounds of ODT + constrained Delaunay, then of max-min-angle search + constrained Delaunay.
ODT_ROUNDS = 4
SEARCH_ROUNDS = 4
#: Part of the mesh cache key: every parameter the placed meshes depend on.
ALGORITHM = ("lattice-odt-maxmin", 1, GAP, THIN, BAND, COLLAR, ODT_ROUNDS, SEARCH_ROUNDS)


def _triangulate(p: np.ndarray, S: np.ndarray) -> np.ndarray:
    import triangle

    out = triangle.triangulate({"vertices": p, "segments": S}, "pQ") if len(S) else \
        triangle.triangulate({"vertices": p}, "Q")
    if len(out["vertices"]) != len(p):
        raise ValueError("constrained Delaunay added points (crossing segments?)")
    return np.asarray(out["triangles"], dtype=np.int64)


def _segment_samples(V, S, k=8):
    A, B = V[S[:, 0]], V[S[:, 1]]
    f = np.arange(1, k) / k
    return np.concatenate([V] + [A + ff * (B - A) for ff in f])


def _aligned_frame(V, S, nb):
    """Origin, unit direction and spacing of the longest run of equal,
    collinear, consecutive boundary segments."""
    A, B = V[S[:nb, 0]], V[S[:nb, 1]]
    d = B - A
    L = np.hypot(d[:, 0], d[:, 1])
    u = d / L[:, None]
    same = np.ones(nb, bool)
    same[1:] = (np.abs(L[1:] - L[:-1]) <= 1e-9 * L.max()) & (np.abs(u[1:] - u[:-1]).max(axis=1) <= 1e-9) & \
        (np.abs(A[1:] - B[:-1]).max(axis=1) <= 1e-9 * L.max())
    same[0] = False
    run_id = np.cumsum(~same)
    total = np.bincount(run_id, L)
    best = int(np.argmax(total))
    first = int(np.flatnonzero(run_id == best)[0])
    return A[first], u[first], float(L[first])


def _merge_close(x, r, rounds=6):
    """Points x (n, 2) with every pair nearer than r merged: a pair whose two
    points are in no other close pair becomes its midpoint (two boundary
    rows meeting at a corner give one point on the bisector), the later
    point of any other close pair is dropped."""
    from scipy.spatial import cKDTree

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


def placed_points(shape, V, S, nb, h):
    """The points of step 1 and, per point, its distance to the PSLG (0 for its vertices)."""
    from scipy.spatial import cKDTree

    A, B = V[S[:, 0]], V[S[:, 1]]
    mid, d = 0.5 * (A + B), B - A
    nrm = np.column_stack([-d[:, 1], d[:, 0]]) * (math.sqrt(3) / 2)
    apex = np.concatenate([mid + nrm, mid - nrm])
    apex = apex[shape.contains(apex, tol=0.0)]
    tree = cKDTree(_segment_samples(V, S))
    apex = _merge_close(apex, THIN * h)
    apex = apex[tree.query(apex)[0] > 0.6 * h]
    o, u, hs = _aligned_frame(V, S, nb)
    w = np.array([-u[1], u[0]])
    s = hs * math.sqrt(3) / 2
    x0, y0, x1, y1 = shape.bounds
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) - o
    cu, cw = corners @ u, corners @ w
    i0, i1 = int(math.floor(cu.min() / hs)) - 1, int(math.ceil(cu.max() / hs)) + 1
    j0, j1 = int(math.floor(cw.min() / s)) - 1, int(math.ceil(cw.max() / s)) + 1
    # distance of every lattice point to the PSLG, up to (BAND + COLLAR + 1) h
    frame = np.array([o[0], o[1], u[0], u[1], w[0], w[1], hs, s])
    dl = _lattice_distance(frame, i0, j0, i1 - i0 + 1, j1 - j0 + 1, A, B, (BAND + COLLAR + 1) * h)
    J, I = np.nonzero(dl > GAP * h)
    dl = dl[J, I]
    J += j0
    I += i0
    uu = (I + 0.5 * (J % 2)) * hs
    ww = J * s
    L = o + uu[:, None] * u + ww[:, None] * w
    inside = shape.contains(L, tol=0.0)
    L, dl = L[inside], dl[inside]
    if len(apex):
        near = np.flatnonzero(dl < GAP * h + 2 * THIN * h + h)
        da = cKDTree(apex).query(L[near], distance_upper_bound=THIN * h)[0]
        keep = np.ones(len(L), bool)
        keep[near[da <= THIN * h]] = False
        L, dl = L[keep], dl[keep]
    P = np.concatenate([V, apex, L])
    dist = np.concatenate([np.zeros(len(V)), tree.query(apex)[0] if len(apex) else np.zeros(0), dl])
    return P, dist


@njit(cache=True)
def _lattice_distance(frame, i0, j0, ni, nj, A, B, R):
    """(nj, ni) distances of the lattice points (i0 + i, j0 + j) to the
    segments A-B, where below R (inf elsewhere)."""
    ox, oy, ux, uy, wx, wy, hs, s = frame
    d = np.full((nj, ni), np.inf)
    for k in range(A.shape[0]):
        ax, ay, bx, by = A[k, 0], A[k, 1], B[k, 0], B[k, 1]
        # the segment's ends in lattice coordinates
        au, aw = (ax - ox) * ux + (ay - oy) * uy, (ax - ox) * wx + (ay - oy) * wy
        bu, bw = (bx - ox) * ux + (by - oy) * uy, (bx - ox) * wx + (by - oy) * wy
        jlo = max(int(math.floor((min(aw, bw) - R) / s)) - j0, 0)
        jhi = min(int(math.ceil((max(aw, bw) + R) / s)) - j0, nj - 1)
        ilo = max(int(math.floor((min(au, bu) - R) / hs)) - 1 - i0, 0)
        ihi = min(int(math.ceil((max(au, bu) + R) / hs)) + 1 - i0, ni - 1)
        ex, ey = bx - ax, by - ay
        ee = ex * ex + ey * ey
        for j in range(jlo, jhi + 1):
            jj = j + j0
            pw = jj * s
            for i in range(ilo, ihi + 1):
                pu = (i + i0 + 0.5 * (jj % 2)) * hs
                px = ox + pu * ux + pw * wx
                py = oy + pu * uy + pw * wy
                f = ((px - ax) * ex + (py - ay) * ey) / ee
                f = min(max(f, 0.0), 1.0)
                dx, dy = px - ax - f * ex, py - ay - f * ey
                r = math.sqrt(dx * dx + dy * dy)
                if r < d[j, i] and r < R:
                    d[j, i] = r
    return d


# ---------------------------------------------------------------- smoothing kernels

@njit(cache=True)
def _star(t, n):
    """CSR of the triangles around each vertex: for vertex v, entries
    ptr[v]:ptr[v+1] of (b, c), the other two vertices counter-clockwise."""
    m = t.shape[0]
    cnt = np.zeros(n + 1, np.int64)
    for e in range(m):
        for k in range(3):
            cnt[t[e, k] + 1] += 1
    for v in range(n):
        cnt[v + 1] += cnt[v]
    fill = cnt[:-1].copy()
    bc = np.empty((cnt[n], 2), np.int64)
    for e in range(m):
        for k in range(3):
            v = t[e, k]
            bc[fill[v], 0] = t[e, (k + 1) % 3]
            bc[fill[v], 1] = t[e, (k + 2) % 3]
            fill[v] += 1
    return cnt, bc


@njit(cache=True, inline="always")
def _tri_quality(ax, ay, bx, by, cx, cy):
    """Sine of the smallest angle of the triangle (negative when clockwise)."""
    ux, uy, vx, vy = bx - ax, by - ay, cx - ax, cy - ay
    cr = ux * vy - uy * vx
    la = (cx - bx) ** 2 + (cy - by) ** 2
    lb = vx * vx + vy * vy
    lc = ux * ux + uy * uy
    # sin(angle at A) = cr / (|b||c|), etc.: the smallest angle's sine is cr / (product of the two longer edges)
    big = max(la * lb, max(lb * lc, la * lc))
    if cr <= 0.0:
        return -1.0
    return cr / math.sqrt(big)


@njit(cache=True)
def _star_quality(p, bc, lo, hi, x, y):
    q = 2.0
    for k in range(lo, hi):
        b, c = bc[k, 0], bc[k, 1]
        r = _tri_quality(x, y, p[b, 0], p[b, 1], p[c, 0], p[c, 1])
        if r < q:
            q = r
    return q


@njit(cache=True)
def _odt(p, t, free):
    """One Jacobi ODT move of the free vertices (area-weighted circumcentres)."""
    n = p.shape[0]
    sx = np.zeros(n)
    sy = np.zeros(n)
    sw = np.zeros(n)
    for e in range(t.shape[0]):
        a, b, c = t[e, 0], t[e, 1], t[e, 2]
        ax, ay, bx, by, cx, cy = p[a, 0], p[a, 1], p[b, 0], p[b, 1], p[c, 0], p[c, 1]
        d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
        if d == 0.0:
            continue
        a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
        ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
        uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
        w = 0.25 * abs(d)
        for v in (a, b, c):
            sx[v] += w * ux
            sy[v] += w * uy
            sw[v] += w
    q = p.copy()
    for v in range(n):
        if free[v] and sw[v] > 0.0:
            q[v, 0] = sx[v] / sw[v]
            q[v, 1] = sy[v] / sw[v]
    return q


@njit(cache=True)
def _maxmin_sweeps(p, t, free, sweeps, steps):
    """Move each free vertex, one at a time, to where the smallest angle of
    its triangles is largest: the neighbours' centroid and a pattern search
    (8 directions, step halved on failure) from the better of it and the
    current place. No triangle inverts; no star's quality decreases."""
    n = p.shape[0]
    ptr, bc = _star(t, n)
    p = p.copy()
    dirs = np.array([[1.0, 0.0], [0.7071067811865476, 0.7071067811865476], [0.0, 1.0],
                     [-0.7071067811865476, 0.7071067811865476], [-1.0, 0.0],
                     [-0.7071067811865476, -0.7071067811865476], [0.0, -1.0],
                     [0.7071067811865476, -0.7071067811865476]])
    for _ in range(sweeps):
        for v in range(n):
            if not free[v]:
                continue
            lo, hi = ptr[v], ptr[v + 1]
            if hi == lo:
                continue
            x, y = p[v, 0], p[v, 1]
            q = _star_quality(p, bc, lo, hi, x, y)
            # neighbours' centroid and the mean edge length
            mx = 0.0
            my = 0.0
            le = 0.0
            for k in range(lo, hi):
                b = bc[k, 0]
                mx += p[b, 0]
                my += p[b, 1]
                le += math.sqrt((p[b, 0] - x) ** 2 + (p[b, 1] - y) ** 2)
            cnt = hi - lo
            mx /= cnt
            my /= cnt
            le /= cnt
            qc = _star_quality(p, bc, lo, hi, mx, my)
            if qc > q:
                x, y, q = mx, my, qc
            step = 0.1 * le
            for _s in range(steps):
                bx, by, bq = x, y, q
                for d in range(8):
                    cx, cy = x + step * dirs[d, 0], y + step * dirs[d, 1]
                    r = _star_quality(p, bc, lo, hi, cx, cy)
                    if r > bq:
                        bx, by, bq = cx, cy, r
                if bq > q:
                    x, y, q = bx, by, bq
                else:
                    step *= 0.5
            p[v, 0] = x
            p[v, 1] = y
    return p


# ---------------------------------------------------------------- the mesher

def smallest_sines(p, t):
    x = p[t]
    ux, uy = x[:, 1, 0] - x[:, 0, 0], x[:, 1, 1] - x[:, 0, 1]
    vx, vy = x[:, 2, 0] - x[:, 0, 0], x[:, 2, 1] - x[:, 0, 1]
    cr = ux * vy - uy * vx
    la = (x[:, 2, 0] - x[:, 1, 0]) ** 2 + (x[:, 2, 1] - x[:, 1, 1]) ** 2
    lb, lc = vx * vx + vy * vy, ux * ux + uy * uy
    return cr / np.sqrt(np.maximum(np.maximum(la * lb, lb * lc), la * lc))


def placed_triangles(shape, V, S, nb, h, odt_rounds=ODT_ROUNDS, search_rounds=SEARCH_ROUNDS, sweeps=2, steps=6,
                     report=None):
    """Vertices (N, 2) and counter-clockwise triangles (M, 3) of the PSLG (V, S)."""
    P, dist = placed_points(shape, V, S, nb, h)
    nv = len(V)
    band = np.flatnonzero((dist < (BAND + COLLAR) * h))
    band = band[band >= nv]
    sub = np.concatenate([np.arange(nv), band])
    q = P[sub]
    free = np.zeros(len(sub), bool)
    free[nv:] = dist[band] < BAND * h
    t = _triangulate(q, S)
    for r in range(odt_rounds):
        q = _odt(q, t, free)
        t = _triangulate(q, S)
        if report is not None:
            report(f"odt {r}", q, t)
    for r in range(search_rounds):
        q = _maxmin_sweeps(q, t, free, sweeps, steps)
        t = _triangulate(q, S)
        if report is not None:
            report(f"search {r}", q, t)
    P = P.copy()
    P[sub] = q
    return P, _triangulate(P, S)
