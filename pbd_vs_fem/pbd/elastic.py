"""The `elastic` follower rule: the block-Jacobi step of the lattice's own
linear-elastic stiffness.

Construction (written down once):

1. **Triangulation of the reference body sites** (`triangulation`).
2. **P1 stiffness** (E = 1: the step and the fixed point do not depend on
   E) assembled on those weighted triangles, plane stress or plane strain
   with the rule's ν. Every triangle represents an affine field exactly, so
   the bulk (long-wave) tensor of the stencil is the isotropic tensor of
   (E = 1, ν) on every lattice: the second moments sum to the triangle areas.
   Only triangles of the body are assembled, so a free edge is
   traction-free by the natural boundary condition: the frame takes no part
   in the balance (it still follows its assigned body sites for drawing).
3. **Step.** With K_jj = D_j the 2x2 diagonal block of follower j and
   K_jk its off-diagonal blocks (k shares a triangle with j), follower j
   moves to the position that balances the elastic forces from its
   neighbours in the intermediate configuration,
   u_j <- u_j - omega D_j^-1 sum_k K_jk u_k   (k = j included),
   i.e. exactly  -D_j^-1 sum_{k != j} K_jk u_k  for omega = 1.
   The fixed point is K u = 0 at the followers: the P1 FEM solution on the
   lattice triangulation with the leaders as Dirichlet data.
4. **Fracture.** A stencil pair j-k that is a Lagrangian bond is broken when
   that bond is; a stencil pair that is no Lagrangian bond (the square
   cell's diagonals with k = 4) is broken once every triangle containing it
   has a broken Lagrangian edge (a crack has crossed it). In j's balance a
   broken neighbour k is replaced by its fictitious point
   x_j(t-1) + s (x0_k - x0_j), whose displacement is u_j(t-1) + (s-1) e_jk:
   weight on j's own block plus a source term.

Convergence: block Jacobi on the SPD matrix K_ff (followers) converges iff
2 D - K_ff is positive definite, i.e. lambda_max(D^-1 K_ff) < 2; the damped
step converges iff omega < 2 / lambda_max. `jacobi_spectrum` measures it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import fast
from .triangulation import Triangulation, triangulate


def lame(nu: float, plane: str) -> tuple[float, float]:
    """The 2D Lamé constants (lambda, mu) at E = 1: plane stress uses
    lambda* = E nu / (1 - nu^2), plane strain lambda = E nu / ((1 + nu)(1 - 2 nu))."""
    mu = 1.0 / (2.0 * (1.0 + nu))
    if plane == "stress":
        return nu / (1.0 - nu * nu), mu
    return nu / ((1.0 + nu) * (1.0 - 2.0 * nu)), mu


@dataclass(frozen=True, eq=False)
class Stiffness:
    """The P1 stiffness of the body in 2x2 blocks (E = 1).

    diag : (n_body, 2, 2) the blocks K_jj; rows, cols : (P,) the directed
    stencil pairs j -> k (j != k, both body sites), blocks (P, 2, 2) their
    K_jk; edge (P,) the undirected stencil edge of each pair; triangulation.
    """

    n_body: int
    diag: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    blocks: np.ndarray
    edge: np.ndarray
    n_edges: int
    triangulation: Triangulation

    def matrix(self) -> sp.csr_matrix:
        """K as a CSR (2 n_body, 2 n_body) on stacked [u_x; u_y]."""
        return stacked_csr(self.rows, self.cols, self.blocks, self.diag, self.n_body)


def stacked_csr(rows, cols, blocks, own, n_cols: int) -> sp.csr_matrix:
    """The CSR (2 n, 2 n_cols) on stacked [x; y] of the 2x2 blocks of
    pairs (rows, cols (P,), blocks (P, 2, 2); CSR order: rows ascending,
    columns ascending within a row, no pair j -> j) and each row's own
    block `own` (n, 2, 2) at column j. Row a n + j holds, columns
    ascending, entry (a, 0) of each block of block row j at its column k,
    then entry (a, 1) at n_cols + k; the own block sits between the
    columns below and above j. Every block is stored whole (explicit
    zeros too)."""
    n, P = len(own), len(rows)
    m = P + n  # blocks stored
    site = np.arange(n)
    start = np.zeros(n + 1, dtype=np.int64)  # the pairs of block row j: start[j]:start[j + 1]
    np.cumsum(np.bincount(rows, minlength=n), out=start[1:])
    first = start + np.arange(n + 1)  # the blocks stored before block row j
    # a block's place among the m: a pair follows the own blocks of the
    # rows before it, and its own row's where its column is above the row
    at = np.arange(P) + rows + (cols > rows)
    at_own = first[:-1] + np.bincount(rows[cols < rows], minlength=n)
    kind = np.int32 if max(4 * m, 2 * n_cols) < 2**31 else np.int64
    indices = np.empty(4 * m, dtype=kind)
    data = np.empty(4 * m)
    for e, j, col, blk in ((at, rows, cols, blocks), (at_own, site, site, own)):
        # block e of block row j: entry (0, 0) at slot first[j] + e of row
        # j (column k), entry (0, 1) at first[j + 1] + e (column n_cols + k);
        # entries (1, .) 2 m slots further, in row n + j
        lo, hi = e + first[j], e + first[j + 1]
        indices[lo] = col
        indices[hi] = col + n_cols
        for a in (0, 1):
            data[2 * m * a + lo] = blk[:, a, 0]
            data[2 * m * a + hi] = blk[:, a, 1]
    indices[2 * m:] = indices[: 2 * m]
    indptr = np.concatenate([2 * first, 2 * m + 2 * first[1:]]).astype(kind)
    A = sp.csr_matrix((data, indices, indptr), shape=(2 * n, 2 * n_cols))
    A.has_sorted_indices = True
    return A


def p1_gradients(p: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The P1 shape functions' reference gradients gx, gy (T, 3) of
    triangles t (T, 3) over sites p (n, 2), and twice their signed areas (T,)."""
    x, y = p[t, 0], p[t, 1]  # (T, 3)
    a2 = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    inv = _per_corner(1.0 / a2)
    nxt, prv = [1, 2, 0], [2, 0, 1]  # corner i's gradient: its opposite side turned
    gx = y[:, nxt] - y[:, prv]
    gx *= inv
    gy = x[:, prv] - x[:, nxt]
    gy *= inv
    return gx, gy, a2


