"""The `elastic` follower rule on the compressible neo-Hookean energy
(``[rule] name = "elastic"``, ``model = "neo-hookean"``).

The same weighted P1 triangles of the lattice as the linear rule
(`triangulation.triangulate`), each carrying the strain energy
``w_T A_T W(F_T)`` of `neohookean_energy` (the FEM's neo-Hookean energy,
the rule's nu and plane, E = 1): F_T the affine map of the triangle's
reference corners onto their current positions.

**Step** (Jacobi, like every rule): given the intermediate configuration,
each follower j moves towards the position that balances the neo-Hookean
forces of its own triangles with its Lagrangian neighbours held where they
are, i.e. the minimiser of ``E_j(x) = sum_{T ni j} w_T A_T W(F_T(x))``.
That 2x2 problem is solved by Newton (`NEWTON_STEPS` iterations from
x_j(t-1), not linearised), with a backtracking line search that keeps
J > 0 in every triangle of j and decreases E_j; all followers at once
(no loop over sites). The step then moves j by the rule's damping omega
of the way there, as the linear rule does. A Newton iterate is x_j itself
iff the force on j vanishes there, so the step's fixed point is the
equilibrium of the whole lattice whatever the number of iterations. A
follower whose triangles are already inverted (J <= 0) in the intermediate
configuration (the leaders moved through it in one step) is refused with
a `ValueError`. The energy is frame-indifferent, so a rigid motion of the
leaders has the rigid motion of the body as its fixed point. Each
incidence's share (`site_terms`) is the energy, the force and the 2x2
stiffness of the site in closed form; where numba loads, the step runs
site by site compiled (`fast.neohookean_step`, the same step to rounding;
`balance` is its plain twin). Measured on astm_square_neo_hookean (6701
body sites): `pbd-vs-fem run ... --no-figures`, its 2650 steps, 275 s
plain against 126 s compiled (one run each, loads 3.5 and 2.9 on 2 shared
cores); 200 steps of `pbd.run`, paired, load ~4: 1.41x.

**Equilibrium**: Newton on the whole lattice, the leaders' components as
Dirichlet data, with load stepping (the first increment `FIRST_INCREMENT`
from the reference: its first iterate is the linear rule's fixed point at
that load, the tangent at F = I being the linear P1 stiffness); each
iteration's step is cut until J > 0 in every triangle, and a load step
that fails is retried at half the increment.

Not covered: fracture (refused).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..fast import pardiso
from ..neohookean_energy import Material, jacobian, material, out_of_plane_stretch, response
from . import fast, triangulation

#: Newton iterations of a follower's 2x2 balance per step.
NEWTON_STEPS = 3
#: Halvings of a follower's Newton step before it keeps its iterate (it
#: moves on at the next iteration or step; the fixed point is unchanged).
STEP_HALVINGS = 8
#: Halvings of an equilibrium Newton step that keep J > 0.
LINE_SEARCH_HALVINGS = 30
#: Load stepping of `equilibrium`: first and largest increment, smallest
#: before giving up, Newton iterations per load step.
FIRST_INCREMENT = 0.1
MAX_INCREMENT = 0.25
MIN_INCREMENT = 1e-4
MAX_ITER = 25


@dataclass(frozen=True, eq=False)
class Triangles:
    """The rule's weighted P1 triangles of the body.

    nodes (T, 3) body site indices; grad (T, 3, 2) the reference gradients
    of the three shape functions; volume (T,) weight times reference area;
    n_body.
    """

    nodes: np.ndarray
    grad: np.ndarray
    volume: np.ndarray
    n_body: int


def triangles(model) -> Triangles:
    """The linear rule's triangulation of `model`'s body with P1 gradients."""
    nb = model.n_body
    tr = triangulation.triangulate(model)
    t = tr.triangles
    p = np.asarray(model.reference[:nb], dtype=float)
    x, y = p[t, 0], p[t, 1]
    a2 = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    # orient every triangle anticlockwise, so that J > 0 is "not inverted"
    flip = a2 < 0
    t = t.copy()
    t[flip] = t[flip][:, [0, 2, 1]]
    x, y = p[t, 0], p[t, 1]
    a2 = np.abs(a2)
    gx = np.column_stack([y[:, 1] - y[:, 2], y[:, 2] - y[:, 0], y[:, 0] - y[:, 1]]) / a2[:, None]
    gy = np.column_stack([x[:, 2] - x[:, 1], x[:, 0] - x[:, 2], x[:, 1] - x[:, 0]]) / a2[:, None]
    return Triangles(t, np.stack([gx, gy], axis=2), 0.5 * a2 * tr.weights, nb)


def rule_material(rule) -> Material:
    """The neo-Hookean constants of an `elastic` rule (its nu, plane; E = 1)."""
    return material(float(rule.nu), rule.plane)


def gradients(tri: Triangles, ub: np.ndarray) -> np.ndarray:
    """Displacement gradients H (2, 2, T) of body displacements ub (n_body, 2)."""
    U = ub[tri.nodes]  # (T, 3 corners, 2)
    G = tri.grad
    H = np.empty((2, 2, len(G)))
    for i in (0, 1):
        for J in (0, 1):  # H_iJ = sum over corners a of U_ai G_aJ
            H[i, J] = U[:, 0, i] * G[:, 0, J] + U[:, 1, i] * G[:, 1, J] + U[:, 2, i] * G[:, 2, J]
    return H


def energy(tri: Triangles, mat: Material, ub: np.ndarray) -> float:
    """The lattice's strain energy at body displacements ub (n_body, 2)."""
    return float(response(mat, gradients(tri, ub), tangent=False)[0] @ tri.volume)


