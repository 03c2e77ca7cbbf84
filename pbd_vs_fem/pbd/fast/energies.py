"""Pseudo-energy kernels (numba): PE1 of positions, PE2 and its maximum
between two steps, and the bound of the bond lengths the fracture kernel
reads."""

from __future__ import annotations

import math

from numba import njit, prange

from .rows import _opts



@njit(**_opts)
def bond_l1_bound(indptr, indices, ref):
    """max over bonds of |x0_k - x0_j| + |y0_k - y0_j| (`ref` (N, 2))."""
    m = 0.0
    for j in prange(indptr.shape[0] - 1):
        for q in range(indptr[j], indptr[j + 1]):
            k = indices[q]
            m = max(m, abs(ref[k, 0] - ref[j, 0]) + abs(ref[k, 1] - ref[j, 1]))
    return m


@njit(**_opts)
def pe1(indptr, indices, x, ref, broken, out):
    """PE1 (written into `out` (N,)): per body site the sum over intact
    bonds of (|x_k - x_j| - |x0_k - x0_j|)^2; `x` (N, 2) positions, `ref`
    (N, 2) the reference ones; frame sites get 0. `broken` may be a (0,)
    array (no fracture)."""
    nb = indptr.shape[0] - 1
    has_broken = broken.shape[0] > 0
    for j in prange(out.shape[0]):
        if j >= nb:
            out[j] = 0.0
            continue
        acc = 0.0
        for q in range(indptr[j], indptr[j + 1]):
            if has_broken and broken[q]:
                r = 0.0
            else:
                k = indices[q]
                length = math.hypot(ref[k, 0] - ref[j, 0], ref[k, 1] - ref[j, 1])
                r = (math.hypot(x[k, 0] - x[j, 0], x[k, 1] - x[j, 1]) - length) ** 2
            acc += r
        out[j] = acc


@njit(**_opts)
def pe2(u_prev, u, out):
    """PE2 (written into `out` (N,)): |u_j(t) - u_j(t-1)| from (2, N)
    displacements."""
    for j in prange(u.shape[1]):
        out[j] = math.hypot(u[0, j] - u_prev[0, j], u[1, j] - u_prev[1, j])


@njit(**_opts)
def max_pe2(u_prev, u):
    """max_j |u_j(t) - u_j(t-1)| (the relaxation's stopping measure)."""
    m = 0.0
    for j in prange(u.shape[1]):
        dx = u[0, j] - u_prev[0, j]
        dy = u[1, j] - u_prev[1, j]
        m = max(m, dx * dx + dy * dy)
    return math.sqrt(m)
