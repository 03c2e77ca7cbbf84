"""Fused step kernel of any vote rule with fracture: bonds break in the
step, broken neighbours replaced by fictitious points, on runs and on
the CSR path."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .rows import _at, _fetch_add, _frame_pass, _lead_rows, _norm, _opts, _pick, _workers, run_helpers


@njit(cache=True, nogil=True, inline="always")
def _short_bond_sq(tlo, tmax, l1, ujx, ujy):
    """The square c^2 under which a bond of row j (displacement ujx, ujy)
    is intact, its reverse bond too, whatever its shell (-1: none is).

    A bond shorter than c = tlo - 3e-9 (tmax + l1 + |u_j|_1), tlo the
    smaller threshold (less the run's stray, 2 dev, on a run), is intact:
    the full check would break it only where d > thr - slack, and slack
    (the reverse bond's rounding margin) is at most 1e-9 (2.5 tmax + 2 l1
    + 2 |u_j|_1) on a bond with d <= tmax (|u_k|_1 <= |u_j|_1 + |e|_1 +
    sqrt(2) d); 3e-9 leaves room for the rounding of these sums. Such a
    bond needs neither its square root (barycentre rules), its shell nor
    its reverse bond. c^2 is shrunk by far more than its rounding: s2 <
    c^2 gives sqrt(s2) < c (the square root is monotone and correctly
    rounded)."""
    c = tlo - 3e-9 * (tmax + l1 + abs(ujx) + abs(ujy))
    return c * c * (1.0 - 1e-12) if c > 0.0 else -1.0


def fracture_run(D, P=1):
    """The fracture run kernel of degree `D` and period `P` (`rows.run_helpers`:
    closure constants, so that LLVM unrolls the loop over a row's bonds and
    vectorises the loop over the run's rows).

    ``run(j0, j1, ...)`` is `_fracture_rows` of an anchored rule on rows
    j0 <= j < j1, bonds q0 <= q < q0 + (j1 - j0) D, where none of these
    bonds is broken and the short-bond test (`_short_bond_sq`) proves every
    one intact (so none breaks now, and the usual row's arithmetic is the
    whole rule); False (`out` partly written) otherwise: the caller then
    runs `_fracture_rows` on these rows. Without distance weights the test
    takes the run's reference bond vectors `ev` (`run_vectors`: x's then
    y's, in `off`'s order), which no row's bond vector x0_k - x0_j leaves
    by more than `dev` (a margin of 2 dev), so it reads no reference
    position."""
    zero, unit, two, rx, ry, offsets, phase = run_helpers(D, P)

    @njit(cache=True, nogil=True, inline="always")
    def any_broken(broken, q0, n):
        # unsigned: no wraparound test, a vector OR (0.79 -> 0.02 ns a flag)
        anyb = False
        bq = np.uint64(q0)
        for i in range(n):
            anyb |= broken[bq + np.uint64(i)]
        return anyb

    @njit(cache=True, nogil=True, inline="always", error_model="numpy")
    def mean_rows(j0, j1, off, ev, dev, t1, t2, l1, u, out, K, da, coupled):
        # the plain mean of the votes, each bond tested on the run's reference vectors
        u0 = u[0]
        u1 = u[1]
        o0 = out[0]
        o1 = out[1]
        tmax = max(t1, t2)
        tdev = min(t1, t2) - 2.0 * dev
        w = 1.0 / D
        b0 = np.uint64(j0)
        ta, tb = offsets(off)
        ea, eb = offsets(ev[0:P * D])
        fa, fb = offsets(ev[P * D:2 * P * D])
        ok = True
        for i in range(j1 - j0):
            j = b0 + np.uint64(i)
            m = phase(i)
            ujx = u0[j]
            ujy = u1[j]
            c2 = _short_bond_sq(tdev, tmax, l1, ujx, ujy)
            ax = 0.0
            ay = 0.0
            for q in range(D):
                ka = j + ta[q]
                kb = j + tb[q]
                ukx = _at(u0, ka, kb, m)
                uky = _at(u1, ka, kb, m)
                gx = _pick(m, ea[q], eb[q]) + ukx - ujx
                gy = _pick(m, fa[q], fb[q]) + uky - ujy
                ok &= gx * gx + gy * gy < c2
                ax += w * ukx
                ay += w * uky
            if coupled:
                ay += (K * da[j]) * ax
            o0[j] = ax
            o1[j] = ay
        return ok

    @njit(cache=True, nogil=True, inline="always", error_model="numpy")
    def distance_rows(j0, j1, off, t1, t2, l1, rf, u, out, K, da, coupled):
        # the general path of `_fracture_rows` with no bond broken and
        # anchored votes: weights d / rs, the source terms all 0
        u0 = u[0]
        u1 = u[1]
        o0 = out[0]
        o1 = out[1]
        tmax = max(t1, t2)
        tmin = min(t1, t2)
        b0 = np.uint64(j0)
        ta, tb = offsets(off)
        ok = True
        for i in range(j1 - j0):
            j = b0 + np.uint64(i)
            m = phase(i)
            ujx = u0[j]
            ujy = u1[j]
            rjx = rx(rf, j)
            rjy = ry(rf, j)
            c2 = _short_bond_sq(tmin, tmax, l1, ujx, ujy)
            rs = 0.0
            for q in range(D):
                ka = j + ta[q]
                kb = j + tb[q]
                gx = _pick(m, rx(rf, ka), rx(rf, kb)) - rjx + _at(u0, ka, kb, m) - ujx
                gy = _pick(m, ry(rf, ka), ry(rf, kb)) - rjy + _at(u1, ka, kb, m) - ujy
                s2 = gx * gx + gy * gy
                ok &= s2 < c2
                rs += math.sqrt(s2)
            ok &= rs > 0.0
            sx = 0.0
            sy = 0.0
            for q in range(D):
                ka = j + ta[q]
                kb = j + tb[q]
                ukx = _at(u0, ka, kb, m)
                uky = _at(u1, ka, kb, m)
                wq = _norm(_pick(m, rx(rf, ka), rx(rf, kb)) - rjx + ukx - ujx,
                           _pick(m, ry(rf, ka), ry(rf, kb)) - rjy + uky - ujy) / rs
                sx += wq * ukx
                sy += wq * uky
            sx += 0.0 * ujx
            sy += 0.0 * ujy
            if coupled:
                sy += (K * da[j]) * sx
            o0[j] = sx
            o1[j] = sy
        return ok

    @njit(cache=True, nogil=True, inline="always", error_model="numpy")
    def run(j0, j1, off, ev, dev, q0, broken, t1, t2, l1, rf, u, out, lead, dist, K, da, coupled):
        if any_broken(broken, q0, (j1 - j0) * D):
            return False
        if dist:
            ok = distance_rows(j0, j1, off, t1, t2, l1, rf, u, out, K, da, coupled)
        else:
            ok = mean_rows(j0, j1, off, ev, dev, t1, t2, l1, u, out, K, da, coupled)
        _lead_rows(j0, j1, u, out, lead)
        return ok

    return run


_fracture_run4 = fracture_run(4)
_fracture_run6 = fracture_run(6)
_fracture_run3p2 = fracture_run(3, 2)


@njit(cache=True, nogil=True, inline="always")
def _bond_breaks(q, d, ex, ey, ukx, uky, ujx, ujy, t1, t2, shell, partner):
    """Whether intact bond q (length d, reference vector ex, ey) breaks
    now: past its shell's threshold, or its reverse bond past that one's;
    the reverse bond's length differs from d by rounding only, and is
    computed only where that could decide."""
    thr = t1 if shell[q] == 1 else t2
    if d > thr:
        return True
    p = partner[q]
    if p < 0:
        return False
    thr_p = t1 if t1 == t2 else (t1 if shell[p] == 1 else t2)
    slack = 1e-9 * (thr_p + abs(ex) + abs(ey) + abs(ukx) + abs(uky) + abs(ujx) + abs(ujy))
    return d > thr_p - slack and _norm(-ex + ujx - ukx, -ey + ujy - uky) > thr_p


@njit(cache=True, nogil=True, inline="always")
def _break_row(j, a, b, indices, partner, shell, t1, t2, ref, u, broken, s, dist, l1, bstep, t):
    """Row j's bonds a <= q < b tested, those past their threshold broken
    (`broken`, `bstep` at step `t`); returns (bonds broken now, bonds
    intact, the plain mean of the intact votes (x, y): the whole rule of an
    anchored row with no broken bond, the usual row, and under distance
    weights the sum rs of the row's weights)."""
    tmax = max(t1, t2)
    ujx = u[0, j]
    ujy = u[1, j]
    rjx = ref[j, 0]
    rjy = ref[j, 1]
    c2 = _short_bond_sq(min(t1, t2), tmax, l1, ujx, ujy)
    rs = 0.0
    cnt = 0
    intact = 0
    w = 1.0 / (b - a)
    ax = 0.0
    ay = 0.0
    for q in range(a, b):
        k = indices[q]
        ukx = u[0, k]
        uky = u[1, k]
        if not broken[q]:
            ex = ref[k, 0] - rjx
            ey = ref[k, 1] - rjy
            gx = ex + ukx - ujx
            gy = ey + uky - ujy
            s2 = gx * gx + gy * gy
            if s2 < c2:  # a short bond: read as 4 + 1 bytes and the positions
                intact += 1
                ax += w * ukx
                ay += w * uky
                if dist:
                    rs += math.sqrt(s2)
                continue
            d = math.sqrt(s2)  # = _norm(gx, gy)
            if _bond_breaks(q, d, ex, ey, ukx, uky, ujx, ujy, t1, t2, shell, partner):
                broken[q] = True
                bstep[q] = t
                cnt += 1
            else:
                intact += 1
                ax += w * ukx
                ay += w * uky
                if dist:
                    rs += d
        if broken[q] and dist:
            rs += abs(s) * _norm(ref[k, 0] - ref[j, 0], ref[k, 1] - ref[j, 1])
    return cnt, intact, ax, ay, rs


@njit(cache=True, nogil=True, inline="always")
def _general_row(j, a, b, indices, ref, u, broken, lam, s, dist, rs):
    """Follower j's new displacement (x, y) under its rule with broken
    neighbours: the source (literal votes, fictitious points x_j(t-1) +
    s e_jk), then the intact votes; `rs` the row's weight sum under
    distance weights (`_break_row`)."""
    ujx = u[0, j]
    ujy = u[1, j]
    deg = b - a
    uniform = (not dist) or not (rs > 0.0)
    if uniform:
        rs = float(deg)
    sx = 0.0
    sy = 0.0
    wdiag = 0.0
    for q in range(a, b):
        k = indices[q]
        ex = ref[k, 0] - ref[j, 0]
        ey = ref[k, 1] - ref[j, 1]
        if uniform:
            raw = 1.0
        elif broken[q]:
            raw = abs(s) * _norm(ex, ey)
        else:
            raw = _norm(ex + u[0, k] - ujx, ey + u[1, k] - ujy)
        w = raw / rs
        if broken[q]:
            c = (s - 1.0 + lam) * w
            wdiag += w
        else:
            c = lam * w
        sx += c * ex
        sy += c * ey
    for q in range(a, b):
        if broken[q]:
            continue
        k = indices[q]
        if uniform:
            w = 1.0 / rs
        else:
            ex = ref[k, 0] - ref[j, 0]
            ey = ref[k, 1] - ref[j, 1]
            w = _norm(ex + u[0, k] - ujx, ey + u[1, k] - ujy) / rs
        sx += w * u[0, k]
        sy += w * u[1, k]
    sx += wdiag * ujx
    sy += wdiag * ujy
    return sx, sy


@njit(cache=True, nogil=True, inline="always")
def _fracture_rows(j0, j1, indptr, indices, partner, shell, t1, t2, ref, u, out, lead, broken, lam, s, dist, K, da, l1,
                   bstep, t):
    """Rows j0 <= j < j1 of `step_fracture`; returns the number of their
    bonds broken now. One call per block of rows, not per row: a call
    between jitted functions increments and decrements every array
    argument's reference count, which per row cost the serial kernel
    three times its work.

    `l1` bounds |ex| + |ey| over every bond (`bond_l1_bound`); an infinite
    `l1` turns the short-bond test off (every bond then takes the full
    check: the tests hold the two to the same bonds and positions)."""
    coupled = K != 0.0
    total = 0
    for j in range(j0, j1):
        a = indptr[j]
        b = indptr[j + 1]
        cnt, intact, ax, ay, rs = _break_row(j, a, b, indices, partner, shell, t1, t2, ref, u, broken, s, dist, l1,
                                             bstep, t)
        total += cnt
        if lead[j]:
            out[0, j] = u[0, j]
            out[1, j] = u[1, j]
            continue
        if not (not dist and lam == 0.0 and intact == np.int64(b - a)):
            ax, ay = _general_row(j, a, b, indices, ref, u, broken, lam, s, dist, rs)
        if coupled:
            ay += (K * da[j]) * ax
        out[0, j] = ax
        out[1, j] = ay
    return total


#: Rows per chunk of a run in `step_fracture`: a chunk with a bond broken
#: or near its threshold is taken again in sub-chunks of `_SUB_CHUNK` rows,
#: and a sub-chunk with one goes whole to `_fracture_rows` (a crack across
#: every lattice row, as where a clamp pulls a body apart, then leaves
#: `_SUB_CHUNK` rows of each such chunk on that path, not all of it).
_CHUNK = 256
_SUB_CHUNK = 32


@njit(cache=True, nogil=True)
def run_vectors(seg, spat, sper, roff, indptr, indices, ref):
    """The reference bond vectors of each run (`find_runs`) and how far its
    rows' own stray from them: (rvec (2 len(roff),) float64, for the run
    whose offsets sit at roff[p:p + P d], period P, degree d: rvec[2 p +
    r d + q] = x0_k - x0_j of bond q of its row j = seg + r (r < P), and
    rvec[2 p + P d + r d + q] its y0_k - y0_j; sdev (n_seg,) float64, the
    largest |x0_k - x0_j - rvec[...]| or |y0_k - y0_j - rvec[...]| over the
    run's rows and bonds (on a lattice, whose rows repeat their bond
    vectors to a few ulps of the coordinates; 0 for CSR segments)). The
    fracture run kernel tests bond lengths with these (`fracture_run`)."""
    ns = spat.shape[0]
    rvec = np.zeros(2 * roff.shape[0])
    sdev = np.zeros(ns)
    for sg in range(ns):
        p = spat[sg]
        if p < 0:
            continue
        P = sper[sg]
        j0 = seg[sg]
        j1 = seg[sg + 1]
        d = np.int64(indptr[j0 + 1]) - np.int64(indptr[j0])
        for r in range(P):
            j = j0 + r
            a = np.int64(indptr[j])
            for q in range(d):
                k = np.int64(indices[a + q])
                rvec[2 * p + r * d + q] = ref[k, 0] - ref[j, 0]
                rvec[2 * p + P * d + r * d + q] = ref[k, 1] - ref[j, 1]
        m = 0.0
        for j in range(j0, j1):
            r = (j - j0) % P
            a = np.int64(indptr[j])
            for q in range(d):
                k = np.int64(indices[a + q])
                m = max(m, abs(ref[k, 0] - ref[j, 0] - rvec[2 * p + r * d + q]),
                        abs(ref[k, 1] - ref[j, 1] - rvec[2 * p + P * d + r * d + q]))
        sdev[sg] = m
    return rvec, sdev


@njit(cache=True, nogil=True, error_model="numpy")
def _fracture_unit(s0, s1, seg, spat, sper, roff, rvec, sdev, rt, r2, indptr, indices, partner, shell, t1, t2, ref, u, out,
                   lead, broken, lam, s, dist, K, da, l1, bstep, t):
    """Segments s0 <= i < s1 of `step_fracture`; returns the number of
    their bonds broken now, and of their rows `_fracture_rows` took."""
    coupled = K != 0.0
    total = 0
    exact = 0
    for sg in range(s0, s1):
        j0 = seg[sg]
        j1 = seg[sg + 1]
        p = spat[sg]
        run = p >= 0 and lam == 0.0
        d = np.int64(indptr[j0 + 1] - indptr[j0])
        c0 = j0
        fine = j0  # rows c0 < fine: a chunk that failed, retried in sub-chunks
        while c0 < j1:
            if not run:
                c1 = j1
            elif c0 < fine:
                c1 = min(fine, c0 + _SUB_CHUNK)
            else:
                c1 = min(j1, c0 + _CHUNK)
            ok = False
            if run:
                q0 = np.int64(indptr[c0])
                per = sper[sg]
                ev = rvec[2 * p:2 * p + 2 * per * d]
                dev = sdev[sg]
                if d == 4 and per == 1:
                    ok = _fracture_run4(c0, c1, roff[p:p + 4], ev, dev, q0, broken, t1, t2, l1, rt, u, out, lead, dist, K, da,
                                        coupled)
                elif d == 6 and per == 1:
                    ok = _fracture_run6(c0, c1, roff[p:p + 6], ev, dev, q0, broken, t1, t2, l1, rt, u, out, lead, dist, K, da,
                                        coupled)
                elif d == 3 and per == 2:
                    ok = _fracture_run3p2(c0, c1, roff[p:p + 6], ev, dev, q0, broken, t1, t2, l1, r2, u, out, lead, dist, K,
                                          da, coupled)
            if not ok:
                if run and c0 >= fine and c1 - c0 > _SUB_CHUNK:
                    fine = c1
                    continue
                total += _fracture_rows(c0, c1, indptr, indices, partner, shell, t1, t2, ref, u, out, lead, broken, lam,
                                        s, dist, K, da, l1, bstep, t)
                exact += c1 - c0
            c0 = c1
    return total, exact


@njit(**_opts)
def step_fracture(
    seg, spat, sper, roff, rvec, sdev, units, rt, r2, indptr, indices, partner, shell, t1, t2, ref, u, out, lead, broken,
    lam, s, dist, K, da, fptr, fidx, fdat, l1, bstep, t, exact_rows,
):
    """Any linear or distance-weighted rule with fracture.

    Per body site j, in one pass: every intact bond j-k whose length in the
    intermediate configuration, or its reverse bond's, exceeds its shell's
    threshold (t1 first shell, t2 second) breaks now (`broken` updated in
    place; the reverse bond is decided identically in k's row, so no row
    writes another's bond); then the follower takes its rule's mean of the
    votes, a broken neighbour replaced by the fictitious point
    x_j(t-1) + s e_jk (weight |s| |e_jk| under distance weights).
    `dist` selects distance weights; K couples y to x (Poisson); `l1`
    bounds |x0_k - x0_j|_1 over every bond (`bond_l1_bound`); a bond
    broken now gets step `t` in `bstep` (nnz,) int32 (the engine's break
    steps: no pass over every bond afterwards).
    Segments (`find_runs`) grouped into units (`segment_units`): a run's
    rows take its run kernel in chunks of `_CHUNK` rows (a chunk that
    fails, again in sub-chunks of `_SUB_CHUNK`) wherever none of their
    bonds is broken or near its threshold (anchored rules), every other row
    `_fracture_rows`, so the same bonds break at the same step.
    Returns the number of bonds (directed) broken at this step;
    exact_rows[0] (int64) is set to the number of rows `_fracture_rows`
    took (the CSR rows and the run chunks that failed).
    """
    nb = indptr.shape[0] - 1
    nu = units.shape[0] - 1
    nw = _workers(nu)
    taken = np.zeros(nw, dtype=np.int64)
    newly = np.zeros(nw, dtype=np.int64)
    exact = np.zeros(nw, dtype=np.int64)
    for w in prange(nw):
        for i in range(nw):
            r = (w + i) % nw
            r0 = r * nu // nw
            r1 = (r + 1) * nu // nw
            while True:
                c = r0 + _fetch_add(taken, r, 1)
                if c >= r1:
                    break
                nw_, ne_ = _fracture_unit(
                    units[c], units[c + 1], seg, spat, sper, roff, rvec, sdev, rt, r2, indptr, indices, partner, shell, t1, t2, ref, u,
                    out, lead, broken, lam, s, dist, K, da, l1, bstep, t,
                )
                newly[w] += nw_
                exact[w] += ne_
    _frame_pass(nb, out, fptr, fidx, fdat)
    exact_rows[0] = exact.sum()
    return newly.sum()

