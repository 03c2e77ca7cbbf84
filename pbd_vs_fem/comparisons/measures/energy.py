"""Energy scale: total pseudo-energy PE1 against FEM strain energy.

Imposed displacement makes the FEM field independent of E, and its strain
energy proportional to E; at E = 1 the ratio ``sum PE1 / W_fem`` is the
Young's modulus (in PE1 units) that would make the continuum store what the
lattice stores. A ratio that stays constant along the load history means
one stiffness mapping holds; a drifting one means none does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...pbd.model import FOLLOWER, LEADER


def total_pe1(pe1, kind) -> np.ndarray:
    """Total PE1 of the body (leaders and followers; the frame excluded).

    `pe1` is (N,) or (S, N); returns a float or (S,). Every bond is counted
    from both ends, as the per-site definition of PE1 does.
    """
    pe1 = np.asarray(pe1, dtype=float)
    body = np.isin(np.asarray(kind), (LEADER, FOLLOWER))
    return pe1[..., body].sum(axis=-1)


@dataclass(frozen=True)
class EnergyScale:
    """PE1 against FEM strain energy (E = 1) at each load level.

    `ratio` = `pe1` / `fem`; `mean` its mean; `spread` = (max − min) / mean,
    0 for a constant ratio. Levels where the FEM energy vanishes (no load)
    are left out.
    """

    steps: np.ndarray
    pe1: np.ndarray
    fem: np.ndarray
    ratio: np.ndarray
    mean: float
    spread: float


def energy_scale(steps, pe1_totals, fem_energies, floor: float = 0.0) -> EnergyScale:
    """The energy ratio along a load history (each argument (S,)).

    Levels whose FEM energy is at most `floor` (or round-off against the
    largest) are left out: a rigid motion stores nothing to compare with.
    """
    s = np.asarray(steps)
    p = np.asarray(pe1_totals, dtype=float)
    w = np.asarray(fem_energies, dtype=float)
    if not (s.shape == p.shape == w.shape) or s.ndim != 1:
        raise ValueError(f"steps, pe1_totals and fem_energies must be (S,) alike, got {s.shape}, {p.shape}, {w.shape}")
    keep = (w > 1e-14 * max(float(np.abs(w).max(initial=0.0)), 1e-300)) & (w > floor)
    s, p, w = s[keep], p[keep], w[keep]
    if len(w) == 0:
        nan = float("nan")
        return EnergyScale(s, p, w, p, nan, nan)
    r = p / w
    mean = float(r.mean())
    spread = float((r.max() - r.min()) / mean) if mean != 0 else float("nan")
    return EnergyScale(s, p, w, r, mean, spread)