def forces(tri: Triangles, mat: Material, ub: np.ndarray) -> np.ndarray:
    """Internal forces dE/du (n_body, 2) at body displacements ub."""
    P = response(mat, gradients(tri, ub), tangent=False)[1]
    return _corner_forces(tri, P)


def _corner_forces(tri: Triangles, P: np.ndarray) -> np.ndarray:
    """Nodal forces (n_body, 2) of first Piola stresses P (2, 2, T):
    f_a,i = sum_T vol_T P_iJ G_aJ."""
    G = tri.grad.transpose(1, 2, 0) * tri.volume  # (3, 2, T)
    f = (P[None, :, :, :] * G[:, None, :, :]).sum(axis=2)  # (3, 2, T)
    return _scatter(tri, f.transpose(2, 0, 1))


def _scatter(tri: Triangles, f: np.ndarray) -> np.ndarray:
    """Sum per-corner vectors f (T, 3, 2) onto the sites (n_body, 2)."""
    n = tri.nodes.ravel()
    return np.column_stack([np.bincount(n, f[:, :, c].ravel(), minlength=tri.n_body) for c in (0, 1)])


def fixed_components(model, t: int | None = None) -> np.ndarray:
    """(n_body, 2) bool: the components the leaders prescribe at step t
    (default the last step; a roller grip prescribes one)."""
    case = model.case
    t = case.steps if t is None else t
    comps = np.array([r.components for r in case.leaders], dtype=bool).reshape(-1, 2)
    nb = model.n_body
    out = np.zeros((nb, 2), dtype=bool)
    lid = np.flatnonzero(model.leaders_at(t)[:nb])
    out[lid] = comps[model.leader_region[lid]]
    return out


def _refuse_fracture(case) -> None:
    if case.fracture is not None:
        raise ValueError("the neo-Hookean elastic rule does not model fracture; accepted: fracture = None, "
                         "or rule.model = 'linear'")


