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

The registry (`REGISTRY`, `lookup`, `names`) holds one `RuleKind` per rule,
the plain data of `pbd_vs_fem.rule_kinds` with its operators: everything
else asks it what a rule is instead of comparing names.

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

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .. import rule_kinds
from ..rule_kinds import (  # noqa: F401  (the registry's plain data, read here by its engine side)
    ELASTIC_DAMPING,
    ELASTIC_NU,
    ELASTIC_PLANE,
    check,
    elastic_model,
    has_exact_equilibrium,
    names,
    nu_range,
)
from . import elastic
from .model import Neighbourhood, PBDModel, prescribed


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
class RuleKind(rule_kinds.RuleKind):
    """A rule's kind (`rule_kinds.RuleKind`, its plain data) with its
    operators on a model."""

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


#: The rules, in listing order: the plain registry's kinds with their operators.
REGISTRY: dict[str, RuleKind] = {n: RuleKind(**dataclasses.asdict(k)) for n, k in rule_kinds.REGISTRY.items()}


def lookup(rule) -> RuleKind:
    """The `RuleKind` (with its operators) of a rule name or a `Rule`."""
    return REGISTRY[rule_kinds.lookup(rule).name]


def elastic_stiffness(model: PBDModel):
    """The elastic rule's `elastic.Stiffness` on `model` (cached on the model)."""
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
