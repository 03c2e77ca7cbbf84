"""The bulk constants of a linear rule, read off its stencil.

A linear rule maps the stacked displacements ``[u_x (all N); u_y (all N)]``
to the followers' new ``[u_x; u_y]`` = ``A @ u + c`` (`stacked_operator`).
Its equilibrium residual at site j is ``r_j = (A u)_j - u_j + c_j``. A
smooth field u expanded about x0_j, u(x0_k) = u + e.grad u + 1/2 e e : grad
grad u with e = x0_k - x0_j, gives, per block (alpha, beta) of A
(alpha the row component, beta the column component):

- M0[alpha, beta] = sum_k A^{ab}_jk - delta_ab: the zeroth-order term;
  zero iff a rigid translation is an equilibrium;
- M1[alpha, beta, gamma] = sum_k A^{ab}_jk e_gamma: a first-order
  (advection-like) term, zero for centrosymmetric stencils;
- D[alpha, beta, gamma delta] = 1/2 sum_k A^{ab}_jk e_gamma e_delta: the
  second-order operator, stored per second derivative (xx, yy, xy), the xy
  entry being the coefficient of d2/dxdy (so D_xy + D_yx).

Where M0 and M1 vanish the rule's continuum equilibrium is D : grad grad u
= 0. An elastic operator (Navier, C with major and minor symmetry) has the
coefficient array ``navier_matrix() @ C``: blocks
(x, x) = [C11, C66, 2 C16], (x, y) = (y, x) = [C16, C26, C12 + C66],
(y, y) = [C66, C22, 2 C26]. The nearest elastic operator is the least-squares
fit of that linear map (6 unknowns) to D's 12 coefficients in the
Frobenius norm of the fourth-order tensor D_{ab gd} (symmetric in g, d),
i.e. of the 2 x 2 x 3 array with the xy entry (the sum D_xy + D_yx)
weighted by 1/sqrt(2): a norm that a rotation of the lattice leaves
unchanged, so that the fitted C of a turned lattice is C turned and the
distance does not depend on the orientation; its relative residual is the
rule's `elastic_distance` (0: the rule is, in the bulk, an elastic
operator up to a common scale). C is then normalised so that the largest
of C11, C22 (the Voigt diagonal's normal entries) is 1.

Isotropic part: the projection of C, in Mandel form (the 3 x 3 matrix whose
Frobenius norm is the tensor's), onto lambda I(x)I + 2 mu I_sym. Its 2D
ratio nu = lambda / (lambda + 2 mu) is the plane-stress Poisson ratio
(uniaxial stress, sigma_yy = 0: eps_yy / eps_xx = -lambda / (lambda + 2 mu));
read as plane strain, nu_3D = lambda / (2 (lambda + mu)), which does not
exist where lambda + mu = 0 (the barycentre rules: nu = -1, no plane-strain
value). The anisotropy index is |C - C_iso| / |C| in that norm.

The same moments give the pseudo-energy stiffness: PE1 of an affine strain
eps is, per site, sum_k |e_k|^2 (e^_k . eps e^_k)^2 to second order, so
per unit area 1/2 C^PE : eps eps with C^PE_ijkl = 2/A_cell sum_k |e_k|^2
e^_i e^_j e^_k e^_l (square lattice, k = 4, a = 1: C11 = C22 = 4, C12 = C66 = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ...case import Case, Lattice, LeaderRegion, Neighbours, Rule
from ...geometry import Box, Rectangle
from ...pbd import rules
from ...pbd.model import FOLLOWER

#: Moments below this fraction of D's scale (times the spacing's power) count as zero.
TOL = 1e-10
VOIGT = ("C11", "C22", "C12", "C66", "C16", "C26")


def stacked_operator(model) -> tuple[sp.csr_matrix, np.ndarray]:
    """The rule of `model` on stacked displacements.

    Returns ``A`` CSR (2 n_body, 2 N) and ``c`` (2 n_body,): the followers'
    new ``[u_x; u_y]`` are ``A @ [u_x (N); u_y (N)] + c`` (leaders then
    overwrite theirs). Linear rules only; the operator is the rule
    registry's (`pbd.rules.RuleKind.stacked_operator`).
    """
    return rules.lookup(model.case.rule).stacked_operator(model)


@dataclass(frozen=True)
class Moments:
    """Stencil moments at every body site (see the module docstring).

    M0 (n, 2, 2), M1 (n, 2, 2, 2), D (n, 2, 2, 3), source (n, 2) the
    constant term c.
    """

    M0: np.ndarray
    M1: np.ndarray
    D: np.ndarray
    source: np.ndarray


def _force_form(model, A, c):
    """I + S (A - I) and S c, S the registry's row scaling (the elastic
    rule's per-site blocks; the identity for the vote rules)."""
    S = rules.lookup(model.case.rule).row_scaling(model)
    if S is None:
        return A, c
    n = model.n_body
    I = sp.eye(2 * n, A.shape[1], format="csr")
    if A.shape[1] != 2 * n:  # columns: [x of N sites; y of N sites]
        N = model.n_sites
        I = sp.csr_matrix((np.ones(2 * n), (np.arange(2 * n), np.r_[np.arange(n), N + np.arange(n)])), shape=A.shape)
    return (I + S @ (A - I)).tocsr(), S @ c


