"""Fracture: bonds that break for good, and the fictitious points that
replace broken neighbours.

A bond j-k breaks, for both ends, the first step its length in the
intermediate configuration exceeds the threshold of its shell. In j's rule
the broken neighbour k is then replaced by a fictitious point; fictitious
points are never sites (not moved, not drawn). The operator side (diagonal
weight plus source term) lives in `rules.fill`.

Readings of the paper (`Fracture` fields, docs/model.md):

- `distance`: the bond measure compared with the threshold, "euclidean"
  |d|, "squared" |d|^2 or "manhattan" |dx| + |dy| (Mathematica's
  DistanceFunction options);
- `fictitious`: "neutral" places the point at x_j(t-1) + s e_jk (it moves
  with j), "reference" at x0_j + s e_jk (s = 1: k's reference position);
- `leader_bonds`: False keeps every bond with a leader at one end intact.

A frame site never stands in a crack: once the body sites it follows come
apart, it follows the side it is still bonded to (`frame_operator`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..case import DISTANCES
from .model import Neighbourhood, PBDModel


def thresholds(model: PBDModel) -> np.ndarray:
    """Breaking length (nnz,) of every bond: the first-shell threshold, or
    the second-shell one (which defaults to the first when not given);
    infinite for bonds to a leader when ``leader_bonds`` is False."""
    f = model.case.fracture
    if f is None:
        return np.full(model.neighbours.nnz, np.inf)
    t1 = float(f.first_shell)
    t2 = float(f.second_shell) if f.second_shell is not None else t1
    nbh = model.neighbours
    t = np.where(nbh.shell == 1, t1, t2)
    if not f.leader_bonds:
        lead = model.leader_region >= 0
        t = np.where(lead[nbh.rows] | lead[nbh.indices], np.inf, t)
    return t


def bond_distance(nbh: Neighbourhood, u: np.ndarray, distance: str = "euclidean", bonds=None) -> np.ndarray:
    """The measure (nnz,) of every bond in configuration ``x0 + u`` (N, 2)
    that the fracture test compares with the threshold; of `bonds` only
    (an index array) where given, each the same number as in the whole."""
    if distance not in DISTANCES:
        raise ValueError(f"unknown fracture.distance {distance!r}; accepted: {', '.join(DISTANCES)}")
    ux, uy = u[:, 0], u[:, 1]  # contiguous rows when u is the engine's (2, N) array transposed
    cols, rows, vx, vy = nbh.indices, nbh.rows, nbh.vector[:, 0], nbh.vector[:, 1]
    if bonds is not None:
        cols, rows, vx, vy = cols[bonds], rows[bonds], vx[bonds], vy[bonds]
    dx = np.take(ux, cols)
    dx -= np.take(ux, rows)
    dx += vx
    dy = np.take(uy, cols)
    dy -= np.take(uy, rows)
    dy += vy
    if distance == "euclidean":
        return np.hypot(dx, dy)
    if distance == "squared":
        return dx * dx + dy * dy
    return np.abs(dx) + np.abs(dy)


def newly_broken(
    nbh: Neighbourhood, u_int: np.ndarray, broken: np.ndarray, threshold: np.ndarray, distance: str = "euclidean"
) -> np.ndarray:
    """Bonds (nnz,) that break at this step: intact, whose `distance` in the
    intermediate configuration ``x0 + u_int`` (N, 2) exceeds their
    threshold, and the reverse bonds of those."""
    return _with_reverse(nbh, ~broken & (bond_distance(nbh, u_int, distance) > threshold), broken)


def _with_reverse(nbh: Neighbourhood, hit: np.ndarray, broken: np.ndarray) -> np.ndarray:
    """`hit` (nnz,) with the reverse bond of each hit bond, less the bonds
    already `broken`."""
    if hit.any():
        p = nbh.partner[hit]
        hit[p[p >= 0]] = True
        hit &= ~broken
    return hit


class BondTest:
    """`newly_broken` of a run, step after step, measuring only the bonds
    that could break: the same bonds break at the same steps.

    A bond's measure moves between two configurations by at most the
    relative motion of its two ends, which is at most the spread (max - min,
    per component) of the sites' displacements since then. At a step where
    every bond is measured, the bonds within `margin` of their threshold
    are noted; at later steps, while that spread (plus a rounding slack)
    stays under `margin`, the other bonds provably stay below their
    threshold and only the noted ones are measured. A spread past `margin`
    (the pull of a clamp, a bond breaking) measures every bond again. The
    squared distance is bounded through its square root.

    Parameters
    ----------
    nbh, threshold, distance : as `newly_broken` takes them
    margin : the distance from its threshold within which a bond is noted,
        as a share of the least distance between a bond's reference measure
        and its threshold (between their square roots for the squared
        distance): 0.5, half the way from rest to breaking, measures 103 of
        the 2650 steps of astm_rect_centred_cn5_fracture whole
    """

    def __init__(self, nbh: Neighbourhood, threshold: np.ndarray, distance: str = "euclidean", margin: float = 0.5):
        self.nbh, self.threshold, self.distance = nbh, np.asarray(threshold, dtype=float), distance
        rest = bond_distance(nbh, np.zeros_like(nbh.reference), distance)
        self._limit = np.sqrt(self.threshold) if distance == "squared" else self.threshold
        finite = np.isfinite(self._limit)
        room = self._limit[finite] - (np.sqrt(rest[finite]) if distance == "squared" else rest[finite])
        self.margin = margin * max(float(room.min(initial=np.inf)), 0.0)
        self._scale = float(self._limit[finite].max(initial=0.0)) + float(np.abs(nbh.vector).max(initial=0.0))
        self._u0 = None  # (2, N) the displacements at the last step every bond was measured
        self._measure = None  # (nnz,) every bond's measure then
        self._near = None  # the bonds noted then (found at the first step that uses them)
        self.measured_all = 0  # steps at which every bond was measured

    def __call__(self, u_int: np.ndarray, broken: np.ndarray) -> np.ndarray:
        """Bonds (nnz,) that break at this step in ``x0 + u_int`` (N, 2)."""
        if not self._within_margin(u_int):
            return self._measure_all(u_int, broken)
        near = self._noted(broken)
        over = near[bond_distance(self.nbh, u_int, self.distance, near) > self.threshold[near]]
        hit = np.zeros(len(broken), dtype=bool)
        hit[over] = True
        return _with_reverse(self.nbh, hit, broken)

    def _measure_all(self, u_int, broken) -> np.ndarray:
        m = bond_distance(self.nbh, u_int, self.distance)
        self._u0 = np.array(u_int.T)
        self._umax = float(np.abs(self._u0).max(initial=0.0))
        self._measure, self._near = m, None
        self.measured_all += 1
        return _with_reverse(self.nbh, ~broken & (m > self.threshold), broken)

    def _within_margin(self, u_int) -> bool:
        """Whether no bond outside the noted ones can have reached its threshold."""
        if self._u0 is None:
            return False
        d = u_int.T - self._u0  # (2, N): each component's motion, one contiguous row
        hi, lo = d.max(axis=1, initial=0.0), d.min(axis=1, initial=0.0)
        rx, ry = hi - lo
        motion = rx + ry if self.distance == "manhattan" else float(np.hypot(rx, ry))
        # far above the rounding of the measures at both steps (for the squared distance, above its square root)
        slack = 1e-6 * (1.0 + self._scale + 2.0 * (self._umax + max(hi.max(), -lo.min())))
        return motion + slack < self.margin  # False also for a spread that is not finite

    def _noted(self, broken) -> np.ndarray:
        """The intact bonds within the margin of their threshold at the last full measure."""
        if self._near is None:
            m = self._measure if self.distance != "squared" else np.sqrt(self._measure)
            self._near = np.flatnonzero(~(self._limit - m > self.margin))  # a measure that is not finite too
        # filtered, not narrowed: the answer is a function of (u_int, broken)
        # alone, whichever run's broken set the caller hands in
        return self._near[~broken[self._near]]


def fictitious_points(model: PBDModel, previous: np.ndarray, broken: np.ndarray) -> np.ndarray:
    """Positions (n_broken, 2) of the fictitious points standing in for the
    broken bonds (in bond order), given the positions at t-1 (N, 2)."""
    f = model.case.fracture
    s = float(f.s) if f is not None else 1.0
    nbh = model.neighbours
    b = np.flatnonzero(broken)
    base = model.reference if (f is not None and f.fictitious == "reference") else np.asarray(previous)
    return base[nbh.rows[b]] + s * nbh.vector[b]


def has_shared_frame(model: PBDModel) -> bool:
    """Whether some frame site follows more than one body site (so a crack
    between them could leave it in the gap)."""
    F = model.frame_matrix
    return bool(F.nnz) and bool((np.diff(F.indptr) > 1).any())


def frame_operator(model: PBDModel, broken: np.ndarray) -> sp.csr_matrix:
    """The frame operator (n_frame, n_body) once bonds `broken` (nnz,) are
    broken.

    A frame site that follows several body sites (a corner, or a row of the
    centred rectangular lattice) keeps following only those still together
    with its anchor: the assigned site whose piece (connected component of
    intact bonds) holds the most intact bonds to the frame site (ties: the
    lowest site number). Two assigned sites are together when the bond
    between them is intact, or, where they share no bond, when they lie in
    the same piece.
    """
    F = model.frame_matrix.tocsr()
    nb, nbh = model.n_body, model.neighbours
    if not broken.any() or not has_shared_frame(model):
        return F
    cnt = np.diff(F.indptr)
    f_of = np.repeat(np.arange(F.shape[0]), cnt)
    j_of = F.indices.astype(np.int64)
    indptr = np.asarray(nbh.indptr, dtype=np.int64)
    idx = nbh.indices
    # the pieces: the intact body-body bonds, taken in the neighbour list's
    # own CSR order (no COO, no bond-long index arrays)
    body_bond = (idx < nb) & ~broken
    before = np.zeros(len(idx) + 1, dtype=np.int64)
    np.cumsum(body_bond, out=before[1:])
    G = sp.csr_matrix((np.ones(int(before[-1])), idx[body_bond], before[indptr]), shape=(nb, nb))
    _, label = connected_components(G, directed=False)
    # intact bonds from each piece to each frame site (the few bonds into the frame)
    tf = np.flatnonzero(idx >= nb)
    tf = tf[~broken[tf]]
    tf_row = np.searchsorted(indptr, tf, side="right") - 1
    nl = int(label.max()) + 1
    key = (idx[tf].astype(np.int64) - nb) * nl + label[tf_row]
    ukey, ucount = np.unique(key, return_counts=True)
    ek = f_of * nl + label[j_of]
    if len(ukey):
        pos = np.minimum(np.searchsorted(ukey, ek), len(ukey) - 1)
        score = np.where(ukey[pos] == ek, ucount[pos], 0)
    else:  # no intact bond to any frame site
        score = np.zeros(len(ek), dtype=np.int64)
    # anchor of each frame row: highest score, then lowest site
    order = np.lexsort((j_of, -score, f_of))
    first = np.ones(len(order), bool)
    first[1:] = f_of[order][1:] != f_of[order][:-1]
    anchor = np.empty(F.shape[0], np.int64)
    anchor[f_of[order][first]] = j_of[order][first]
    a = anchor[f_of]
    # is the bond a-j there (in a's row of the neighbour list), and intact?
    deg = indptr[a + 1] - indptr[a]
    slot = indptr[a][:, None] + np.arange(max(int(deg.max()), 1))[None, :]
    inside = np.arange(slot.shape[1])[None, :] < deg[:, None]
    slot = np.where(inside, slot, 0)
    hit = inside & (idx[slot] == j_of[:, None])
    bonded = hit.any(axis=1)
    intact = bonded & ~broken[slot[np.arange(len(a)), hit.argmax(axis=1)]]
    keep = (j_of == a) | intact | (~bonded & (label[j_of] == label[a]))
    kc = np.bincount(f_of[keep], minlength=F.shape[0])
    return sp.csr_matrix((1.0 / kc[f_of[keep]], (f_of[keep], j_of[keep])), shape=F.shape)