def _per_corner(v: np.ndarray) -> np.ndarray:
    """A per-triangle value (T,) repeated on its three corners (T, 3): a
    whole array, so that products with (T, 3) arrays run as one flat loop
    rather than T broadcasts of three."""
    return np.repeat(v[:, None], 3, axis=1)


def _entries(c_axial, c_shear, c_cross, xa, ya, xb, yb):
    """The P1 blocks K_ab of corners a, b (gradients xa, ya and xb, yb)
    entry by entry (00, 01, 10, 11; one array alive at a time), from
    K_{ia,jb} = A (lam g_ia g_jb + mu (delta_ij g_a.g_b + g_ib g_ja)):
    c_axial = A (lam + 2 mu), c_shear = A mu, c_cross = A lam per triangle."""
    xx, yy = xa * xb, ya * yb
    out = c_axial * xx
    out += c_shear * yy
    yield out
    xy, yx = xa * yb, ya * xb
    out = c_cross * xy
    out += c_shear * yx
    yield out
    out = c_cross * yx
    out += c_shear * xy
    yield out
    out = c_axial * yy
    out += c_shear * xx
    yield out


#: The entries of a 2x2 block in `_entries` order.
_ENTRIES = ((0, 0), (0, 1), (1, 0), (1, 1))


def _numbered_edges(t: np.ndarray, nb: int) -> tuple[sp.csr_array, np.ndarray]:
    """The undirected edges of triangles t (T, 3) over nb sites, numbered
    in (lower, higher) site order: a CSR (nb, nb) holding at (lower,
    higher) the edge's number, and the edge (3 T,) of each triangle side
    (side i from corner i to corner i + 1, triangle by triangle)."""
    ta, tb = t, t[:, [1, 2, 0]]
    lo, hi = np.minimum(ta, tb).ravel(), np.maximum(ta, tb).ravel()
    # scipy's COO -> CSR sorts and merges the sides without a global sort
    G = sp.csr_array((np.ones(len(lo), dtype=np.int8), (lo, hi)), shape=(nb, nb))
    G.sum_duplicates()
    numbered = sp.csr_array((np.arange(G.nnz, dtype=float), G.indices, G.indptr), shape=(nb, nb))
    numbered.has_canonical_format = True
    return numbered, numbered[lo, hi].astype(np.int64)