# ------------------------------------------------------------------ step ---
class Stepper:
    """The rule's follower step on `model` (see the module docstring).

    ``stepper(u, out, t)``: `u` (2, N) the intermediate configuration's
    displacements, writes the body sites' new displacements into
    ``out[:, :n_body]`` (the leaders' rows are the engine's to overwrite).
    """

    def __init__(self, model, newton_steps: int = NEWTON_STEPS, compiled: bool | None = None):
        case = model.case
        _refuse_fracture(case)
        self.model = model
        self.mat = rule_material(case.rule)
        self.omega = float(case.rule.damping)
        self.newton_steps = int(newton_steps)
        self.tri = triangles(model)
        self._free: dict[tuple, tuple] = {}
        # the compiled twin of `balance` (`fast.neohookean_step`), where numba loads
        self.compiled = fast.available() if compiled is None else bool(compiled)
        self._kernel = fast.compiled().neohookean_step if self.compiled else None

    def _incidences(self, t: int):
        """The (triangle, corner) pairs of the sites free at step t, and the
        free components (n_body, 2), cached per set of leaders."""
        key = tuple(r.release_step is None or t < r.release_step for r in self.model.case.leaders)
        hit = self._free.get(key)
        if hit is None:
            free = ~fixed_components(self.model, t)
            tri = self.tri
            moving = free.any(axis=1)[tri.nodes]  # (T, 3)
            ti, ci = np.nonzero(moving)
            site = tri.nodes[ti, ci]
            hit = (free, ti, site, tri.grad[ti, ci], tri.volume[ti])
            if self.compiled:  # the incidences grouped by site, in triangle order
                order = np.argsort(site, kind="stable")
                iptr = np.zeros(tri.n_body + 1, dtype=np.int64)
                np.cumsum(np.bincount(site, minlength=tri.n_body), out=iptr[1:])
                slack = 1e-14 * self.mat.mu * np.bincount(site, tri.volume[ti], minlength=tri.n_body)
                hit += (ti[order], np.ascontiguousarray(tri.grad[ti, ci][order]), tri.volume[ti][order], iptr, slack)
            self._free[key] = hit
        return hit

    def __call__(self, u: np.ndarray, out: np.ndarray, t: int) -> None:
        nb = self.tri.n_body
        ub = u[:, :nb].T
        free, ti, site, G, vol, *grouped = self._incidences(t)
        H = gradients(self.tri, ub)
        inverted = (jacobian(H) <= 0)[ti]
        if inverted.any():
            bad = np.unique(site[inverted])
            raise ValueError(
                f"the leaders' motion inverts the triangles of {len(bad)} follower(s) (J <= 0) at step {t}, "
                f"e.g. site {int(bad[0])}; accepted: smaller leader displacements per step (a lower speed)"
            )
        if self.compiled:
            mat = self.mat
            dx = self._kernel.balance(mat.lam, mat.mu, mat.condense, H, *grouped[:4], free, grouped[4],
                                      self.newton_steps, STEP_HALVINGS)
        else:
            dx = balance(self.mat, H[:, :, ti], site, G, vol, free, self.newton_steps)
        out[:, :nb] = u[:, :nb] + self.omega * dx.T


def site_terms(mat: Material, H: np.ndarray, G: np.ndarray, vol: np.ndarray, tangent: bool = True):
    """One triangle's share of a site's balance, per incidence: the energy
    ``vol W`` (M,), the force on the site ``g_i = vol P_iJ G_J`` (2, M) and
    (`tangent`) its 2x2 stiffness ``vol G_J A_iJkL G_L`` as (k00, k01, k11)
    (3, M), at displacement gradients H (2, 2, M) with the site's
    shape-function gradient G (2, M) and weighted area vol (M,).

    The contraction in closed form (W, P, A of `response`): with
    f = F^-T G, ``G A G = mu |G|^2 I + (lam + mu - lam ln J - c) f f^T``
    (c the plane-stress condensation, 0 otherwise), and
    ``P G = mu (F - F^-T) G + lam ln J f``; no (2, 2, 2, 2, M) tangent."""
    lam, mu = mat.lam, mat.mu
    h00, h01, h10, h11 = H[0, 0], H[0, 1], H[1, 0], H[1, 1]
    j = h00 + h11 + (h00 * h11 - h01 * h10)  # J2 - 1
    J2 = 1.0 + j
    lnJ2 = np.log1p(j)
    s = out_of_plane_stretch(lnJ2, lam, mu) if mat.condense else np.zeros_like(j)
    lnJ = lnJ2 + s
    trC3 = 2.0 * (h00 + h11) + (h00 * h00 + h01 * h01 + h10 * h10 + h11 * h11) + np.expm1(2.0 * s)
    W = vol * (0.5 * mu * trC3 - mu * lnJ + 0.5 * lam * lnJ * lnJ)
    G0, G1 = G
    # f = F^-T G = (I + cof H) G / J2, cof H = [[h11, -h10], [-h01, h00]]
    c0 = h11 * G0 - h10 * G1
    c1 = h00 * G1 - h01 * G0
    f0, f1 = (G0 + c0) / J2, (G1 + c1) / J2
    # (F - F^-T) G = (j G + J2 H G - cof H G) / J2: no cancellation at small strain
    d0 = (j * G0 + J2 * (h00 * G0 + h01 * G1) - c0) / J2
    d1 = (j * G1 + J2 * (h10 * G0 + h11 * G1) - c1) / J2
    g = np.stack([vol * (mu * d0 + lam * lnJ * f0), vol * (mu * d1 + lam * lnJ * f1)])
    if not tangent:
        return W, g, None
    beta = lam + mu - lam * lnJ
    if mat.condense:
        l3 = np.exp(s)
        beta = beta - (lam / l3) ** 2 / (2.0 * mu + lam / l3**2)
    iso = mu * (G0 * G0 + G1 * G1)
    K = np.stack([vol * (iso + beta * f0 * f0), vol * (beta * f0 * f1), vol * (iso + beta * f1 * f1)])
    return W, g, K


