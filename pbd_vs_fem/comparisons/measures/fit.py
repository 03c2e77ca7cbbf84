"""The Poisson ratio of the isotropic continuum closest to a PBD field.

``nu_fit`` minimises the RMS displacement error between the PBD field and
the FEM solution at ν over the open interval of 2D materials, (−1, 1). A
coarse scan of the error (kept: it is the error curve the report plots)
brackets the minimum; a bounded scalar minimisation (Brent,
`scipy.optimize.minimize_scalar(method="bounded")`) then refines it inside
the bracket, so a second, shallower local minimum elsewhere cannot capture
the search.

Where the scan's best point is its end, the bound is evaluated, and a
point 2 (sqrt(eps) |ν| + xatol / 3) inside it (SciPy's stopping distance):
an error still falling there has its minimiser at the bound to within
`xatol`, in two evaluations (Brent's golden-section steps took a dozen to
close on a bound: shear_square 18 refinement steps against 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import minimize_scalar

#: The search interval: inside (−1, 1), away from the degenerate ends where
#: the shear (ν → −1) or the bulk (ν → 1) modulus of the 2D material
#: vanishes against the other.
NU_BOUNDS = (-0.99, 0.99)
#: An error curve whose range is below this fraction of its values is flat.
FLAT = 1e-9
#: The default coarse scan.
NU_SCAN = tuple(np.round(np.linspace(-0.9, 0.9, 13), 10))


@dataclass(frozen=True)
class NuFit:
    """Result of `fit_nu`: the best `nu`, the error left there, and every
    evaluated point of the error curve (sorted by ν). `identifiable` is
    False when the curve is flat (the FEM field does not depend on ν, e.g.
    a rigid motion): `nu` is then NaN."""

    nu: float
    error_rms: float
    curve_nu: np.ndarray
    curve_error: np.ndarray
    evaluations: int
    converged: bool
    identifiable: bool = True


#: SciPy's bounded search stops within 2 (sqrt(eps) |x| + xatol / 3) of its minimiser.
_SQRT_EPS = float(np.sqrt(np.finfo(float).eps))


def fit_nu(
    error_of_nu: Callable[[float], float],
    *,
    scan=NU_SCAN,
    bounds=NU_BOUNDS,
    xatol: float = 1e-4,
) -> NuFit:
    """Minimise `error_of_nu` over ν in `bounds`.

    Parameters
    ----------
    error_of_nu : callable
        ν -> RMS error (normalised) of the PBD field against FEM at ν.
    scan : sequence of float
        The coarse scan (inside `bounds`) that brackets the minimum.
    bounds : (float, float)
        Search interval, a sub-interval of (−1, 1).
    xatol : float
        Absolute tolerance on ν of the bounded minimisation.
    """
    lo, hi = map(float, bounds)
    if not (-1.0 < lo < hi < 1.0):
        raise ValueError(f"bounds must satisfy -1 < lo < hi < 1, got {bounds!r}")
    grid = np.unique(np.asarray(scan, dtype=float))
    if len(grid) < 2 or grid[0] < lo or grid[-1] > hi:
        raise ValueError(f"scan must hold at least 2 values within {bounds!r}, got {scan!r}")
    cache: dict[float, float] = {}

    def f(nu: float) -> float:
        nu = float(nu)
        if nu not in cache:
            e = float(error_of_nu(nu))
            cache[nu] = e if np.isfinite(e) else np.inf
        return cache[nu]

    errs = np.array([f(v) for v in grid])
    i = int(np.argmin(errs))
    a = lo if i == 0 else grid[i - 1]
    b = hi if i == len(grid) - 1 else grid[i + 1]
    x, fx = float(grid[i]), float(errs[i])
    converged = None
    edge = hi if (i == len(grid) - 1 and x < hi) else lo if (i == 0 and x > lo) else None
    if edge is not None:  # the scan's best is its end point: the bound itself may be the minimum
        fe = f(edge)
        if fe <= fx:
            inward = -1.0 if edge == hi else 1.0
            if f(edge + inward * 2.0 * (_SQRT_EPS * abs(edge) + xatol / 3.0)) > fe:
                converged = True  # still falling at the bound: the minimiser lies within xatol of it
            else:  # a minimum just inside: bracketed by the scan's end and the bound
                a, b = (x, edge) if edge == hi else (edge, x)
    if converged is None:
        res = minimize_scalar(f, bounds=(a, b), method="bounded", options={"xatol": xatol})
        converged = bool(res.success)
    best = min(cache, key=cache.get)
    nus = np.array(sorted(cache))
    curve = np.array([cache[v] for v in nus])
    fin = curve[np.isfinite(curve)]
    flat = len(fin) == 0 or float(np.ptp(fin)) <= FLAT * max(float(fin.max()), 1e-300)
    return NuFit(
        nu=float("nan") if flat else float(best),
        error_rms=float(cache[best]),
        curve_nu=nus,
        curve_error=curve,
        evaluations=len(cache),
        converged=converged,
        identifiable=not flat,
    )