def moments(model) -> Moments:
    """Moments of the stacked operator about each body site (vectorised:
    A applied to the coordinate monomials)."""
    A, c = _force_form(model, *stacked_operator(model))
    n, N = model.n_body, model.n_sites
    x0 = np.asarray(model.reference, dtype=float)
    xj = x0[:n]
    mono = {"1": np.ones(N), "x": x0[:, 0], "y": x0[:, 1], "xx": x0[:, 0] ** 2, "yy": x0[:, 1] ** 2,
            "xy": x0[:, 0] * x0[:, 1]}
    Z = np.zeros(N)
    M0 = np.empty((n, 2, 2))
    M1 = np.empty((n, 2, 2, 2))
    D = np.empty((n, 2, 2, 3))
    for b in (0, 1):
        def apply(f):
            v = np.concatenate([f, Z] if b == 0 else [Z, f])
            r = A @ v
            return r[:n], r[n:]
        res = {k: apply(f) for k, f in mono.items()}
        for a in (0, 1):
            s0 = res["1"][a]
            sx = res["x"][a] - s0 * xj[:, 0]
            sy = res["y"][a] - s0 * xj[:, 1]
            # sum A e_g e_d = A(x_g x_d) - x_g A x_d - x_d A x_g + x_g x_d A 1
            sxx = res["xx"][a] - 2 * xj[:, 0] * res["x"][a] + xj[:, 0] ** 2 * s0
            syy = res["yy"][a] - 2 * xj[:, 1] * res["y"][a] + xj[:, 1] ** 2 * s0
            sxy = res["xy"][a] - xj[:, 0] * res["y"][a] - xj[:, 1] * res["x"][a] + xj[:, 0] * xj[:, 1] * s0
            M0[:, a, b] = s0 - (a == b)
            M1[:, a, b, 0], M1[:, a, b, 1] = sx, sy
            D[:, a, b, 0], D[:, a, b, 1], D[:, a, b, 2] = 0.5 * sxx, 0.5 * syy, sxy
    src = np.stack([c[:n], c[n:]], axis=1) if c is not None else np.zeros((n, 2))
    return Moments(M0, M1, D, src)


def navier_matrix() -> np.ndarray:
    """(12, 6): Voigt C (C11, C22, C12, C66, C16, C26) -> Navier coefficient
    array (2, 2, 3) flattened (blocks (a, b), derivatives xx, yy, xy)."""
    N = np.zeros((2, 2, 3, 6))
    C11, C22, C12, C66, C16, C26 = range(6)
    N[0, 0, 0, C11] = 1; N[0, 0, 1, C66] = 1; N[0, 0, 2, C16] = 2
    for a, b in ((0, 1), (1, 0)):
        N[a, b, 0, C16] = 1; N[a, b, 1, C26] = 1; N[a, b, 2, C12] = 1; N[a, b, 2, C66] = 1
    N[1, 1, 0, C66] = 1; N[1, 1, 1, C22] = 1; N[1, 1, 2, C26] = 2
    return N.reshape(12, 6)


def mandel(C) -> np.ndarray:
    C11, C22, C12, C66, C16, C26 = C
    r = math.sqrt(2.0)
    return np.array([[C11, C12, r * C16], [C12, C22, r * C26], [r * C16, r * C26, 2 * C66]])