def balance(mat: Material, H0, site, G, vol, free, newton_steps: int) -> np.ndarray:
    """Each free site's move (n_body, 2) towards the balance of its own
    triangles, others held: `newton_steps` damped-Newton iterations of
    the 2x2 problems, all sites at once.

    H0 (2, 2, M) the gradients of the triangle of each incidence (site,
    G (M, 2) its shape-function gradient, vol (M,) its weighted area) at
    the start; free (n_body, 2) the components that may move."""
    nb = len(free)
    dx = np.zeros((nb, 2))
    GT = np.ascontiguousarray(G.T)  # (2, M)

    def sums(v):  # per-site sums (k, nb) of per-incidence values (k, M)
        return np.stack([np.bincount(site, row, minlength=nb) for row in v])

    # energy rounding allowance of a site: its triangles' energy at unit strain
    slack = 1e-14 * mat.mu * np.bincount(site, vol, minlength=nb)
    W, g, K = site_terms(mat, H0, GT, vol)
    for it in range(newton_steps):
        last = it == newton_steps - 1  # its trial's tangent is not needed
        gs = np.where(free, sums(g).T, 0.0)  # (nb, 2)
        k00, k01, k11 = sums(K)
        # a prescribed component: its row and column become the identity
        k01 = np.where(free.all(axis=1), k01, 0.0)
        k00 = np.where(free[:, 0], k00, 1.0)
        k11 = np.where(free[:, 1], k11, 1.0)
        det = k00 * k11 - k01 * k01
        spd = (det > 0) & (k00 > 0)
        dd = np.where(spd, det, 1.0)
        d = np.empty((nb, 2))
        d[:, 0] = -(k11 * gs[:, 0] - k01 * gs[:, 1]) / dd
        d[:, 1] = -(k00 * gs[:, 1] - k01 * gs[:, 0]) / dd
        # an indefinite 2x2 tangent (far from balance): steepest descent
        # scaled by the largest diagonal entry
        scale = np.maximum(np.maximum(np.abs(k00), np.abs(k11)), np.abs(k01))
        scale = np.maximum(scale, 1e-300)
        d[~spd] = -gs[~spd] / scale[~spd, None]
        d = np.where(free, d, 0.0)
        todo = np.abs(d).max(axis=1) > 0
        if not todo.any():
            break
        E0 = np.bincount(site, W, minlength=nb)
        slope = (gs * d).sum(axis=1)
        alpha = np.ones(nb)
        for _ in range(STEP_HALVINGS):
            # only the incidences of the sites still searching
            m = np.flatnonzero(todo[site])
            sm = site[m]
            trial = dx[sm] + alpha[sm, None] * d[sm]
            Ht = H0[:, :, m] + trial.T[:, None, :] * GT[None, :, m]
            good = jacobian(Ht) > 0
            inverted = np.bincount(sm, ~good, minlength=nb) > 0
            Wt, gt, Kt = site_terms(mat, np.where(good, Ht, 0.0), GT[:, m], vol[m], tangent=not last)
            Et = np.bincount(sm, np.where(good, Wt, 0.0), minlength=nb)
            ok = todo & ~inverted & (Et <= E0 + 1e-4 * alpha * slope + slack)
            dx[ok] += alpha[ok, None] * d[ok]
            take = ok[sm]
            mt = m[take]
            W[mt], g[:, mt] = Wt[take], gt[:, take]
            if not last:
                K[:, mt] = Kt[:, take]
            todo &= ~ok
            if not todo.any():
                break
            alpha[todo] *= 0.5
    return dx


