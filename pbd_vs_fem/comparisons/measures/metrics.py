"""Disagreement between two site fields, and the gauge Poisson ratio.

Errors are normalised by a displacement scale, the largest leader
displacement of the case, so that they read as fractions of the imposed
motion. The gauge estimator fits a linear field to the displacements over
the gauge section by least squares and reads the strains off its gradient:
the same estimator on the PBD field and on the FEM field.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...geometry import Box

#: Below this fraction of the largest strain component, the loaded strain
#: counts as zero and the gauge ratio is undefined (NaN): e.g. under shear.
STRAIN_FLOOR = 1e-2
#: Below this fraction of the field's own strain scale (largest |u| over
#: the sites' extent), the whole gradient is round-off (a rigid motion).
RIGID_FLOOR = 1e-9


@dataclass(frozen=True)
class ErrorStats:
    """RMS and max of ``|u_a - u_b|`` over the sites, and per component,
    each divided by the displacement scale."""

    rms: float
    max: float
    rms_x: float
    rms_y: float
    max_x: float
    max_y: float


def rms_distance(u_a, u_b, scale: float) -> float:
    """``sqrt(mean |u_a - u_b|^2) / scale`` of two fields (M, 2) on the same sites."""
    d = np.asarray(u_a, dtype=float) - np.asarray(u_b, dtype=float)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))) / scale)


def displacement_error(u_a, u_b, scale: float) -> ErrorStats:
    """Normalised disagreement of two displacement fields (M, 2) on the same sites.

    ``rms = sqrt(mean |u_a - u_b|^2) / scale``, ``max = max |u_a - u_b| / scale``;
    the `_x`, `_y` entries do the same per component.
    """
    a, b = np.asarray(u_a, dtype=float), np.asarray(u_b, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"fields must both have shape (M, 2), got {a.shape} and {b.shape}")
    if len(a) == 0:
        raise ValueError("no sites to compare (the case has no follower sites)")
    if not (scale > 0 and np.isfinite(scale)):
        raise ValueError(f"displacement scale must be a positive number, got {scale!r} (do the leaders move?)")
    d = a - b
    n = np.hypot(d[:, 0], d[:, 1])
    ad = np.abs(d)
    return ErrorStats(
        rms=float(np.sqrt(np.mean(n * n)) / scale),
        max=float(n.max() / scale),
        rms_x=float(np.sqrt(np.mean(d[:, 0] ** 2)) / scale),
        rms_y=float(np.sqrt(np.mean(d[:, 1] ** 2)) / scale),
        max_x=float(ad[:, 0].max() / scale),
        max_y=float(ad[:, 1].max() / scale),
    )


def gauge_gradient(points, u, gauge: Box) -> np.ndarray:
    """Least-squares displacement gradient ``G[i, j] = du_i/dx_j`` (2, 2) over the gauge.

    Fits ``u = c + G (x - x_mean)`` to the sites inside `gauge`.
    """
    p = np.asarray(points, dtype=float)
    u = np.asarray(u, dtype=float)
    if p.shape != u.shape or p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points and u must both have shape (M, 2), got {p.shape} and {u.shape}")
    inside = gauge.contains(p)
    q = p[inside]
    if len(q) < 3:
        raise ValueError(
            f"the gauge section {gauge} holds {len(q)} sites; at least 3 (not collinear) are needed"
        )
    A = np.column_stack([np.ones(len(q)), q - q.mean(axis=0)])
    coef, *_ = np.linalg.lstsq(A, u[inside], rcond=None)
    if np.linalg.matrix_rank(A) < 3:
        raise ValueError(f"the sites in the gauge section {gauge} are collinear")
    return coef[1:].T


def nu_gauge(points, u, gauge: Box, axis: int = 0) -> float:
    """Apparent Poisson ratio ``-eps_lateral / eps_axial`` over the gauge section.

    `axis` is the loaded direction (0: x, 1: y). NaN when the axial strain
    is negligible against the strain (below `STRAIN_FLOOR` of it: e.g. a
    shear load) or the gradient is round-off against the field's own strain
    scale (a rigid motion), where the ratio means nothing.
    """
    if axis not in (0, 1):
        raise ValueError(f"axis must be 0 (x) or 1 (y), got {axis!r}")
    G = gauge_gradient(points, u, gauge)
    axial, lateral = G[axis, axis], G[1 - axis, 1 - axis]
    big = float(np.abs(0.5 * (G + G.T)).max())  # the strain: a rotation does not count
    p = np.asarray(points, dtype=float)
    ref = float(np.abs(np.asarray(u, dtype=float)).max(initial=0.0)) / max(float(np.ptp(p, axis=0).max()), 1e-300)
    if big <= RIGID_FLOOR * ref or abs(axial) <= STRAIN_FLOOR * big:
        return float("nan")
    return float(-lateral / axial)