def isotropic_part(C) -> tuple[float, float]:
    """(lambda, mu) of the isotropic projection of Voigt C (Mandel Frobenius norm)."""
    M = mandel(C)
    J = np.array([[1.0, 1, 0], [1, 1, 0], [0, 0, 0]])
    I3 = np.eye(3)
    G = np.array([[np.sum(J * J), np.sum(J * I3)], [np.sum(I3 * J), np.sum(I3 * I3)]])
    lam, two_mu = np.linalg.solve(G, [np.sum(M * J), np.sum(M * I3)])
    return float(lam), float(two_mu / 2)


@dataclass(frozen=True)
class BulkTensor:
    """The bulk constants of a rule at one site.

    C : dict Voigt name -> value, normalised (max(C11, C22) = 1; all NaN
        where D vanishes); elastic_distance : |D - N C| / |D|;
    nu_bulk : the isotropic part's 2D ratio (plane stress);
    nu_plane_strain : lambda / (2 (lambda + mu)), NaN where lambda + mu = 0;
    anisotropy : |C - C_iso| / |C| (Mandel); reciprocity : the largest
        |D_xy - D_yx| / |D| over the interior sites (0 for any elastic operator); zeroth_order, first_order : largest
        |M0| and |M1| / spacing over the interior sites (nonzero: not a
        second-order operator); source : largest |c| / spacing (literal
        votes of an asymmetric neighbourhood: the lattice drifts at rest);
    site_dependence : the largest change of M0 and D across the interior
        sites relative to |D| (nonzero: the rule depends on where a site
        is, e.g. the Poisson rule's y0 - y_c); flags : what makes the rule
        not an elastic operator, "" if nothing.
    """

    C: dict
    elastic_distance: float
    nu_bulk: float
    nu_plane_strain: float
    anisotropy: float
    reciprocity: float
    zeroth_order: float
    first_order: float
    source: float
    site_dependence: float
    flags: str
    D: np.ndarray


#: Weights of the (xx, yy, xy) coefficients in the fit's norm (the tensor's Frobenius norm).
NORM_WEIGHTS = np.array([1.0, 1.0, math.sqrt(0.5)])


def fit_elastic(D) -> tuple[np.ndarray, float]:
    """Least-squares Voigt C (unnormalised) and relative residual of D (2, 2, 3)
    in the rotation-invariant norm (`NORM_WEIGHTS`)."""
    w = np.tile(NORM_WEIGHTS, 4)
    d = np.asarray(D, dtype=float).ravel() * w
    N = navier_matrix() * w[:, None]
    C, *_ = np.linalg.lstsq(N, d, rcond=None)
    nd = np.linalg.norm(d)
    return C, (float(np.linalg.norm(N @ C - d) / nd) if nd > 0 else math.nan)


def interior_sites(model) -> np.ndarray:
    """Body sites whose stencil reaches no frame site and no leader, and
    whose neighbours' stencils do not either (two rings in)."""
    nbh = model.neighbours
    n = model.n_body
    bad = np.asarray(model.kind) != FOLLOWER
    for _ in range(2):
        hit = np.zeros(n, dtype=bool)
        np.logical_or.at(hit, nbh.rows, bad[nbh.indices])
        bad = bad.copy()
        bad[:n] |= hit
    return np.flatnonzero(~bad[:n])


