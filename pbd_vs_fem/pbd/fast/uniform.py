"""Fused step kernels of the uniform rules (barycentre, Poisson) without
fracture: the mean of the votes, on runs and on the CSR path."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .rows import _at, _frame_pass, _lead_rows, _opts, _spans, run_helpers


def uniform_run(D, P=1):
    """The uniform run kernel of degree `D` and period `P` (`rows.run_helpers`:
    closure constants, so that LLVM unrolls the loop over a row's bonds and
    vectorises the loop over the run's rows)."""
    zero, unit, two, rx, ry, offsets, phase = run_helpers(D, P)

    @njit(cache=True, nogil=True, inline="always")
    def run(j0, j1, off, u, out, lead, src, has_src, K, da, coupled):
        # step_uniform's rows j0 <= j < j1
        w = 1.0 / D
        u0 = u[0]
        u1 = u[1]
        o0 = out[0]
        o1 = out[1]
        s0 = src[0]
        s1 = src[1]
        b0 = np.uint64(j0)
        ta, tb = offsets(off)
        if has_src or coupled:
            for i in range(j1 - j0):
                j = b0 + np.uint64(i)
                m = phase(i)
                if has_src:
                    sx = s0[j]
                    sy = s1[j]
                else:
                    sx = 0.0
                    sy = 0.0
                for q in range(D):
                    ka = j + ta[q]
                    kb = j + tb[q]
                    sx += w * _at(u0, ka, kb, m)
                    sy += w * _at(u1, ka, kb, m)
                if coupled:
                    sy += (K * da[j]) * sx
                o0[j] = sx
                o1[j] = sy
        else:
            for i in range(j1 - j0):
                j = b0 + np.uint64(i)
                m = phase(i)
                sx = 0.0
                sy = 0.0
                for q in range(D):
                    ka = j + ta[q]
                    kb = j + tb[q]
                    sx += w * _at(u0, ka, kb, m)
                    sy += w * _at(u1, ka, kb, m)
                o0[j] = sx
                o1[j] = sy
        _lead_rows(j0, j1, u, out, lead)

    return run

_uniform_run4 = uniform_run(4)
_uniform_run6 = uniform_run(6)
# honeycomb: a column's rows alternate between two patterns
_uniform_run3p2 = uniform_run(3, 2)


@njit(cache=True, nogil=True, inline="always")
def _uniform_rows(j0, j1, indptr, indices, u, out, lead, src, has_src, K, da, coupled):
    """step_uniform's rows j0 <= j < j1 on the CSR path."""
    for j in range(j0, j1):
        if lead[j]:
            out[0, j] = u[0, j]
            out[1, j] = u[1, j]
            continue
        a = indptr[j]
        b = indptr[j + 1]
        w = 1.0 / (b - a)
        if has_src:
            sx = src[0, j]
            sy = src[1, j]
        else:
            sx = 0.0
            sy = 0.0
        for q in range(a, b):
            k = indices[q]
            sx += w * u[0, k]
            sy += w * u[1, k]
        if coupled:
            sy += (K * da[j]) * sx
        out[0, j] = sx
        out[1, j] = sy


@njit(cache=True, nogil=True, error_model="numpy")
def _uniform_segments(s0, s1, seg, spat, sper, roff, indptr, indices, u, out, lead, src, K, da):
    """Segments s0 <= s < s1 of `step_uniform` (compiled once, called by the
    parallel kernel and its serial twin alike: the run kernels inlined into
    a parallel loop cost its first compilation seconds more)."""
    nb = indptr.shape[0] - 1
    has_src = src.shape[1] == nb
    coupled = K != 0.0
    for s in range(s0, s1):
        j0 = seg[s]
        j1 = seg[s + 1]
        p = spat[s]
        per = sper[s]
        d = np.int64(indptr[j0 + 1] - indptr[j0])
        if p >= 0 and d == 4 and per == 1:
            _uniform_run4(j0, j1, roff[p:p + 4], u, out, lead, src, has_src, K, da, coupled)
        elif p >= 0 and d == 6 and per == 1:
            _uniform_run6(j0, j1, roff[p:p + 6], u, out, lead, src, has_src, K, da, coupled)
        elif p >= 0 and d == 3 and per == 2:
            _uniform_run3p2(j0, j1, roff[p:p + 6], u, out, lead, src, has_src, K, da, coupled)
        else:
            _uniform_rows(j0, j1, indptr, indices, u, out, lead, src, has_src, K, da, coupled)




@njit(**_opts)
def step_uniform(seg, spat, sper, roff, indptr, indices, u, out, lead, src, K, da, fptr, fidx, fdat):
    """Barycentre and Poisson rules without fracture: the mean of the votes,
    plus the source term `src` (2, n_body) of literal votes (a (2, 0) array
    when anchored), then y += K da x (K = 0: barycentre). Segments
    (`find_runs`) in parallel: runs on their degree's run kernel, the
    other rows on the CSR path."""
    nb = indptr.shape[0] - 1
    ns = seg.shape[0] - 1
    nw = _spans(ns)
    for w in prange(nw):
        _uniform_segments(w * ns // nw, (w + 1) * ns // nw, seg, spat, sper, roff, indptr, indices, u, out, lead, src, K,
                          da)
    _frame_pass(nb, out, fptr, fidx, fdat)
