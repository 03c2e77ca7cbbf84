"""The neo-Hookean elastic rule's follower step, compiled (numba).

`elastic_neohookean.balance` site by site: each free site's damped 2x2
Newton on the energy of its own triangles, its line search keeping J > 0
and decreasing the energy, with the same terms (`site_terms`' closed
form), the same sums in the same order (the site's incidences in triangle
order) and the same acceptance test. The plane-stress stretch is solved
per incidence to the same tolerance as `out_of_plane_stretch` (which stops
when all its elements have converged), so the two agree to rounding, not
to the bit; the tests compare them.

numba is imported here; `elastic_neohookean.Stepper` loads this module
with the step kernels (`fast.load_kernels().neohookean_step`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


@njit(cache=True, nogil=True)
def _stretch(lnJ2, lam, mu):
    """ln l3 of the plane-stress stretch (`out_of_plane_stretch`, one value)."""
    s = -lam * lnJ2 / (2 * mu + lam)
    for _ in range(60):
        g = mu * math.expm1(2 * s) + lam * (lnJ2 + s)
        ds = -g / (2 * mu * math.exp(2 * s) + lam)
        s = s + min(max(ds, -1.0), 1.0)
        if abs(ds) < 1e-15 * (1 + abs(s)):
            break
    return s


@njit(cache=True, nogil=True)
def _site_sums(lam, mu, condense, H, ti, G, vol, a, b, x0, x1, tangent):
    """The energy, force and (`tangent`) 2x2 stiffness of a site's
    incidences a:b with the site moved by (x0, x1) (`site_terms`, summed),
    and whether a triangle of it is inverted (J <= 0)."""
    E = g0 = g1 = k00 = k01 = k11 = 0.0
    for q in range(a, b):
        t = ti[q]
        G0 = G[q, 0]
        G1 = G[q, 1]
        h00 = H[0, 0, t] + x0 * G0
        h01 = H[0, 1, t] + x0 * G1
        h10 = H[1, 0, t] + x1 * G0
        h11 = H[1, 1, t] + x1 * G1
        if (1.0 + h00) * (1.0 + h11) - h01 * h10 <= 0:
            return E, g0, g1, k00, k01, k11, True
        v = vol[q]
        j = h00 + h11 + (h00 * h11 - h01 * h10)
        J2 = 1.0 + j
        lnJ2 = math.log1p(j)
        s = _stretch(lnJ2, lam, mu) if condense else 0.0
        lnJ = lnJ2 + s
        trC3 = 2.0 * (h00 + h11) + (h00 * h00 + h01 * h01 + h10 * h10 + h11 * h11) + math.expm1(2.0 * s)
        E += v * (0.5 * mu * trC3 - mu * lnJ + 0.5 * lam * lnJ * lnJ)
        c0 = h11 * G0 - h10 * G1
        c1 = h00 * G1 - h01 * G0
        f0 = (G0 + c0) / J2
        f1 = (G1 + c1) / J2
        d0 = (j * G0 + J2 * (h00 * G0 + h01 * G1) - c0) / J2
        d1 = (j * G1 + J2 * (h10 * G0 + h11 * G1) - c1) / J2
        g0 += v * (mu * d0 + lam * lnJ * f0)
        g1 += v * (mu * d1 + lam * lnJ * f1)
        if tangent:
            beta = lam + mu - lam * lnJ
            if condense:
                l3 = math.exp(s)
                beta = beta - (lam / l3) ** 2 / (2.0 * mu + lam / l3**2)
            iso = mu * (G0 * G0 + G1 * G1)
            k00 += v * (iso + beta * f0 * f0)
            k01 += v * (beta * f0 * f1)
            k11 += v * (iso + beta * f1 * f1)
    return E, g0, g1, k00, k01, k11, False


@njit(parallel=True, cache=True, nogil=True)
def balance(lam, mu, condense, H, ti, G, vol, iptr, free, slack, newton_steps, halvings):
    """Each free site's move (n_body, 2): H (2, 2, T) the triangles'
    displacement gradients; the incidences grouped by site (site j's are
    iptr[j]:iptr[j + 1], in triangle order), ti their triangle, G (M, 2)
    the site's shape-function gradient, vol (M,) the weighted area; free
    (n_body, 2); slack (n_body,) the energy rounding allowance."""
    nb = iptr.shape[0] - 1
    dx = np.zeros((nb, 2))
    for j in prange(nb):
        f0 = free[j, 0]
        f1 = free[j, 1]
        if not (f0 or f1):
            continue
        a = iptr[j]
        b = iptr[j + 1]
        x0 = 0.0
        x1 = 0.0
        E, g0, g1, k00, k01, k11, _ = _site_sums(lam, mu, condense, H, ti, G, vol, a, b, x0, x1, True)
        for it in range(newton_steps):
            last = it == newton_steps - 1
            gs0 = g0 if f0 else 0.0
            gs1 = g1 if f1 else 0.0
            # a prescribed component: its row and column are the identity's
            K00 = k00 if f0 else 1.0
            K11 = k11 if f1 else 1.0
            K01 = k01 if (f0 and f1) else 0.0
            det = K00 * K11 - K01 * K01
            if det > 0 and K00 > 0:
                d0 = -(K11 * gs0 - K01 * gs1) / det
                d1 = -(K00 * gs1 - K01 * gs0) / det
            else:
                scale = max(max(max(abs(K00), abs(K11)), abs(K01)), 1e-300)
                d0 = -gs0 / scale
                d1 = -gs1 / scale
            if not f0:
                d0 = 0.0
            if not f1:
                d1 = 0.0
            if max(abs(d0), abs(d1)) == 0:
                break
            slope = gs0 * d0 + gs1 * d1
            alpha = 1.0
            for _ in range(halvings):
                t0 = x0 + alpha * d0
                t1 = x1 + alpha * d1
                Et, gt0, gt1, kt00, kt01, kt11, inverted = _site_sums(
                    lam, mu, condense, H, ti, G, vol, a, b, t0, t1, not last)
                if not inverted and Et <= E + 1e-4 * alpha * slope + slack[j]:
                    x0 = t0
                    x1 = t1
                    E, g0, g1 = Et, gt0, gt1
                    if not last:
                        k00, k01, k11 = kt00, kt01, kt11
                    break
                alpha *= 0.5
        dx[j, 0] = x0
        dx[j, 1] = x1
    return dx
