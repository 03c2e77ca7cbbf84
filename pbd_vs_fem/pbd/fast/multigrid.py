"""Aggregation multigrid for the fixed point of a linear vote rule.

The vote-count-scaled fixed-point system of a first-shell neighbourhood
is a graph Laplacian with the leaders eliminated: symmetric, an M-matrix
(non-positive off-diagonals, weakly diagonally dominant rows, strictly
where a row sees a leader). This module solves it, several right-hand
sides at once, by conjugate gradients preconditioned with an aggregation
multigrid in the manner of Notay's AGMG:

- aggregates: two passes of pairwise matching (each site paired with its
  strongest unmatched neighbour, natural order), so about four sites per
  aggregate; on a square lattice the 2 x 2 blocks of sites;
- prolongation piecewise constant: the coarse matrix is the sum of the
  fine entries between two aggregates (no triple product), computed in one
  pass over the fine matrix;
- the K-cycle on every other level (`KCYCLE`): the coarse problem there is
  solved by two flexible-CG iterations preconditioned by the next level,
  on the others by one with its optimal step, which makes the iteration
  count independent of the size where a plain V-cycle of
  piecewise-constant aggregation is not; one forward Gauss-Seidel sweep
  before the coarse correction, one backward after (a symmetric
  preconditioner);
- the coarsest level (at most `MAX_COARSE` unknowns) factorised by SuperLU.

Every kernel works on (n, k) arrays, k = 1 or 2 (x and y of one load level
read the matrix once). The sweeps carry the rest of the cycle along (the
residual's restriction in the forward sweep; in the backward one the
coarse correction, scaled there by the coarse level's step, the product
A x and the dots x.r, x.Ax and x.e that the K-cycle and FCG need), so the
matrix is read twice per visit of a level, and CG needs no product and
no dot pass of its own: its update of p, A p, x and r is one pass.

The numbers and the settings that lost are in the comment beside
`amg.solver`; benchmarks/bench_equilibrium.py measures it.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

from .aggregation import galerkin, pair_match, split
from .system import fixed_point_rows, is_symmetric  # noqa: F401  (the system the multigrid solves)

_opts = dict(cache=True, nogil=True)

#: The coarsest level has at most this many unknowns (SuperLU there).
MAX_COARSE = 1500
#: The levels whose coarse problem gets two flexible-CG iterations (the
#: K-cycle); the others one, a V-cycle with the coarse correction scaled
#: by its optimal step.
KCYCLE = frozenset((1, 3, 5, 7, 9, 11, 13, 15))


# The cycle's kernels take (n, k) arrays with k = 1 or 2 (two scalar
# accumulators: a loop over k with the sums in an array measured 2-4x
# slower); `AggregationAMG.solve` feeds wider blocks two columns at a time.
# The matrix is held as its strictly lower part L, strictly upper part U,
# its diagonal d and 1 / d: the forward sweep reads L only. Index arrays
# are read as unsigned views (`_unsigned`), which spares numba the
# negative-index wraparound on every gather: with that and the stored
# inverse diagonal the finest level's sweeps on the 1e6-site square took
# 6.7 + 12.8 ms against 10.9 + 18.3 ms. A level whose off-diagonals are all
# one value (`_Level.unit`: the finest of a vote-scaled lattice, -1) is swept
# without reading them: the same x to the bit, the 4e6-site solve 0.94x.

def _unsigned(a: np.ndarray) -> np.ndarray:
    """Index array `a` (int32, no negative entry) seen as uint32 (a view)."""
    return np.ascontiguousarray(a, dtype=np.int32).view(np.uint32)


@njit(**_opts)
def _forward_restrict(lptr, lidx, lval, dinv, agg, b, x, rc, unit, cval):
    """x = one forward Gauss-Seidel sweep from zero on A x = b, and
    rc = P^T (b - A x), in one pass over L (A symmetric; `unit`: every
    off-diagonal is cval, and the values are not read). After the sweep row i's residual is
    -sum_{j>i} a_ij x_j: each x_i, once set, is taken off the residuals of
    the rows before it that it touches (a_ji = a_ij)."""
    n, k = b.shape
    rc[:] = 0.0
    if k == 1:
        for i in range(n):
            s = b[i, 0]
            for p in range(lptr[i], lptr[i + 1]):
                s -= (cval if unit else lval[p]) * x[lidx[p], 0]
            xi = s * dinv[i]
            x[i, 0] = xi
            for p in range(lptr[i], lptr[i + 1]):
                rc[agg[lidx[p]], 0] -= (cval if unit else lval[p]) * xi
    else:
        for i in range(n):
            s0 = b[i, 0]
            s1 = b[i, 1]
            for p in range(lptr[i], lptr[i + 1]):
                j = lidx[p]
                a = cval if unit else lval[p]
                s0 -= a * x[j, 0]
                s1 -= a * x[j, 1]
            x0 = s0 * dinv[i]
            x1 = s1 * dinv[i]
            x[i, 0] = x0
            x[i, 1] = x1
            for p in range(lptr[i], lptr[i + 1]):
                I = agg[lidx[p]]
                a = cval if unit else lval[p]
                rc[I, 0] -= a * x0
                rc[I, 1] -= a * x1


@njit(**_opts)
def _backward_product(lptr, lidx, lval, uptr, uidx, uval, dinv, agg, ec, es, b, x, w, e, dots, unit, cval):
    """x += P (es ec) (the coarse correction ec scaled per column by es
    (k,): the step of a level without the K-cycle is not applied apart),
    then one backward Gauss-Seidel sweep on A x = b, and w = A x after it, in one pass (A symmetric): the correction is
    added to each x_j as it is read, and row i's residual after the sweep
    is -sum_{j<i} a_ij dx_j, dx_j the sweep's change of x_j, handed to the
    rows after j (U's row j) as soon as it is known.

    dots[0] = x.b, dots[1] = x.w and, where e has n rows,
    dots[2] = x.e (rows: the three dots; columns: k), with x the final x:
    x_i is final when row i is swept, and x.w = x.b + sum_j dx_j u_j,
    u_j = sum_{i>j} a_ji x_i the U part row j reads (all final by then)."""
    n, k = b.shape
    has_e = e.shape[0] == n
    if k == 1:
        g0 = es[0]
        xb0 = 0.0
        du0 = 0.0
        xe0 = 0.0
        for i in range(n - 1, -1, -1):
            I = agg[i]
            bi = b[i, 0]
            s = bi
            for p in range(lptr[i], lptr[i + 1]):
                j = lidx[p]
                J = agg[j]
                s -= (cval if unit else lval[p]) * (x[j, 0] + g0 * ec[J, 0])
            u = 0.0
            for p in range(uptr[i], uptr[i + 1]):
                u += (cval if unit else uval[p]) * x[uidx[p], 0]
            xi = (s - u) * dinv[i]
            dx = xi - (x[i, 0] + g0 * ec[I, 0])
            x[i, 0] = xi
            w[i, 0] = bi
            for p in range(uptr[i], uptr[i + 1]):
                w[uidx[p], 0] += (cval if unit else uval[p]) * dx
            xb0 += xi * bi
            du0 += dx * u
            if has_e:
                xe0 += xi * e[i, 0]
        dots[0, 0] = xb0
        dots[1, 0] = xb0 + du0
        dots[2, 0] = xe0
    else:
        g0 = es[0]
        g1 = es[1]
        xb0 = 0.0
        xb1 = 0.0
        du0 = 0.0
        du1 = 0.0
        xe0 = 0.0
        xe1 = 0.0
        for i in range(n - 1, -1, -1):
            I = agg[i]
            b0 = b[i, 0]
            b1 = b[i, 1]
            s0 = b0
            s1 = b1
            for p in range(lptr[i], lptr[i + 1]):
                j = lidx[p]
                J = agg[j]
                a = cval if unit else lval[p]
                s0 -= a * (x[j, 0] + g0 * ec[J, 0])
                s1 -= a * (x[j, 1] + g1 * ec[J, 1])
            u0 = 0.0
            u1 = 0.0
            for p in range(uptr[i], uptr[i + 1]):
                j = uidx[p]
                a = cval if unit else uval[p]
                u0 += a * x[j, 0]
                u1 += a * x[j, 1]
            x0 = (s0 - u0) * dinv[i]
            x1 = (s1 - u1) * dinv[i]
            d0 = x0 - (x[i, 0] + g0 * ec[I, 0])
            d1 = x1 - (x[i, 1] + g1 * ec[I, 1])
            x[i, 0] = x0
            x[i, 1] = x1
            w[i, 0] = b0
            w[i, 1] = b1
            for p in range(uptr[i], uptr[i + 1]):
                j = uidx[p]
                a = cval if unit else uval[p]
                w[j, 0] += a * d0
                w[j, 1] += a * d1
            xb0 += x0 * b0
            xb1 += x1 * b1
            du0 += d0 * u0
            du1 += d1 * u1
            if has_e:
                xe0 += x0 * e[i, 0]
                xe1 += x1 * e[i, 1]
        dots[0, 0] = xb0
        dots[0, 1] = xb1
        dots[1, 0] = xb0 + du0
        dots[1, 1] = xb1 + du1
        dots[2, 0] = xe0
        dots[2, 1] = xe1


# The vector kernels run over rows, the columns inside (one pass over each
# array; column by column read every array twice for k = 2).

@njit(fastmath=True, **_opts)
def _fcg_step(z, az, p, w, x, r, beta, alpha, rr):
    """p = z + beta p, w = az + beta w (= A p), x += alpha p, r -= alpha w;
    rr = |r|^2 per column: one pass (alpha from dots known before it)."""
    n, k = z.shape
    b0 = beta[0]
    b1 = beta[k - 1]
    a0 = alpha[0]
    a1 = alpha[k - 1]
    s0 = 0.0
    s1 = 0.0
    for i in range(n):
        p0 = z[i, 0] + b0 * p[i, 0]
        w0 = az[i, 0] + b0 * w[i, 0]
        p[i, 0] = p0
        w[i, 0] = w0
        x[i, 0] += a0 * p0
        r0 = r[i, 0] - a0 * w0
        r[i, 0] = r0
        s0 += r0 * r0
        if k == 2:
            p1 = z[i, 1] + b1 * p[i, 1]
            w1 = az[i, 1] + b1 * w[i, 1]
            p[i, 1] = p1
            w[i, 1] = w1
            x[i, 1] += a1 * p1
            r1 = r[i, 1] - a1 * w1
            r[i, 1] = r1
            s1 += r1 * r1
    rr[0] = s0
    if k == 2:
        rr[1] = s1


@njit(fastmath=True, **_opts)
def _residual(lptr, lidx, lval, uptr, uidx, uval, diag, b, x, r):
    """r = b - A x (k = 1 or 2; x and y in one pass over the matrix)."""
    n, k = b.shape
    if k == 1:
        for i in range(n):
            s = b[i, 0] - diag[i] * x[i, 0]
            for p in range(lptr[i], lptr[i + 1]):
                s -= lval[p] * x[lidx[p], 0]
            for p in range(uptr[i], uptr[i + 1]):
                s -= uval[p] * x[uidx[p], 0]
            r[i, 0] = s
    else:
        for i in range(n):
            s0 = b[i, 0] - diag[i] * x[i, 0]
            s1 = b[i, 1] - diag[i] * x[i, 1]
            for p in range(lptr[i], lptr[i + 1]):
                j = lidx[p]
                s0 -= lval[p] * x[j, 0]
                s1 -= lval[p] * x[j, 1]
            for p in range(uptr[i], uptr[i + 1]):
                j = uidx[p]
                s0 -= uval[p] * x[j, 0]
                s1 -= uval[p] * x[j, 1]
            r[i, 0] = s0
            r[i, 1] = s1


@njit(fastmath=True, **_opts)
def _dot(a, b, out):
    n, k = a.shape
    d0 = 0.0
    d1 = 0.0
    if k == 1:
        for i in range(n):
            d0 += a[i, 0] * b[i, 0]
        out[0] = d0
    else:
        for i in range(n):
            d0 += a[i, 0] * b[i, 0]
            d1 += a[i, 1] * b[i, 1]
        out[0] = d0
        out[1] = d1


@njit(**_opts)
def _axpy_into(r, c1, w, out):
    """out = r - c1 w (per column)."""
    n, k = r.shape
    for i in range(n):
        for c in range(k):
            out[i, c] = r[i, c] - c1[c] * w[i, c]


@njit(**_opts)
def _combine(v, d, a, b, out):
    """out = a v + b d (per column)."""
    n, k = v.shape
    for i in range(n):
        for c in range(k):
            out[i, c] = a[c] * v[i, c] + b[c] * d[i, c]


@njit(fastmath=True, **_opts)
def _project(B, cols, VT, SVT, k, rtol, X):
    """The Galerkin starts of the columns `cols` of B (n, m) on the basis
    VT[:k] (rows S-orthonormal, SVT = (S V)^T): coef (len(cols), k); a
    column whose residual b - S V coef is at most rtol |b| is written to X
    (its start is its solution) and marked in the returned mask. Three
    passes over B's rows, no (n, m) temporary."""
    n = B.shape[0]
    q = cols.shape[0]
    coef = np.zeros((q, k))
    nb = np.zeros(q)
    for i in range(n):
        for a in range(q):
            v = B[i, cols[a]]
            nb[a] += v * v
            for j in range(k):
                coef[a, j] += VT[j, i] * v
    rr = np.zeros(q)
    for i in range(n):
        for a in range(q):
            s = B[i, cols[a]]
            for j in range(k):
                s -= coef[a, j] * SVT[j, i]
            rr[a] += s * s
    ok = np.sqrt(rr) <= rtol * np.sqrt(nb)
    for i in range(n):
        for a in range(q):
            if ok[a]:
                s = 0.0
                for j in range(k):
                    s += coef[a, j] * VT[j, i]
                X[i, cols[a]] = s
    return ok, coef


class _Level:
    """One level: L, U, d of its matrix (`aggregation.split`), its size, and the map
    of its sites to the next level's aggregates; `K` the same arrays as
    the kernels read them (unsigned indices, 1 / d appended), `unit`
    whether every off-diagonal equals `cval`, `work` the cycle's buffers
    per column count (allocated once)."""

    __slots__ = ("L", "K", "n", "agg", "uagg", "nnz", "work", "unit", "cval")

    def __init__(self, A: sp.csr_matrix):
        self.L = split(_unsigned(A.indptr), _unsigned(A.indices), A.data)
        lptr, lidx, lval, uptr, uidx, uval, diag = self.L
        self.K = (_unsigned(lptr), _unsigned(lidx), lval, _unsigned(uptr), _unsigned(uidx), uval, diag, 1.0 / diag)
        self.n = A.shape[0]
        self.nnz = A.nnz
        off = np.concatenate([lval[:1], uval[:1]])
        self.cval = float(off[0]) if len(off) else 0.0
        self.unit = bool(len(off)) and bool((lval == self.cval).all() and (uval == self.cval).all())
        self.agg = self.uagg = None
        self.work = {}

    def buffers(self, k: int, nc: int, inner: bool = False):
        """The level's buffers for k columns (allocated once): the
        restricted residual (nc rows) and the sweep's dots; with `inner`,
        those of the K-cycle on this level: two (x, A x) pairs (its two
        inner iterations), its second right-hand side and its combined
        correction."""
        key = (k, inner)
        if key not in self.work:
            e = lambda m: np.empty((m, k))
            self.work[key] = tuple(e(self.n) for _ in range(6)) if inner else (e(nc), np.empty((3, k)))
        return self.work[key]


_NONE = np.empty((0, 2))


class AggregationAMG:
    """The aggregation hierarchy of an SPD M-matrix A (CSR) and its
    preconditioned CG solve; build once, solve any number of right-hand
    sides (`solve`).

    Attributes
    ----------
    levels : the matrices, finest first
    operator_complexity : total nonzeros over the finest's
    """

    def __init__(self, A: sp.csr_matrix, max_coarse: int = MAX_COARSE, kcycle=KCYCLE):
        self.kcycle = kcycle
        A = sp.csr_matrix(A)
        n = A.shape[0]
        self.levels = [_Level(A)]
        lev = self.levels[0]
        while lev.n > max_coarse:
            a1 = np.empty(lev.n, np.int32)
            ap, ai = _unsigned(A.indptr), _unsigned(A.indices)
            n1 = pair_match(ap, ai, A.data, a1)
            p1, i1, v1 = galerkin(ap, ai, A.data, _unsigned(a1), n1)
            p1, i1 = _unsigned(p1), _unsigned(i1)
            a2 = np.empty(n1, np.int32)
            n2 = pair_match(p1, i1, v1, a2)
            if n2 > 0.6 * lev.n:  # coarsening stalled (no strong connections left)
                break
            pc, ic, vc = galerkin(p1, i1, v1, _unsigned(a2), n2)
            lev.agg = a2[a1]
            lev.uagg = _unsigned(lev.agg)
            A = sp.csr_matrix((vc, ic, pc), shape=(n2, n2))
            lev = _Level(A)
            self.levels.append(lev)
        self._coarse = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A")
        self.operator_complexity = sum(L.nnz for L in self.levels) / max(self.levels[0].nnz, 1)
        self.n = n

    # --- the preconditioner
    def _cycle(self, l, r, x, w, e=_NONE) -> np.ndarray:
        """x = an approximate A_l^{-1} r, w = A_l x (r, x, w (n_l, k)).
        Returns the dots (3, k): x.r, x.w and x.e (e (n_l, k), or empty:
        zeros)."""
        L = self.levels[l]
        k = r.shape[1]
        if l == len(self.levels) - 1:  # a one-level hierarchy: exact
            x[:] = self._coarse.solve(r).reshape(r.shape)
            w[:] = r
            xr = (x * r).sum(axis=0)
            return np.array([xr, xr, (x * e).sum(axis=0) if len(e) else np.zeros(k)])
        rc, dots = L.buffers(k, self.levels[l + 1].n)
        lptr, lidx, lval, uptr, uidx, uval, diag, dinv = L.K
        _forward_restrict(lptr, lidx, lval, dinv, L.uagg, r, x, rc, L.unit, L.cval)
        ec, es = self._coarse_solve(l + 1, rc)
        _backward_product(lptr, lidx, lval, uptr, uidx, uval, dinv, L.uagg, ec, es, r, x, w, e, dots, L.unit, L.cval)
        return dots

    def _coarse_solve(self, l: int, r: np.ndarray):
        """The K-cycle on level l: (c, s), the correction s c (s (k,) per
        column): two flexible-CG iterations (one where l is not in `kcycle`,
        its step then the scale s), preconditioned by `_cycle(l)`; exact on
        the coarsest."""
        k = r.shape[1]
        if l == len(self.levels) - 1:
            return self._coarse.solve(r).reshape(r.shape), np.ones(k)
        L = self.levels[l]
        v, w, d, wd, r1, out = L.buffers(k, 0, inner=True)
        vr, vw, _ = self._cycle(l, r, v, w)
        rho1 = np.where(vw > 0, vw, 1.0)
        c1 = vr / rho1
        if l not in self.kcycle:
            return v, c1
        _axpy_into(r, c1, w, r1)
        dr1, dwd, gamma = self._cycle(l, r1, d, wd, w)
        rho2 = dwd - gamma * gamma / rho1
        rho2 = np.where(rho2 > 0, rho2, 1.0)
        a2 = dr1 / rho2
        _combine(v, d, c1 - gamma * a2 / rho1, a2, out)
        return out, np.ones(k)

    # --- the solve
    def solve(self, b: np.ndarray, x0: np.ndarray | None = None, rtol: float = 1e-12, maxiter: int = 100):
        """Flexible CG on A x = b, b (n,) or (n, k), until every column's
        residual is at most rtol times its right-hand side's norm.

        Returns (x, iterations, relative residuals (k,))."""
        one = b.ndim == 1
        B = np.ascontiguousarray(b, dtype=float).reshape(self.n, -1)
        X = np.zeros(B.shape) if x0 is None else np.array(x0, dtype=float).reshape(B.shape)
        if B.shape[1] <= 2:  # no column copies
            its, res = self._fcg(B, X, rtol, maxiter)
            return (X[:, 0] if one else X), its, res
        its, res = 0, np.empty(B.shape[1])
        for c in range(0, B.shape[1], 2):
            sl = slice(c, c + 2)
            Xc = np.ascontiguousarray(X[:, sl])
            i, res[sl] = self._fcg(np.ascontiguousarray(B[:, sl]), Xc, rtol, maxiter)
            X[:, sl] = Xc
            its = max(its, i)
        return (X[:, 0] if one else X), its, res

    def _fcg(self, B, X, rtol, maxiter):
        """Flexible CG (one direction kept) preconditioned by `_cycle(0)`.
        The cycle's backward sweep hands back z.r, z.Az and z.w_old, from
        which the new direction's dots follow without a pass of their own:
        p.Ap = z.Az + 2 beta z.w_old + beta^2 p_old.Ap_old (A symmetric:
        p_old.Az = z.w_old) and p.r = z.r (the last step left r orthogonal
        to p_old); then one pass moves p, w, x and r."""
        L = self.levels[0]
        k = B.shape[1]
        R = np.empty_like(B)
        _residual(*L.K[:7], B, X, R)
        nb, rr = np.empty(k), np.empty(k)
        _dot(B, B, nb)
        _dot(R, R, rr)
        nb = np.sqrt(nb)
        nb = np.where(nb > 0, nb, 1.0)
        it = 0
        Z, AZ = np.empty_like(B), np.empty_like(B)
        P, W = np.zeros(B.shape), np.zeros(B.shape)
        fresh = True  # R is the true residual (not the recurrence's)
        first = True
        pw = np.ones(k)
        # a singular system diverges: the caller sees its residual
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            while it < maxiter:
                if (np.sqrt(rr) <= rtol * nb).all():
                    if fresh:
                        break
                    # the recurrence's residual: confirm with the true one
                    _residual(*L.K[:7], B, X, R)
                    _dot(R, R, rr)
                    if (np.sqrt(rr) <= rtol * nb).all():
                        break
                    first = True
                zr, zaz, zw = self._cycle(0, R, Z, AZ, _NONE if first else W)
                if first:
                    beta, pw = np.zeros(k), zaz
                else:
                    beta = -zw / pw
                    pw = zaz + beta * (2.0 * zw + beta * pw)
                pw = np.where(pw > 0, pw, 1.0)
                done = np.sqrt(rr) <= rtol * nb
                alpha = np.where(done, 0.0, zr / pw)
                if not (np.isfinite(alpha).all() and np.isfinite(beta).all()):
                    break
                _fcg_step(Z, AZ, P, W, X, R, beta, alpha, rr)
                fresh = first = False
                it += 1
        return it, np.sqrt(rr) / nb