# ----------------------------------------------------------- equilibrium ---
class _Tangent:
    """The assembled tangent of the free components: the CSR pattern of
    K_ff built once, each assembly a bincount into it."""

    def __init__(self, tri: Triangles, free: np.ndarray):
        nb = tri.n_body
        fs = free.T.ravel()  # stacked [x; y]
        self.free = np.flatnonzero(fs)
        number = np.full(2 * nb, -1, dtype=np.int64)
        number[self.free] = np.arange(len(self.free))
        t = tri.nodes
        # entry (T, a, i, b, k): row dof node_a + i nb, column node_b + k nb
        rows = t[:, :, None, None, None] + nb * np.arange(2)[None, None, :, None, None]
        cols = t[:, None, None, :, None] + nb * np.arange(2)[None, None, None, None, :]
        rows, cols = np.broadcast_arrays(rows, cols)
        # in (a, i, b, k, T) order, the order `matrix` computes the entries in
        r = number[rows.transpose(1, 2, 3, 4, 0).ravel()]
        c = number[cols.transpose(1, 2, 3, 4, 0).ravel()]
        self.keep = np.flatnonzero((r >= 0) & (c >= 0))
        n = len(self.free)
        key = r[self.keep] * n + c[self.keep]
        ukey, self.slot = np.unique(key, return_inverse=True)
        self.slot = self.slot.ravel()
        self.indices = (ukey % n).astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(ukey // n, minlength=n))]).astype(np.int32)
        self.n = n
        self.upper = None
        self._pardiso = None

    def matrix(self, tri: Triangles, A: np.ndarray) -> sp.csr_matrix:
        """K_ff from the tangents A (2, 2, 2, 2, T) of the triangles."""
        G = tri.grad.transpose(1, 2, 0)  # (3 a, 2 J, T)
        # B[a, i, k, L] = G_aJ A_iJkL, then K[a, i, b, k] = B[a, i, k, L] G_bL vol
        B = (G[:, None, :, None, None, :] * A[None]).sum(axis=2)  # (3, 2, 2, 2, T)
        Gv = G * tri.volume
        v = (B[:, :, None, :, :, :] * Gv[None, None, :, None, :, :]).sum(axis=4).ravel()
        data = np.bincount(self.slot, v[self.keep], minlength=len(self.indices))
        K = sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))
        K.has_sorted_indices = True
        return K

    def solver(self, K: sp.csr_matrix):
        """A solve function of K: PARDISO's Cholesky where MKL loads and K
        is positive definite, else SuperLU."""
        if pardiso.pardiso_available():
            U = sp.triu(K, format="csr")
            U.sort_indices()
            try:
                if self._pardiso is None or self._pardiso._data.shape != U.data.shape:
                    self._pardiso = pardiso.Pardiso(U)
                else:
                    self._pardiso.refactorise(U.data)
                return self._pardiso.solve
            except pardiso.NotPositiveDefinite:
                self._pardiso = None
        return spla.splu(K.tocsc(), permc_spec="MMD_AT_PLUS_A").solve


class LoadError(RuntimeError):
    """Load stepping could not reach the leaders' displacement."""


def _action(tri: Triangles, A: np.ndarray, du: np.ndarray) -> np.ndarray:
    """The tangent's action K du (n_body, 2) for body displacements du."""
    dH = gradients(tri, du)
    dP = (A * dH[None, None]).sum(axis=(2, 3))
    return _corner_forces(tri, dP)