def _pairs(numbered: sp.csr_array) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The directed stencil pairs of the edges of `_numbered_edges`: rows,
    cols (P = 2 E,) in CSR order (rows ascending, columns ascending within
    a row) and the edge of each pair (P,). Row r holds its pairs to lower
    sites, then those to higher ones."""
    nb, E = numbered.shape[0], numbered.nnz
    by_lower = numbered  # row lo: the edges to higher sites, ascending
    by_higher = numbered.tocsc()  # column hi: the edges to lower sites, ascending
    n_up, n_down = np.diff(by_lower.indptr), np.diff(by_higher.indptr)
    start = np.zeros(nb + 1, dtype=np.int64)
    np.cumsum(n_down + n_up, out=start[1:])
    rows = np.empty(2 * E, dtype=np.int64)
    cols = np.empty(2 * E, dtype=np.int64)
    edge = np.empty(2 * E, dtype=np.int64)
    for g, before in ((by_higher, np.zeros(nb, dtype=np.int64)), (by_lower, n_down)):
        r = np.repeat(np.arange(nb), np.diff(g.indptr))
        at = start[r] + before[r] + (np.arange(E) - g.indptr[r])
        rows[at], cols[at], edge[at] = r, g.indices, g.data.astype(np.int64)
    return rows, cols, edge


#: Triangles per chunk of `stiffness`'s element arithmetic.
_CHUNK = 1 << 15


#: Body sites from which `stiffness` assembles with the compiled passes of
#: `fast.elastic_assembly` (numba) instead of numpy. Measured
#: (`bench_elastic.py --setup`, square lattice, triangulation + stiffness +
#: step operator, best of 3, numpy and compiled in turn, load ~3 on 2 shared
#: cores): 1e5 sites numpy 0.34 s, compiled 0.16 s; 1e6 sites 5.8 s against
#: 1.9 s (the numpy path before this one: 1.4-2.5 s and 29.5 s). Below
#: this size numpy takes well under a second and a process that steps with
#: scipy need not import numba for it.
ASSEMBLY_MIN_SITES = 20_000


def stiffness(model, nu: float, plane: str, compiled: bool | None = None) -> Stiffness:
    """Assemble the rule's stiffness on `model`'s body: vectorised numpy,
    or (`compiled`; by default from `ASSEMBLY_MIN_SITES` body sites on)
    the compiled passes of `fast.elastic_assembly`, which give the same
    pairs, edges and blocks to rounding.

    Each undirected stencil edge sums the blocks of its triangles (in
    triangle order) from its lower to its higher site; the block the other
    way is its transpose, so K is symmetric to the bit. The edges are
    numbered in (lower, higher) site order, the pairs j -> k stored rows
    ascending, columns ascending within a row."""
    nb = model.n_body
    tr = triangulate(model)
    t, w = tr.triangles, tr.weights
    p = np.asarray(model.reference[:nb], dtype=float)
    lam, mu = lame(nu, plane)
    if compiled is None:
        compiled = nb >= ASSEMBLY_MIN_SITES and fast.available()
    if compiled:
        diag, rows, cols, blocks, edge, n_edges = fast.load_elastic_assembly().assemble(t, w, p, lam, mu, nb)
        return Stiffness(nb, diag, rows, cols, blocks, edge, n_edges, tr)
    # the triangles' sides: corners (a, b) = (0, 1), (1, 2), (2, 0)
    nxt = [1, 2, 0]
    numbered, side = _numbered_edges(t, nb)
    n_edges = numbered.nnz
    # per corner (T, 3): K_aa's entries 00, 01, 11, and the side's block
    # from its lower to its higher site, in chunks of triangles (the
    # temporaries stay small; only these seven arrays are whole)
    own = np.empty((3,) + t.shape)
    sides = np.empty((4,) + t.shape)
    for lo in range(0, len(t), _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        gx, gy, a2 = p1_gradients(p, t[sl])
        area = 0.5 * np.abs(a2) * w[sl]
        c = [_per_corner(area * k) for k in (lam + 2.0 * mu, mu, lam)]  # axial, shear, cross
        k = list(_entries(*c, gx, gy, gx, gy))
        own[0, sl], own[1, sl], own[2, sl] = k[0], k[1], k[3]  # K_aa is symmetric: 10 is 01
        forward = t[sl] < t[sl][:, nxt]  # corner a is the lower site
        k = list(_entries(*c, gx, gy, gx[:, nxt], gy[:, nxt]))
        for e, (ka, kb) in enumerate(zip(k, [k[0], k[2], k[1], k[3]])):
            sides[e, sl] = np.where(forward, ka, kb)
    # the sums run triangle by triangle ((T, 3) corner order)
    flat = t.ravel()
    diag = np.empty((nb, 2, 2))
    for (a, q), v in zip(((0, 0), (0, 1), (1, 1)), own):
        diag[:, a, q] = np.bincount(flat, v.ravel(), minlength=nb)
    diag[:, 1, 0] = diag[:, 0, 1]
    # each edge's block from its lower to its higher site; the other
    # direction is its transpose (K is symmetric)
    up = np.empty((n_edges, 2, 2))
    for (a, q), v in zip(_ENTRIES, sides):
        up[:, a, q] = np.bincount(side, v.ravel(), minlength=n_edges)
    rows, cols, edge = _pairs(numbered)
    blocks = up[edge]
    lower = rows > cols
    blocks[lower] = blocks[lower].transpose(0, 2, 1)
    return Stiffness(nb, diag, rows, cols, blocks, edge, n_edges, tr)


def _safe_inverse(D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of 2x2 blocks (n, 2, 2) and a mask of the invertible ones
    (a site in no triangle has a zero block)."""
    det = D[:, 0, 0] * D[:, 1, 1] - D[:, 0, 1] * D[:, 1, 0]
    scale = np.abs(D).max(axis=(1, 2))
    ok = det > 1e-12 * np.maximum(scale, 1e-300) ** 2
    inv = np.zeros_like(D)
    d = np.where(ok, det, 1.0)
    inv[:, 0, 0], inv[:, 1, 1] = D[:, 1, 1] / d, D[:, 0, 0] / d
    inv[:, 0, 1], inv[:, 1, 0] = -D[:, 0, 1] / d, -D[:, 1, 0] / d
    inv[~ok] = 0.0
    return inv, ok