def bulk_tensor(model) -> BulkTensor:
    """The bulk constants of `model`'s rule at its most central interior site."""
    m = moments(model)
    inner = interior_sites(model)
    if not len(inner):
        raise ValueError(f"case {model.case.name!r} has no interior site; accepted: a larger specimen")
    ref = np.asarray(model.reference)[: model.n_body]
    centre = ref[inner].mean(axis=0)
    j = inner[np.argmin(np.hypot(*(ref[inner] - centre).T))]
    D = m.D[j]
    nD = float(np.linalg.norm(D))
    a = float(model.case.lattice.a)
    # translation and reciprocity are judged over every interior site: the
    # Poisson rule's coupling vanishes on the mid-line only
    zeroth = float(np.abs(m.M0[inner]).max())
    first = float(np.abs(m.M1[inner]).max()) / a
    source = float(np.abs(m.source[inner]).max()) / a
    spread = max(float(np.abs(m.M0[inner] - m.M0[j]).max()) * a * a, float(np.abs(m.D[inner] - D).max())) / nD
    Dn = np.linalg.norm(m.D[inner].reshape(len(inner), -1), axis=1)
    recip = float((np.linalg.norm((m.D[inner, 0, 1] - m.D[inner, 1, 0]).reshape(len(inner), -1), axis=1) / Dn).max())
    C, dist = fit_elastic(D)
    scale = max(C[0], C[1])
    Cn = C / scale if abs(scale) > TOL * nD else np.full(6, math.nan)
    lam, mu = isotropic_part(Cn)
    nu = lam / (lam + 2 * mu) if abs(lam + 2 * mu) > 1e-12 else math.nan
    nu_ps = lam / (2 * (lam + mu)) if abs(lam + mu) > 1e-9 else math.nan
    M = mandel(Cn)
    iso = mandel((lam + 2 * mu, lam + 2 * mu, lam, mu, 0.0, 0.0))
    aniso = float(np.linalg.norm(M - iso) / np.linalg.norm(M))
    flags = []
    if zeroth > TOL:
        flags.append("zeroth-order term: a rigid translation is not an equilibrium")
    if first > TOL * nD / a:
        flags.append("first-order term: the stencil is not centrosymmetric")
    if source > TOL * nD / a:
        flags.append("constant source: the undeformed lattice is not at rest")
    if recip > 1e-9:
        flags.append("not reciprocal: D_xy != D_yx, no symmetric C")
    if spread > 1e-9:
        flags.append("site-dependent: the operator changes across the body")
    if dist > 1e-9:
        flags.append("not elastic: D is no Navier operator")
    return BulkTensor(
        C=dict(zip(VOIGT, map(float, Cn))), elastic_distance=dist, nu_bulk=nu, nu_plane_strain=nu_ps,
        anisotropy=aniso, reciprocity=recip, zeroth_order=zeroth, first_order=first, source=source,
        site_dependence=spread,
        flags="; ".join(flags), D=D,
    )


def pseudo_energy_stiffness(model) -> dict:
    """Voigt C^PE (not normalised) of PE1 per unit area under affine strain,
    from the neighbourhood of the most central interior site (the cell area
    is the body's area per site of the infinite lattice)."""
    nbh = model.neighbours
    inner = interior_sites(model)
    ref = np.asarray(model.reference)[: model.n_body]
    centre = ref[inner].mean(axis=0)
    j = inner[np.argmin(np.hypot(*(ref[inner] - centre).T))]
    e = nbh.vector[nbh.indptr[j]: nbh.indptr[j + 1]]
    L = np.hypot(e[:, 0], e[:, 1])
    n = e / L[:, None]
    area = cell_area(model.case.lattice)
    T = 2.0 / area * np.einsum("k,ki,kj,kl,km->ijlm", L ** 2, n, n, n, n)
    return dict(zip(VOIGT, map(float, (T[0, 0, 0, 0], T[1, 1, 1, 1], T[0, 0, 1, 1], T[0, 1, 0, 1],
                                        T[0, 0, 0, 1], T[1, 1, 0, 1]))))


def cell_area(lattice: Lattice) -> float:
    """Area per site of the infinite lattice."""
    a, b = lattice.a, lattice.b
    k = lattice.kind
    if k == "square":
        return a * a
    if k == "rectangular":
        return a * b
    if k == "centred_rectangular":
        return a * b / 2
    if k == "oblique":
        return a * b * math.sin(math.radians(lattice.angle))
    if k == "hexagonal":
        return a * a * math.sqrt(3) / 2
    if k == "honeycomb":
        return 3 * math.sqrt(3) / 4 * a * a
    raise ValueError(f"unknown lattice {k!r}")


def probe_case(lattice: Lattice, neighbours: Neighbours = Neighbours(), rule: Rule = Rule(),
               side: float = 16.0) -> Case:
    """A square specimen, held on its left column, on which the stencil is
    read (the bulk site sits far from every edge and leader)."""
    return Case(
        name="stencil_probe", description="stencil probe", shape=Rectangle(side, side), lattice=lattice,
        neighbours=neighbours, rule=rule, steps=1, leaders=(LeaderRegion("held", Box(xmax=0.5 * lattice.a)),),
    )