def solve(tri: Triangles, mat: Material, free: np.ndarray, u_start: np.ndarray, u_target: np.ndarray,
          rtol: float = 1e-12, history: list | None = None) -> np.ndarray:
    """Body displacements (n_body, 2) in equilibrium at the free components
    `free` (n_body, 2), the others prescribed at `u_target`'s values; the
    load path runs linearly from `u_start` (an equilibrium with its own
    prescribed values) to `u_target`. `history`, if given, receives one
    list of relative residuals per accepted load step."""
    tan = _Tangent(tri, free)
    fs = free.T.ravel()
    fixed = ~free
    u = u_start.copy()
    start = u_start[fixed]
    target = u_target[fixed]
    t, dt = 0.0, FIRST_INCREMENT
    reason = ""
    while t < 1.0 - 1e-14:
        dt = min(dt, 1.0 - t)
        t_new = t + dt
        trial, ok, res = u.copy(), False, []
        delta = np.zeros_like(u)
        delta[fixed] = start + t_new * (target - start) - u[fixed]
        H = gradients(tri, trial)
        W, P, A, _ = response(mat, H)
        # the predictor: the tangent at the converged state carries the
        # prescribed increment into the body
        r = _corner_forces(tri, P) + _action(tri, A, delta)
        trial[fixed] += delta[fixed]
        predictor = float(np.linalg.norm(r.T.ravel()[fs]))
        for it in range(MAX_ITER):
            rf = r.T.ravel()[fs]
            if it:
                norm = float(np.linalg.norm(rf))
                scale = max(float(np.linalg.norm(r[fixed])), predictor, 1e-300)
                res.append(norm / scale)
                if norm <= rtol * scale:
                    ok = True
                    break
                if not np.isfinite(norm) or (len(res) >= 3 and res[-1] > res[-2] > res[-3]):
                    reason = "residual growing"
                    break
            try:
                d = tan.solver(tan.matrix(tri, A))(-rf)
            except RuntimeError as err:  # a singular tangent
                reason = f"linear solve failed ({err})"
                break
            du = np.zeros(2 * tri.n_body)
            du[fs] = d
            du = du.reshape(2, -1).T
            for _ in range(LINE_SEARCH_HALVINGS):
                if (jacobian(gradients(tri, trial + du)) > 0).all():
                    break
                du = 0.5 * du
            else:
                reason = "no step keeps J > 0"
                break
            trial = trial + du
            if it and np.abs(du).max() <= 1e-15 * max(np.abs(trial).max(), 1.0):
                ok = True  # converged to rounding
                break
            W, P, A, _ = response(mat, gradients(tri, trial))
            r = _corner_forces(tri, P)
        else:
            reason = f"no convergence in {MAX_ITER} iterations"
        if ok:
            u, t = trial, t_new
            if history is not None:
                history.append(res)
            if len(res) <= 6:
                dt = min(1.5 * dt, MAX_INCREMENT)
        else:
            dt *= 0.5
            if dt < MIN_INCREMENT:
                raise LoadError(f"neo-Hookean load stepping of the elastic rule reached load fraction {t:.4g} "
                                f"of 1; the increment fell below {MIN_INCREMENT:g} (last failure: {reason})")
    return u


def equilibrium(model, leader_displacements=None, rtol: float = 1e-12) -> np.ndarray:
    """The relaxed positions (N, 2) of the rule: the fixed point of its step,
    the lattice's neo-Hookean equilibrium with the leaders as Dirichlet
    data (see the module docstring).

    leader_displacements : (n_regions, 2), default the case's displacement
        at its last step; the leaders are the regions still leading then.
        (L, n_regions, 2): L load levels, each reached from the one before
        (the first from the reference), returned as (L, N, 2).
    """
    case = model.case
    _refuse_fracture(case)
    d = case.leader_displacements(case.steps) if leader_displacements is None else leader_displacements
    d = np.asarray(d, dtype=float)
    if d.shape[-2:] != (model.n_regions, 2) or d.ndim not in (2, 3) or not d.size:
        raise ValueError(
            f"leader_displacements must have shape ({model.n_regions}, 2) or (L, {model.n_regions}, 2), got {d.shape}"
        )
    levels = d if d.ndim == 3 else d[None]
    tri = triangles(model)
    mat = rule_material(case.rule)
    fixed = fixed_components(model)
    nb = model.n_body
    out = np.empty((len(levels), model.n_sites, 2))
    u = np.zeros((nb, 2))
    for i, level in enumerate(levels):
        target = np.zeros((nb, 2))
        target[fixed] = level[model.leader_region[:nb]][fixed]
        if (~fixed).any():
            u = solve(tri, mat, ~fixed, u, target, rtol)
        else:
            u = target
        x = np.zeros((model.n_sites, 2))
        x[:nb] = u
        if model.n_frame:
            x[nb:] = model.frame_matrix @ u
        out[i] = model.reference + x
    return out if d.ndim == 3 else out[0]
