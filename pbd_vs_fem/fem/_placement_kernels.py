"""numba kernels of `fem.placement` (a module of their own so that the
mesh cache key, which reads placement's parameters, does not load numba)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _inside_rows(frame, i0, j0, ni, nj, A, B):
    """(nj, ni) mask of the lattice points (i0 + i, j0 + j) inside the
    closed polygon of the segments A-B (even-odd rule along each lattice row)."""
    ox, oy, ux, uy, wx, wy, hs, s = frame
    m = A.shape[0]
    au = (A[:, 0] - ox) * ux + (A[:, 1] - oy) * uy
    aw = (A[:, 0] - ox) * wx + (A[:, 1] - oy) * wy
    bu = (B[:, 0] - ox) * ux + (B[:, 1] - oy) * uy
    bw = (B[:, 0] - ox) * wx + (B[:, 1] - oy) * wy
    count = np.zeros(nj + 1, np.int64)
    for k in range(m):
        lo = max(int(math.floor(min(aw[k], bw[k]) / s)) - j0, 0)
        hi = min(int(math.ceil(max(aw[k], bw[k]) / s)) - j0, nj - 1)
        for j in range(lo, hi + 1):
            wj = (j + j0) * s
            if (aw[k] > wj) != (bw[k] > wj):
                count[j + 1] += 1
    for j in range(nj):
        count[j + 1] += count[j]
    cross = np.empty(count[nj])
    fill = count[:-1].copy()
    for k in range(m):
        lo = max(int(math.floor(min(aw[k], bw[k]) / s)) - j0, 0)
        hi = min(int(math.ceil(max(aw[k], bw[k]) / s)) - j0, nj - 1)
        for j in range(lo, hi + 1):
            wj = (j + j0) * s
            if (aw[k] > wj) != (bw[k] > wj):
                cross[fill[j]] = au[k] + (wj - aw[k]) * (bu[k] - au[k]) / (bw[k] - aw[k])
                fill[j] += 1
    inside = np.zeros((nj, ni), np.bool_)
    for j in range(nj):
        c = np.sort(cross[count[j]:count[j + 1]])
        shift = 0.5 * ((j + j0) % 2)
        for q in range(0, len(c) - 1, 2):
            ilo = max(int(math.ceil(c[q] / hs - shift)) - i0, 0)
            ihi = min(int(math.floor(c[q + 1] / hs - shift)) - i0, ni - 1)
            for i in range(ilo, ihi + 1):
                inside[j, i] = True
    return inside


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
def _tri_quality(ax, ay, bx, by, cx, cy, mode):
    """The triangle's quality, negative when clockwise: mode 0 the sine of
    its smallest angle over sin 60 degrees, 1 its radius ratio 2 r_in / R_circ,
    2 the smaller of the two (1 for the equilateral triangle)."""
    ux, uy, vx, vy = bx - ax, by - ay, cx - ax, cy - ay
    cr = ux * vy - uy * vx
    if cr <= 0.0:
        return -1.0
    la = (cx - bx) ** 2 + (cy - by) ** 2
    lb = vx * vx + vy * vy
    lc = ux * ux + uy * uy
    # sin(angle at A) = cr / (|b||c|), etc.: the smallest angle's sine is cr / (product of the two longer edges)
    q = 2.0
    if mode != 1:
        big = max(la * lb, max(lb * lc, la * lc))
        q = cr / math.sqrt(big) / 0.8660254037844386
    if mode != 0:
        a, b, c = math.sqrt(la), math.sqrt(lb), math.sqrt(lc)
        # 2 r / R = 8 area^2 / (s a b c), area = cr / 2, s = (a + b + c) / 2
        r = 4.0 * cr * cr / ((a + b + c) * a * b * c)
        q = min(q, r)
    return q


@njit(cache=True)
def _star_quality(p, bc, lo, hi, x, y, mode):
    q = 2.0
    for k in range(lo, hi):
        b, c = bc[k, 0], bc[k, 1]
        r = _tri_quality(x, y, p[b, 0], p[b, 1], p[c, 0], p[c, 1], mode)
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
def _maxmin_sweeps(p, t, free, sweeps, steps, mode=0, good=2.0):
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
            q = _star_quality(p, bc, lo, hi, x, y, mode)
            if q >= good:  # a star this good limits nothing
                continue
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
            qc = _star_quality(p, bc, lo, hi, mx, my, mode)
            if qc > q:
                x, y, q = mx, my, qc
            step = 0.1 * le
            for _s in range(steps):
                bx, by, bq = x, y, q
                for d in range(8):
                    cx, cy = x + step * dirs[d, 0], y + step * dirs[d, 1]
                    r = _star_quality(p, bc, lo, hi, cx, cy, mode)
                    if r > bq:
                        bx, by, bq = cx, cy, r
                if bq > q:
                    x, y, q = bx, by, bq
                else:
                    step *= 0.5
            p[v, 0] = x
            p[v, 1] = y
    return p


@njit(cache=True)
def _worst(p, t):
    """The smallest of the triangles' smallest-angle sines, of their radius
    ratios 2 r_in / R_circ and of their doubled signed areas (p (N, 2), t (M, 3))."""
    smin = 2.0
    rmin = 2.0
    cmin = np.inf
    for e in range(t.shape[0]):
        a, b, c = t[e, 0], t[e, 1], t[e, 2]
        ux, uy = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1]
        vx, vy = p[c, 0] - p[a, 0], p[c, 1] - p[a, 1]
        cr = ux * vy - uy * vx
        cmin = min(cmin, cr)
        la = (p[c, 0] - p[b, 0]) ** 2 + (p[c, 1] - p[b, 1]) ** 2
        lb = vx * vx + vy * vy
        lc = ux * ux + uy * uy
        big = max(la * lb, max(lb * lc, la * lc))
        if big > 0.0:
            smin = min(smin, abs(cr) / math.sqrt(big))
        la, lb, lc = math.sqrt(la), math.sqrt(lb), math.sqrt(lc)
        den = (la + lb + lc) * la * lb * lc
        if den > 0.0:
            rmin = min(rmin, 4.0 * cr * cr / den)
        else:
            rmin = 0.0
    return smin, rmin, cmin
