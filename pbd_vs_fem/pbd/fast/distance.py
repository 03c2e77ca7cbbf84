"""Fused step kernels of the distance-weighted rule without fracture:
votes weighted by the current bond lengths, on runs and on the CSR path."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .rows import _at, _frame_pass, _lead_rows, _norm, _opts, _pick, _spans, run_helpers


def distance_run(D, P=1):
    """The distance-weighted run kernel of degree `D` and period `P` (`rows.run_helpers`:
    closure constants, so that LLVM unrolls the loop over a row's bonds and
    vectorises the loop over the run's rows)."""
    zero, unit, two, rx, ry, offsets, phase = run_helpers(D, P)

    @njit(cache=True, nogil=True, inline="always", error_model="numpy")
    def run(j0, j1, off, rf, u, out, lead, lam):
        # step_distance's rows j0 <= j < j1; False where a row's neighbours
        # all sit on it (the caller then redoes the rows on the CSR path,
        # which votes uniformly there)
        u0 = u[0]
        u1 = u[1]
        o0 = out[0]
        o1 = out[1]
        b0 = np.uint64(j0)
        ta, tb = offsets(off)
        ok = True
        if lam == 0.0:
            for i in range(j1 - j0):
                j = b0 + np.uint64(i)
                m = phase(i)
                ujx = u0[j]
                ujy = u1[j]
                rjx = rx(rf, j)
                rjy = ry(rf, j)
                rs = 0.0
                ax = 0.0
                ay = 0.0
                for q in range(D):
                    ka = j + ta[q]
                    kb = j + tb[q]
                    ukx = _at(u0, ka, kb, m)
                    uky = _at(u1, ka, kb, m)
                    d = _norm(_pick(m, rx(rf, ka), rx(rf, kb)) - rjx + ukx - ujx,
                              _pick(m, ry(rf, ka), ry(rf, kb)) - rjy + uky - ujy)
                    rs += d
                    ax += d * ukx
                    ay += d * uky
                ok &= rs > 0.0
                inv = 1.0 / rs
                o0[j] = ax * inv
                o1[j] = ay * inv
        else:
            for i in range(j1 - j0):
                j = b0 + np.uint64(i)
                m = phase(i)
                ujx = u0[j]
                ujy = u1[j]
                rjx = rx(rf, j)
                rjy = ry(rf, j)
                rs = 0.0
                ax = 0.0
                ay = 0.0
                ex_s = 0.0
                ey_s = 0.0
                for q in range(D):
                    ka = j + ta[q]
                    kb = j + tb[q]
                    ukx = _at(u0, ka, kb, m)
                    uky = _at(u1, ka, kb, m)
                    ex = _pick(m, rx(rf, ka), rx(rf, kb)) - rjx
                    ey = _pick(m, ry(rf, ka), ry(rf, kb)) - rjy
                    d = _norm(ex + ukx - ujx, ey + uky - ujy)
                    rs += d
                    ax += d * ukx
                    ay += d * uky
                    ex_s += d * ex
                    ey_s += d * ey
                ok &= rs > 0.0
                inv = 1.0 / rs
                o0[j] = ax * inv + ex_s * inv
                o1[j] = ay * inv + ey_s * inv
        _lead_rows(j0, j1, u, out, lead)
        return ok

    return run

_distance_run4 = distance_run(4)
_distance_run6 = distance_run(6)
_distance_run3p2 = distance_run(3, 2)



@njit(cache=True, nogil=True, inline="always")
def _distance_rows(j0, j1, indptr, indices, ref, u, out, lead, lam):
    """step_distance's rows j0 <= j < j1 on the CSR path."""
    for j in range(j0, j1):
        if lead[j]:
            out[0, j] = u[0, j]
            out[1, j] = u[1, j]
            continue
        a = indptr[j]
        b = indptr[j + 1]
        ujx = u[0, j]
        ujy = u[1, j]
        rs = 0.0
        ax = 0.0
        ay = 0.0
        ex_s = 0.0
        ey_s = 0.0
        if lam == 0.0:
            # anchored: the weighted bond vectors are not needed (two
            # accumulators fewer; at 1e6 sites, load 8, this put the kernel
            # level with bench_pbd's plain one: 30.7 / 29.6 ms square,
            # 50.7 / 53.8 ms hexagonal)
            for q in range(a, b):
                k = indices[q]
                d = _norm(ref[k, 0] - ref[j, 0] + u[0, k] - ujx, ref[k, 1] - ref[j, 1] + u[1, k] - ujy)
                rs += d
                ax += d * u[0, k]
                ay += d * u[1, k]
        else:
            for q in range(a, b):
                k = indices[q]
                ex = ref[k, 0] - ref[j, 0]
                ey = ref[k, 1] - ref[j, 1]
                d = _norm(ex + u[0, k] - ujx, ey + u[1, k] - ujy)
                rs += d
                ax += d * u[0, k]
                ay += d * u[1, k]
                ex_s += d * ex
                ey_s += d * ey
        if rs > 0.0:
            inv = 1.0 / rs
            ox = ax * inv
            oy = ay * inv
            if lam != 0.0:
                ox += ex_s * inv
                oy += ey_s * inv
        else:
            w = 1.0 / (b - a)
            ox = 0.0
            oy = 0.0
            if lam != 0.0:
                for q in range(a, b):
                    k = indices[q]
                    ox += (lam * w) * (ref[k, 0] - ref[j, 0])
                    oy += (lam * w) * (ref[k, 1] - ref[j, 1])
            for q in range(a, b):
                k = indices[q]
                ox += w * u[0, k]
                oy += w * u[1, k]
        out[0, j] = ox
        out[1, j] = oy


@njit(cache=True, nogil=True, error_model="numpy")
def _distance_segments(s0, s1, seg, spat, sper, roff, indptr, indices, ref, rt, r2, u, out, lead, lam):
    """Segments s0 <= s < s1 of `step_distance` (as `_uniform_segments`)."""
    for s in range(s0, s1):
        j0 = seg[s]
        j1 = seg[s + 1]
        p = spat[s]
        per = sper[s]
        d = np.int64(indptr[j0 + 1] - indptr[j0])
        ok = False
        if p >= 0 and d == 4 and per == 1:
            ok = _distance_run4(j0, j1, roff[p:p + 4], rt, u, out, lead, lam)
        elif p >= 0 and d == 6 and per == 1:
            ok = _distance_run6(j0, j1, roff[p:p + 6], rt, u, out, lead, lam)
        elif p >= 0 and d == 3 and per == 2:
            ok = _distance_run3p2(j0, j1, roff[p:p + 6], r2, u, out, lead, lam)
        if not ok:
            _distance_rows(j0, j1, indptr, indices, ref, u, out, lead, lam)


@njit(**_opts)
def step_distance(seg, spat, sper, roff, indptr, indices, ref, rt, r2, u, out, lead, lam, fptr, fidx, fdat):
    """Distance-weighted rule without fracture: votes weighted by the
    current bond length |x_k - x_j| of the intermediate configuration;
    `lam` 0 anchored, 1 literal. A site whose neighbours all sit on it
    votes uniformly. `rt` the reference positions `ref` (N, 2) seen flat
    (2 N,) (the run kernels of period 1), `r2` the same (2, N) (those of
    period 2; (2, 0) where there are none). Segments (`find_runs`) in
    parallel: runs on their run kernel, the other rows on the CSR path."""
    nb = indptr.shape[0] - 1
    ns = seg.shape[0] - 1
    nw = _spans(ns)
    for w in prange(nw):
        _distance_segments(w * ns // nw, (w + 1) * ns // nw, seg, spat, sper, roff, indptr, indices, ref, rt, r2, u,
                           out, lead, lam)
    _frame_pass(nb, out, fptr, fidx, fdat)
