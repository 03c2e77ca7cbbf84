"""Fracture: bonds that break for good, and the fictitious points that
replace broken neighbours.

A bond j-k breaks, for both ends, the first step its length in the
intermediate configuration exceeds the threshold of its shell. In j's rule
the broken neighbour k is then replaced by the fictitious point
x_j(t-1) + s (x0_k - x0_j); fictitious points are never sites (not moved,
not drawn). The operator side (diagonal weight plus source term) lives in
`rules.fill`.
"""

from __future__ import annotations

import numpy as np

from .model import Neighbourhood, PBDModel
from .rules import bond_lengths


def thresholds(model: PBDModel) -> np.ndarray:
    """Breaking length (nnz,) of every bond: the first-shell threshold, or
    the second-shell one (which defaults to the first when not given)."""
    f = model.case.fracture
    if f is None:
        return np.full(model.neighbours.nnz, np.inf)
    t1 = float(f.first_shell)
    t2 = float(f.second_shell) if f.second_shell is not None else t1
    return np.where(model.neighbours.shell == 1, t1, t2)


def newly_broken(nbh: Neighbourhood, u_int: np.ndarray, broken: np.ndarray, threshold: np.ndarray) -> np.ndarray:
    """Bonds (nnz,) that break at this step: intact, longer than their
    threshold in the intermediate configuration ``x0 + u_int`` (N, 2), and
    the reverse bonds of those."""
    hit = ~broken & (bond_lengths(nbh, u_int) > threshold)
    if hit.any():
        p = nbh.partner[hit]
        hit[p[p >= 0]] = True
        hit &= ~broken
    return hit


def fictitious_points(model: PBDModel, previous: np.ndarray, broken: np.ndarray) -> np.ndarray:
    """Positions (n_broken, 2) of the fictitious points standing in for the
    broken bonds (in bond order), given the positions at t-1 (N, 2)."""
    f = model.case.fracture
    s = float(f.s) if f is not None else 1.0
    nbh = model.neighbours
    b = np.flatnonzero(broken)
    return np.asarray(previous)[nbh.rows[b]] + s * nbh.vector[b]
