"""The paper's pseudo-energies.

PE1(t, j) = sum over the intact neighbours k of j of
(|x_k - x_j|(t) - |x_k - x_j|(0))^2; PE2(t, j) = |x_j(t) - x_j(t-1)|.
Frame sites have no neighbour list, so their PE1 is 0.
"""

from __future__ import annotations

import numpy as np


def pe1(model, positions: np.ndarray, broken: np.ndarray | None = None) -> np.ndarray:
    """PE1 (N,) of configuration `positions` (N, 2); `broken` (nnz,) bonds
    are left out of the sum."""
    nbh = model.neighbours
    x = np.asarray(positions, dtype=float)
    if x.shape != model.reference.shape:
        raise ValueError(f"positions must have shape {model.reference.shape}, got {x.shape}")
    d = x[nbh.indices] - x[nbh.rows]
    r = (np.hypot(d[:, 0], d[:, 1]) - nbh.length) ** 2
    if broken is not None:
        r = np.where(broken, 0.0, r)
    out = np.zeros(model.n_sites)
    out[: model.n_body] = np.bincount(nbh.rows, r, minlength=model.n_body)
    return out


def pe2(previous: np.ndarray, current: np.ndarray) -> np.ndarray:
    """PE2 (N,): how far each site moved between two consecutive steps."""
    a, b = np.asarray(previous, float), np.asarray(current, float)
    if a.shape != b.shape:
        raise ValueError(f"previous and current must have the same shape, got {a.shape} and {b.shape}")
    d = b - a
    return np.hypot(d[..., 0], d[..., 1])