def broken_edges(stiff: Stiffness, nbh, broken: np.ndarray) -> np.ndarray:
    """Broken state (n_edges,) of the stencil edges from the Lagrangian
    bonds' `broken` (nnz,) (see the module docstring, item 4)."""
    nb = stiff.n_body
    ekeys = np.unique(np.minimum(stiff.rows, stiff.cols) * nb + np.maximum(stiff.rows, stiff.cols))
    rows = np.asarray(nbh.rows, dtype=np.int64)
    cols = np.asarray(nbh.indices, dtype=np.int64)
    body = cols < nb
    bkey = np.minimum(rows[body], cols[body]) * nb + np.maximum(rows[body], cols[body])
    pos = np.minimum(np.searchsorted(ekeys, bkey), len(ekeys) - 1)
    hit = ekeys[pos] == bkey if len(ekeys) else np.zeros(len(bkey), bool)
    is_lag = np.zeros(stiff.n_edges, bool)
    is_lag[pos[hit]] = True
    lag_broken = np.zeros(stiff.n_edges, bool)
    lag_broken[pos[hit & broken[body]]] = True
    t = stiff.triangulation.triangles
    tk = [np.minimum(t[:, i], t[:, (i + 1) % 3]) * nb + np.maximum(t[:, i], t[:, (i + 1) % 3]) for i in range(3)]
    te = np.column_stack([np.searchsorted(ekeys, k) for k in tk])  # (T, 3) edge ids
    flagged = lag_broken[te].any(axis=1)
    n_in = np.bincount(te.ravel(), minlength=stiff.n_edges)
    n_flag = np.bincount(te.ravel(), np.repeat(flagged, 3).astype(float), minlength=stiff.n_edges)
    crossed = (n_in > 0) & (n_flag >= n_in)
    return np.where(is_lag, lag_broken, crossed)


