"""The loading history: how far the relaxation lags the quasi-static answer.

Each saved PBD step is set against the quasi-static FEM solution at that
step's leader displacement (what a continuum would show if it had time to
settle) and, for the rules with an exact fixed point, against the PBD
equilibrium at the same leader displacement (how far the relaxation still
is from its own answer). The exact equilibrium is the curve's end point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


def _rms_max(d: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    n = np.hypot(d[..., 0], d[..., 1])
    return np.sqrt(np.mean(n * n, axis=-1)) / scale, n.max(axis=-1) / scale


@dataclass(frozen=True)
class LagCurve:
    """Per saved step (S,): the error against quasi-static FEM (`error_rms`,
    `error_max`) and the distance to the PBD equilibrium at the same leader
    displacement (`lag_rms`, `lag_max`; NaN where no exact equilibrium
    exists), all divided by the case's largest leader displacement.
    `end_error_rms` is the exact equilibrium's error against FEM."""

    steps: np.ndarray
    leader_displacement: np.ndarray
    error_rms: np.ndarray
    error_max: np.ndarray
    lag_rms: np.ndarray
    lag_max: np.ndarray
    end_error_rms: float

    def summary(self) -> dict:
        """A few numbers for metrics.json."""
        out = {
            "lag_steps": [int(s) for s in self.steps],
            "lag_error_rms": [float(v) for v in self.error_rms],
            "lag_distance_rms": [None if not np.isfinite(v) else float(v) for v in self.lag_rms],
            "lag_end_error_rms": float(self.end_error_rms),
        }
        if len(self.steps):
            out["lag_final_step"] = int(self.steps[-1])
            out["lag_final_error_rms"] = float(self.error_rms[-1])
            out["lag_final_distance_rms"] = (
                float(self.lag_rms[-1]) if np.isfinite(self.lag_rms[-1]) else None
            )
        return out


def lag_curve(
    steps,
    leader_displacement,
    u_pbd,
    u_fem,
    scale: float,
    *,
    u_equilibrium: Optional[np.ndarray] = None,
    end_error_rms: float = float("nan"),
) -> LagCurve:
    """Build the lag curve from stacked follower displacements.

    Parameters
    ----------
    steps : (S,) saved step numbers
    leader_displacement : (S,) largest leader displacement at each step
    u_pbd, u_fem : (S, M, 2) PBD followers and quasi-static FEM at their sites
    scale : normaliser (the case's largest leader displacement)
    u_equilibrium : (S, M, 2), optional, PBD equilibrium at each step's load
    end_error_rms : the exact equilibrium's error against FEM
    """
    a, b = np.asarray(u_pbd, dtype=float), np.asarray(u_fem, dtype=float)
    s = np.asarray(steps)
    if a.shape != b.shape or a.ndim != 3 or a.shape[0] != len(s):
        raise ValueError(f"u_pbd {a.shape} and u_fem {b.shape} must both be (S={len(s)}, M, 2)")
    if not (scale > 0):
        raise ValueError(f"scale must be > 0, got {scale!r}")
    e_rms, e_max = _rms_max(a - b, scale)
    if u_equilibrium is None:
        l_rms = l_max = np.full(len(s), np.nan)
    else:
        q = np.asarray(u_equilibrium, dtype=float)
        if q.shape != a.shape:
            raise ValueError(f"u_equilibrium {q.shape} must have the shape of u_pbd {a.shape}")
        l_rms, l_max = _rms_max(a - q, scale)
    return LagCurve(s, np.asarray(leader_displacement, dtype=float), e_rms, e_max, l_rms, l_max, float(end_error_rms))
