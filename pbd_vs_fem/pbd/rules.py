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
  configuration is u_j(t-1) for a follower) plus a source term.

Row weights: `barycentre` and `poisson` weigh every vote equally;
`distance_weighted` by the current distance |x_k - x_j| (for a fictitious
point, s |e_jk|). The `poisson` rule adds y_j += K * u_x,j * da_j after the
barycentre; that coupling is applied by the engine (`poisson_coupling`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..case import RULES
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
    if name not in RULES:
        raise ValueError(f"unknown rule {name!r}; accepted: {', '.join(RULES)}")
    if name != "distance_weighted":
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
) -> np.ndarray | None:
    """Write the normalised weights into `data` (in place); return the source.

    Returns the source term (n_body, 2), or None where it is zero (anchored
    votes and no broken bond), so the engine can skip it.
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
        data[lay.diag_pos] = np.bincount(nbh.rows, w * broken, minlength=n) if anybroken else 0.0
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


def barycentre(model: PBDModel, anchored: bool = True, broken=None, s: float = 1.0):
    """The barycentre rule: the mean of the votes. Returns ``(W, c)``."""
    return operator(model, "barycentre", anchored, None, broken, s)


def distance_weighted(model: PBDModel, u: np.ndarray, anchored: bool = True, broken=None, s: float = 1.0):
    """Votes weighted by the current distance |x_k - x_j| in configuration
    ``x0 + u``. Returns ``(W, c)``."""
    return operator(model, "distance_weighted", anchored, u, broken, s)


def poisson(model: PBDModel, anchored: bool = True, broken=None, s: float = 1.0):
    """The Poisson rule's barycentre part ``(W, c)``; the lateral coupling
    y_j += K u_x,j da_j is `poisson_coupling`."""
    return operator(model, "poisson", anchored, None, broken, s)


def poisson_coupling(model: PBDModel, u_body: np.ndarray, K: float) -> None:
    """Apply y_j += K * (x_j - x0_j) * da_j to body displacements (in place)."""
    u_body[:, 1] += K * model.da * u_body[:, 0]