def step_operator(
    stiff: Stiffness,
    n_sites: int,
    omega: float = 1.0,
    vector: np.ndarray | None = None,
    edge_broken: np.ndarray | None = None,
    s: float = 1.0,
    prescribed: np.ndarray | None = None,
    compiled: bool | None = None,
) -> tuple[sp.csr_matrix, np.ndarray | None]:
    """The step as ``(A, c)``: A CSR (2 n_body, 2 N) on stacked
    [u_x of all N sites; u_y of all N sites] gives the body sites' new
    [u_x; u_y] = A u + c.

    Block row j: (1 - omega) I - omega D_j^-1 sum_{broken k} K_jk on site
    j, -omega D_j^-1 K_jk on each intact neighbour k (frame columns are
    zero). `vector` (P, 2) the reference vectors x0_k - x0_j of the pairs
    (needed with broken pairs and s != 1). c is None when zero.
    A site whose block is singular (in no triangle) keeps its position.

    `prescribed` (n_body, 2) bool marks the components a leader prescribes;
    at a roller grip (one component prescribed) the free component solves
    its own scalar equation, u_c <- u_c - omega (K u)_jc / K_jc,jc, with the
    prescribed one held: the step's fixed point is then K u = 0 in every
    free component. In general the step is u <- u - omega P^-1 K u with
    P_j = D_j (both components free) or the free component's diagonal entry.

    `compiled` (by default from `ASSEMBLY_MIN_SITES` body sites on): the
    CSR arrays written directly by `fast.elastic_assembly` (the same matrix,
    entry for entry, to rounding) instead of through COO.
    """
    nb = stiff.n_body
    Dinv, ok = _safe_inverse(stiff.diag)
    if prescribed is not None:
        one = prescribed.sum(axis=1) == 1
        for c in (0, 1):
            sel = one & ~prescribed[:, c]
            Dinv[sel] = 0.0
            Dinv[sel, c, c] = 1.0 / stiff.diag[sel, c, c]
    brk = np.zeros(len(stiff.rows), bool) if edge_broken is None else edge_broken[stiff.edge]
    if brk.any() and s != 1.0 and vector is None:
        raise ValueError("internal: broken pairs with s != 1 need the pair vectors")
    if compiled is None:
        compiled = nb >= ASSEMBLY_MIN_SITES and fast.available()
    if compiled:
        with_src = bool(brk.any()) and s != 1.0
        indptr, indices, data, c = fast.load_elastic_assembly().step_arrays(
            stiff, n_sites, Dinv, ok, brk, omega, vector if with_src else None, s)
        A = sp.csr_matrix((data, indices, indptr), shape=(2 * nb, 2 * n_sites))
        A.has_sorted_indices = True
        return A, (c if with_src else None)
    M = _products(Dinv[stiff.rows], stiff.blocks)  # P_j^-1 K_jk
    intact = ~brk
    diag = np.eye(2)[None] - omega * _products(Dinv, stiff.diag)
    diag[~ok] = np.eye(2)
    src = None
    if brk.any():
        for a in (0, 1):
            for q in (0, 1):
                diag[:, a, q] -= omega * np.bincount(stiff.rows[brk], M[brk, a, q], minlength=nb)
        if s != 1.0:
            f = (s - 1.0) * np.einsum("pab,pb->pa", M[brk], vector[brk])
            src = np.concatenate([-omega * np.bincount(stiff.rows[brk], f[:, a], minlength=nb) for a in (0, 1)])
    if brk.any():
        keep = np.flatnonzero(intact)
        return stacked_csr(stiff.rows[keep], stiff.cols[keep], -omega * M[keep], diag, n_sites), src
    M *= -omega
    return stacked_csr(stiff.rows, stiff.cols, M, diag, n_sites), src


def _products(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The 2x2 products A @ B of blocks (n, 2, 2), entry by entry."""
    out = np.empty(np.broadcast_shapes(A.shape, B.shape))
    for a in (0, 1):
        for c in (0, 1):
            out[:, a, c] = A[:, a, 0] * B[:, 0, c] + A[:, a, 1] * B[:, 1, c]
    return out


def jacobi_spectrum(stiff: Stiffness, followers: np.ndarray) -> tuple[float, float]:
    """(lambda_min, lambda_max) of D^-1 K restricted to the followers.

    Block Jacobi converges iff lambda_max < 2; the step damped by omega
    iff omega < 2 / lambda_max; its spectral radius is
    max(|1 - omega lambda_min|, |1 - omega lambda_max|). Computed as the
    generalised eigenproblem K_ff v = lambda D_ff v (dense below 3000
    unknowns, else Lanczos)."""
    nb = stiff.n_body
    f = np.asarray(followers, dtype=np.int64)
    dof = np.concatenate([f, f + nb])
    K = stiff.matrix()[dof][:, dof]
    Dfull = sp.bsr_matrix((stiff.diag[f], np.arange(len(f)), np.arange(len(f) + 1)), shape=(2 * len(f),) * 2)
    # reorder the block-diagonal D from interleaved to stacked layout
    perm = np.concatenate([2 * np.arange(len(f)), 2 * np.arange(len(f)) + 1])
    D = Dfull.tocsr()[perm][:, perm]
    if len(dof) <= 3000:
        ev = sla.eigh(K.toarray(), D.toarray(), eigvals_only=True)
        return float(ev[0]), float(ev[-1])
    hi = spla.eigsh(K, k=1, M=D.tocsc(), which="LA", return_eigenvectors=False)[0]
    lo = spla.eigsh(K.tocsc(), k=1, M=D.tocsc(), sigma=0.0, which="LM", return_eigenvectors=False)[0]
    return float(lo), float(hi)
