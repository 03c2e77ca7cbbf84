"""The star searches of `fem.placement`, in plain Python: each vertex
moved in turn, one at a time, to where the worst triangle of its star is
best. The search does not vectorise (every move changes its neighbours'
stars); `fem.fast.star_search` compiles these very functions with numba,
which the placement takes where numba is installed, and the tests compare
the two."""

from __future__ import annotations

import math

import numpy as np


#: The pattern search's 8 directions (unit vectors, 45 degrees apart).
_DIRECTIONS = np.array([[1.0, 0.0], [0.7071067811865476, 0.7071067811865476], [0.0, 1.0],
                        [-0.7071067811865476, 0.7071067811865476], [-1.0, 0.0],
                        [-0.7071067811865476, -0.7071067811865476], [0.0, -1.0],
                        [0.7071067811865476, -0.7071067811865476]])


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


def _too_big(ax, ay, bx, by, cx, cy, amax):
    """Whether the triangle's doubled area exceeds `amax`."""
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) > amax


def _star_quality(p, bc, lo, hi, x, y, mode, amax=np.inf):
    """The smallest quality (`_tri_quality`) of a star's triangles with its
    centre at (x, y); -1 where one's doubled area exceeds `amax`."""
    q = 2.0
    capped = amax < np.inf
    for k in range(lo, hi):
        b, c = bc[k, 0], bc[k, 1]
        if capped and _too_big(x, y, p[b, 0], p[b, 1], p[c, 0], p[c, 1], amax):
            return -1.0
        r = _tri_quality(x, y, p[b, 0], p[b, 1], p[c, 0], p[c, 1], mode)
        if r < q:
            q = r
    return q


def _star_centre(p, bc, lo, hi, x, y):
    """The centroid of the star's outer vertices and their mean distance
    from (x, y): where the sweeps try first, and their first step."""
    mx = 0.0
    my = 0.0
    le = 0.0
    for k in range(lo, hi):
        b = bc[k, 0]
        mx += p[b, 0]
        my += p[b, 1]
        le += math.sqrt((p[b, 0] - x) ** 2 + (p[b, 1] - y) ** 2)
    cnt = hi - lo
    return mx / cnt, my / cnt, le / cnt


def _maxmin_sweeps(p, t, free, sweeps, steps, mode=0, good=2.0, amax=np.inf):
    """Move each free vertex, one at a time, to where the smallest angle of
    its triangles is largest: the neighbours' centroid and a pattern search
    (8 directions, step halved on failure) from the better of it and the
    current place. No triangle inverts or grows past the doubled area
    `amax`; no star's quality decreases."""
    n = p.shape[0]
    ptr, bc = _star(t, n)
    p = p.copy()
    dirs = _DIRECTIONS
    for _ in range(sweeps):
        for v in range(n):
            if not free[v]:
                continue
            lo, hi = ptr[v], ptr[v + 1]
            if hi == lo:
                continue
            x, y = p[v, 0], p[v, 1]
            q = _star_quality(p, bc, lo, hi, x, y, mode, amax)
            if q >= good:  # a star this good limits nothing
                continue
            mx, my, le = _star_centre(p, bc, lo, hi, x, y)
            qc = _star_quality(p, bc, lo, hi, mx, my, mode, amax)
            if qc > q:
                x, y, q = mx, my, qc
            step = 0.1 * le
            for _s in range(steps):
                bx, by, bq = x, y, q
                for d in range(8):
                    cx, cy = x + step * dirs[d, 0], y + step * dirs[d, 1]
                    r = _star_quality(p, bc, lo, hi, cx, cy, mode, amax)
                    if r > bq:
                        bx, by, bq = cx, cy, r
                if bq > q:
                    x, y, q = bx, by, bq
                else:
                    step *= 0.5
            p[v, 0] = x
            p[v, 1] = y
    return p


def _star_sine_ratio(p, bc, lo, hi, x, y, amax):
    """The smallest angle's sine over sin 60 degrees and the smallest radius
    ratio 2 r_in / R_circ of the triangles of a star with its centre at
    (x, y); both -1 when one of them is not counter-clockwise or its
    doubled area exceeds `amax`."""
    s = 2.0
    r = 2.0
    capped = amax < np.inf
    for k in range(lo, hi):
        b, c = bc[k, 0], bc[k, 1]
        if capped and _too_big(x, y, p[b, 0], p[b, 1], p[c, 0], p[c, 1], amax):
            return -1.0, -1.0
        qs = _tri_quality(x, y, p[b, 0], p[b, 1], p[c, 0], p[c, 1], 0)
        if qs < 0.0:
            return -1.0, -1.0
        qr = _tri_quality(x, y, p[b, 0], p[b, 1], p[c, 0], p[c, 1], 1)
        if qs < s:
            s = qs
        if qr < r:
            r = qr
    return s, r


def _ratio_sweeps(p, t, free, sweeps, steps, floor, good=2.0, amax=np.inf):
    """Move each free vertex, one at a time, to where the smallest radius
    ratio 2 r_in / R_circ of its triangles is largest, among the places
    where the smallest angle of its triangles stays at least the smaller of
    its own and `floor` (a sine over sin 60 degrees: the mesh's smallest
    angle passed as `floor` does not fall). The neighbours' centroid and a
    pattern search (8 directions, step halved on failure); a star whose
    ratio is at least `good` is left alone. No triangle inverts or grows
    past the doubled area `amax`; no star's ratio decreases."""
    n = p.shape[0]
    ptr, bc = _star(t, n)
    p = p.copy()
    dirs = _DIRECTIONS
    for _ in range(sweeps):
        for v in range(n):
            if not free[v]:
                continue
            lo, hi = ptr[v], ptr[v + 1]
            if hi == lo:
                continue
            x, y = p[v, 0], p[v, 1]
            s, q = _star_sine_ratio(p, bc, lo, hi, x, y, amax)
            if q >= good or s <= 0.0:
                continue
            fl = min(s, floor)
            mx, my, le = _star_centre(p, bc, lo, hi, x, y)
            sc, qc = _star_sine_ratio(p, bc, lo, hi, mx, my, amax)
            if sc >= fl and qc > q:
                x, y, q = mx, my, qc
            step = 0.1 * le
            for _s in range(steps):
                bx, by, bq = x, y, q
                for d in range(8):
                    cx, cy = x + step * dirs[d, 0], y + step * dirs[d, 1]
                    sc, qc = _star_sine_ratio(p, bc, lo, hi, cx, cy, amax)
                    if sc >= fl and qc > bq:
                        bx, by, bq = cx, cy, qc
                if bq > q:
                    x, y, q = bx, by, bq
                else:
                    step *= 0.5
            p[v, 0] = x
            p[v, 1] = y
    return p
