"""Follower rules as sparse operators.

The engine works in displacements u = x - x0. Every rule is then affine:
the followers' new displacements are ``W @ u_int + c`` with `W` a CSR
operator of shape (n_body, N) whose rows sum to one and `c` (n_body, 2) a
source term, u_int the intermediate configuration (leaders already moved).

Votes, with e_jk = x0_k - x0_j and lam = 0 anchored, 1 literal:

- an intact neighbour k votes u_k + lam * e_jk (anchored: x_k + x0_j - x0_k;
  literal: x_k);
- a broken neighbour is replaced by the fictitious point
  x_j(t-1) + s * e_jk, whose vote is u_j(t-1) + (s - 1 + lam) * e_jk; in the
  operator that is weight on the diagonal (u_j of the intermediate
  configuration is u_j(t-1) for a follower) plus a source term. Under the
  reading ``fictitious = "reference"`` the point is x0_j + s * e_jk, whose
  vote (s - 1 + lam) * e_jk is a source term only.

Row weights: `barycentre` and `poisson` weigh every vote equally;
`distance_weighted` by the current distance |x_k - x_j| (for a fictitious
point, s |e_jk|). The `poisson` rule adds y_j += K * u_x,j * da_j after the
barycentre (`RuleKind.lateral`). The `elastic` rule has no votes: it is the
block-Jacobi step of a P1 stiffness (`pbd_vs_fem.pbd.elastic`) and couples
the two components.

The registry (`REGISTRY`, `lookup`, `names`) holds one `RuleKind` per rule:
everything else asks it what a rule is instead of comparing names.

Stacked layout (the one every coupled computation uses, written down once):
a displacement field of the N sites is the vector [u_x of sites 0..N-1;
u_y of sites 0..N-1] (length 2N, i.e. ``u.T.ravel()`` of an (N, 2) array,
``u.ravel()`` of the engine's (2, N) one). `RuleKind.stacked_operator`
returns ``(A, c)``: A CSR (2 n_body, 2N) and c (2 n_body,) such that the
body sites' new displacements are [u_x; u_y] = A @ u + c (body sites in
model order; leader rows are the rule's rows, the engine overwrites
leaders afterwards). For the componentwise rules A = diag(W, W); for
`poisson` the lower-left block is K diag(da) W; for `elastic` it is the
damped block-Jacobi step, A = I - omega P^-1 K (P the per-site 2x2
blocks), whose rows must be scaled by `RuleKind.row_scaling` (P / omega) to
read K, the force balance, from A. Its fixed point at the followers is the
relaxed state `equilibrium` solves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .model import Neighbourhood, PBDModel


@dataclass(frozen=True, eq=False)
class Layout:
    """Where each bond's weight lives in the operator's data.

    `bond_pos` (nnz,) indexes the data array; `diag_pos` (n_body,) the
    diagonal slot that collects broken bonds' weight (None without fracture).
    `indptr`, `indices` give the operator's sparsity pattern.
    """

    indptr: np.ndarray
    indices: np.ndarray
    bond_pos: np.ndarray | None
    diag_pos: np.ndarray | None
    shape: tuple[int, int]


def layout(model: PBDModel, fracture: bool) -> Layout:
    """Sparsity pattern of the rule operator: the bonds, plus one diagonal
    slot per row when bonds can break (same pattern for the whole run)."""
    nbh = model.neighbours
    n, N = model.n_body, model.n_sites
    if not fracture:
        return Layout(nbh.indptr.astype(nbh.indices.dtype), nbh.indices, None, None, (n, N))
    rows = nbh.rows.astype(np.int64)
    bond_pos = np.arange(nbh.nnz) + rows
    diag_pos = nbh.indptr[1:] + np.arange(n)
    indices = np.empty(nbh.nnz + n, dtype=nbh.indices.dtype)
    indices[bond_pos] = nbh.indices
    indices[diag_pos] = np.arange(n)
    indptr = (nbh.indptr + np.arange(n + 1)).astype(nbh.indices.dtype)
    return Layout(indptr, indices, bond_pos, diag_pos, (n, N))


def raw_weights(name: str, nbh: Neighbourhood, u: np.ndarray | None, broken=None, s: float = 1.0) -> np.ndarray:
    """Unnormalised weight of each bond's vote under rule `name`.

    `u` (N, 2) is the configuration the rule reads (needed by
    ``distance_weighted`` only).
    """
    spec = lookup(name)
    if spec.weights != "distance":
        return np.ones(nbh.nnz)
    if u is None:
        raise ValueError("rule 'distance_weighted' needs the current displacements u")
    d = bond_lengths(nbh, u)
    if broken is not None and broken.any():
        d = np.where(broken, abs(s) * nbh.length, d)
    return d


def bond_lengths(nbh: Neighbourhood, u: np.ndarray) -> np.ndarray:
    """Current length (nnz,) of every bond, |e_jk + u_k - u_j|."""
    dx = nbh.vector[:, 0] + u[nbh.indices, 0] - u[nbh.rows, 0]
    dy = nbh.vector[:, 1] + u[nbh.indices, 1] - u[nbh.rows, 1]
    return np.hypot(dx, dy)


def fill(
    nbh: Neighbourhood,
    lay: Layout,
    raw: np.ndarray,
    anchored: bool,
    data: np.ndarray,
    broken: np.ndarray | None = None,
    s: float = 1.0,
    fictitious: str = "neutral",
) -> np.ndarray | None:
    """Write the normalised weights into `data` (in place); return the source.

    Returns the source term (n_body, 2), or None where it is zero (anchored
    votes and no broken bond), so the engine can skip it. `fictitious`
    "neutral" puts a broken neighbour's fictitious point at
    x_j(t-1) + s e_jk (weight on the diagonal), "reference" at x0_j + s e_jk
    (a fixed point: source only).
    """
    n = len(nbh.indptr) - 1
    rs = np.add.reduceat(raw, nbh.indptr[:-1]) if nbh.nnz else np.zeros(n)
    # A site whose neighbours all sit on it (distance 0) votes uniformly
    # rather than dividing by zero.
    bad = rs <= 0
    if bad.any():
        raw = raw.copy()
        raw[np.isin(nbh.rows, np.flatnonzero(bad))] = 1.0
        rs = np.add.reduceat(raw, nbh.indptr[:-1])
    w = raw / rs[nbh.rows]
    lam = 0.0 if anchored else 1.0
    anybroken = broken is not None and broken.any()
    if lay.bond_pos is None:
        data[:] = w
    else:
        data[lay.bond_pos] = np.where(broken, 0.0, w) if anybroken else w
        on_j = anybroken and fictitious == "neutral"
        data[lay.diag_pos] = np.bincount(nbh.rows, w * broken, minlength=n) if on_j else 0.0
    if not anybroken and anchored:
        return None
    coef = np.where(broken, s - 1.0 + lam, lam) * w if anybroken else lam * w
    src = np.empty((n, 2))
    src[:, 0] = np.bincount(nbh.rows, coef * nbh.vector[:, 0], minlength=n)
    src[:, 1] = np.bincount(nbh.rows, coef * nbh.vector[:, 1], minlength=n)
    return src


def operator(
    model: PBDModel,
    name: str = "barycentre",
    anchored: bool = True,
    u: np.ndarray | None = None,
    broken: np.ndarray | None = None,
    s: float = 1.0,
) -> tuple[sp.csr_matrix, np.ndarray]:
    """The rule's operator ``W`` (n_body, N) CSR and source ``c`` (n_body, 2).

    Followers' new displacements are ``W @ u + c`` (before the Poisson
    coupling). `broken` (nnz,) marks broken bonds, replaced by fictitious
    points at factor `s`.
    """
    nbh = model.neighbours
    lay = layout(model, broken is not None)
    raw = raw_weights(name, nbh, u, broken, s)
    data = np.empty(len(lay.indices))
    src = fill(nbh, lay, raw, anchored, data, broken, s)
    W = sp.csr_matrix((data, lay.indices, lay.indptr), shape=lay.shape)
    return W, (np.zeros((model.n_body, 2)) if src is None else src)


# ------------------------------------------------------------ registry ---
def _stack_componentwise(model: PBDModel, W: sp.csr_matrix, c: np.ndarray, K: float = 0.0):
    nb = model.n_body
    blocks = [[W, None], [None, W]]
    cy = c[:, 1]
    if K != 0.0:
        Wy = sp.diags(K * model.da) @ W
        blocks[1][0] = Wy
        cy = cy + K * model.da * c[:, 0]
    A = sp.bmat(blocks, format="csr")
    return A, np.concatenate([c[:, 0], cy]).reshape(2 * nb)


@dataclass(frozen=True)
class RuleKind:
    """What a follower rule is.

    Attributes
    ----------
    name : the rule's name in a case (`Rule.name`)
    summary : one line for listings
    linear : the step is affine in the intermediate configuration with an
        operator that does not depend on it (fracture aside)
    componentwise : the step is one operator W applied to u_x and to u_y
        (the engine's per-coordinate product); False for `poisson`
        (lateral coupling after W) and `elastic` (2x2 blocks)
    weights : how a neighbour's vote is weighted: 'uniform', 'distance'
        (current length), or 'stiffness' (2x2 blocks of a P1 stiffness)
    lateral : the Poisson coupling y_j += K u_x,j da_j follows the votes
    params : the `Rule` fields the rule reads beside `name`
    """

    name: str
    summary: str
    linear: bool
    componentwise: bool
    weights: str
    lateral: bool = False
    params: tuple[str, ...] = ("anchored",)

    @property
    def coupled(self) -> bool:
        """x and y interact in the step."""
        return not self.componentwise

    @property
    def exact_equilibrium(self) -> bool:
        """`equilibrium` can solve the relaxed state directly (linear rules,
        cases without fracture; see `has_exact_equilibrium`)."""
        return self.linear

    def stacked_operator(self, model: PBDModel) -> tuple[sp.csr_matrix, np.ndarray]:
        """The rule's step on `model` (no fracture) in the stacked layout:
        ``(A, c)``, A CSR (2 n_body, 2 N), c (2 n_body,); see the module
        docstring. Only for linear rules."""
        if not self.linear:
            raise ValueError(
                f"rule {self.name!r} has no fixed operator (its weights depend on the configuration); "
                f"accepted: {', '.join(n for n in names() if lookup(n).linear)}"
            )
        rule = model.case.rule
        if self.weights == "stiffness" and elastic_model(rule).finite_strain:
            raise ValueError(f"rule {self.name!r} with model {rule.model!r} has no fixed operator (its step is "
                             "nonlinear); accepted: model 'linear'")
        if self.weights == "stiffness":
            from . import elastic

            from .engine import prescribed

            nb = model.n_body
            fixed = np.zeros((nb, 2), dtype=bool)
            lid = np.flatnonzero(model.leaders_at(0))
            fixed[lid] = prescribed(model.case)[model.leader_region[lid]]
            A, c = elastic.step_operator(
                elastic_stiffness(model), model.n_sites, float(rule.damping), prescribed=fixed
            )
            return A, np.zeros(2 * model.n_body) if c is None else c
        W, c = operator(model, self.name, rule.anchored)
        return _stack_componentwise(model, W, c, model.case.poisson_K if self.lateral else 0.0)

    def row_scaling(self, model: PBDModel) -> sp.csr_matrix | None:
        """S (2 n_body, 2 n_body) such that S (A - I), A the stacked
        operator, is the rule's force-balance operator: None (S = I) for the
        vote rules; for `elastic` S = P / omega, P the per-site 2x2 blocks of
        its step, so that S (I - A) = K (the P1 stiffness, frame columns 0).
        A continuum or bulk-tensor analysis reads the rule from S (A - I):
        rows scaled by a per-site matrix leave the fixed point unchanged but
        not the operator's moments."""
        if self.weights != "stiffness":
            return None
        from .engine import prescribed

        st = elastic_stiffness(model)
        nb = model.n_body
        fixed = np.zeros((nb, 2), dtype=bool)
        lid = np.flatnonzero(model.leaders_at(0))
        fixed[lid] = prescribed(model.case)[model.leader_region[lid]]
        P = st.diag.copy()
        one = fixed.sum(axis=1) == 1
        for c in (0, 1):
            sel = one & ~fixed[:, c]
            d = P[sel, c, c]
            P[sel] = 0.0
            P[sel, c, c] = d
        P /= float(model.case.rule.damping)
        j = np.arange(nb)
        R = np.concatenate([j + a * nb for a in (0, 1) for _ in (0, 1)])
        C = np.concatenate([j + q * nb for _ in (0, 1) for q in (0, 1)])
        V = np.concatenate([P[:, a, q] for a in (0, 1) for q in (0, 1)])
        return sp.csr_matrix((V, (R, C)), shape=(2 * nb, 2 * nb))


#: The rules, in listing order.
REGISTRY: dict[str, RuleKind] = {
    r.name: r
    for r in (
        RuleKind("barycentre", "the mean of the neighbours' votes", True, True, "uniform"),
        RuleKind("distance_weighted", "votes weighted by the current distance (Hooke-like)", False, True, "distance"),
        RuleKind("poisson", "barycentre, then y += K u_x da (lateral coupling)", True, False, "uniform", True, ("K", "K_scaling", "anchored")),
        RuleKind("elastic", "block-Jacobi step of the lattice's P1 elastic stiffness (nu chosen)", True, False,
                 "stiffness", False, ("nu", "plane", "damping", "model")),
    )
}

#: The elastic rule's defaults; `ELASTIC_DAMPING` makes the relaxation
#: converge on every lattice and nu: lambda_max(D^-1 K) <= 3 for any P1
#: stiffness (three nodes per triangle), so omega * lambda_max <= 1.8 < 2.
ELASTIC_NU = 0.3
ELASTIC_PLANE = "stress"
ELASTIC_DAMPING = 0.6


@dataclass(frozen=True)
class ElasticModel:
    """An energy of the elastic rule (`Rule.model`): `finite_strain` says
    its step and equilibrium are nonlinear (`pbd.elastic_neohookean`)
    rather than the linear P1 operator."""

    name: str
    summary: str
    finite_strain: bool


#: The elastic rule's energies; the first is the default.
ELASTIC_MODELS: dict[str, ElasticModel] = {
    m.name: m
    for m in (
        ElasticModel("linear", "P1 linear elasticity on the lattice triangles (small strain)", False),
        ElasticModel("neo-hookean", "the FEM's compressible neo-Hookean energy on the lattice triangles", True),
    )
}


def elastic_model(rule) -> ElasticModel | None:
    """The `ElasticModel` of an elastic `Rule`; None for the other rules."""
    if lookup(rule).weights != "stiffness":
        return None
    return ELASTIC_MODELS[rule.model]


def names() -> tuple[str, ...]:
    """The accepted rule names."""
    return tuple(REGISTRY)


def lookup(rule) -> RuleKind:
    """The `RuleKind` of a rule name or a `Rule`."""
    name = getattr(rule, "name", rule)
    try:
        return REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown rule {name!r}; accepted: {', '.join(REGISTRY)}") from None


def has_exact_equilibrium(case) -> bool:
    """Whether `equilibrium` solves the relaxed state of `case` directly:
    a linear rule and no fracture (bonds break along the path)."""
    return lookup(case.rule).exact_equilibrium and case.fracture is None


_UNUSED = {"K": 0.0, "K_scaling": "none", "anchored": True, "nu": None, "plane": None, "damping": None, "model": None}


def nu_range(plane: str) -> str:
    """The accepted nu of the elastic rule, as text."""
    return "-1 < nu <= 0.5" if plane == "stress" else "-1 < nu < 0.5"


def check(rule) -> dict:
    """Validate a `Rule` against its kind; return the defaults to fill in
    (field -> value). Raises ValueError naming the key and what is accepted.

    Plane stress admits nu up to 0.5 inclusive (the sheet thickens freely;
    lambda* = nu / (1 - nu^2) stays finite); plane strain needs nu < 0.5
    (lambda = nu / ((1 + nu)(1 - 2 nu)) diverges). Both need nu > -1.
    """
    spec = lookup(rule)
    for key, unused in _UNUSED.items():
        if key in spec.params:
            continue
        v = getattr(rule, key)
        if v != unused or (unused is True and v is not True):
            users = ", ".join(repr(n) for n, r in REGISTRY.items() if key in r.params)
            raise ValueError(f"rule.{key} = {v!r} is used only by rule {users}; got rule {spec.name!r}")
    fill = {}
    if spec.weights == "stiffness":
        plane = ELASTIC_PLANE if rule.plane is None else rule.plane
        if plane not in ("stress", "strain"):
            raise ValueError(f"unknown rule.plane {plane!r}; accepted: stress, strain")
        nu = ELASTIC_NU if rule.nu is None else rule.nu
        if isinstance(nu, bool) or not isinstance(nu, (int, float)) or not (
            -1 < nu < 0.5 or (plane == "stress" and nu == 0.5)
        ):
            raise ValueError(f"rule.nu = {nu!r} is outside the accepted range {nu_range(plane)} (plane {plane})")
        om = ELASTIC_DAMPING if rule.damping is None else rule.damping
        if isinstance(om, bool) or not isinstance(om, (int, float)) or not (0 < om < 2):
            raise ValueError(f"rule.damping = {om!r} is outside the accepted range 0 < damping < 2")
        model = next(iter(ELASTIC_MODELS)) if rule.model is None else rule.model
        if model not in ELASTIC_MODELS:
            raise ValueError(f"unknown rule.model {model!r}; accepted: {', '.join(ELASTIC_MODELS)}")
        fill = {"nu": float(nu), "plane": plane, "damping": float(om), "model": model}
    return fill


def elastic_stiffness(model: PBDModel):
    """The elastic rule's `elastic.Stiffness` on `model` (cached on the model)."""
    from . import elastic

    rule = model.case.rule
    key = (float(rule.nu), rule.plane)
    cache = _STIFFNESS.get(id(model))
    if cache is None or cache[0] is not model or cache[1] != key:
        cache = (model, key, elastic.stiffness(model, *key))
        _STIFFNESS[id(model)] = cache
        if len(_STIFFNESS) > 8:
            _STIFFNESS.pop(next(iter(_STIFFNESS)))
    return cache[2]


_STIFFNESS: dict[int, tuple] = {}
