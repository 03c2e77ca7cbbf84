"""The Poisson ratio of the isotropic continuum closest to a PBD field.

``nu_fit`` minimises the RMS displacement error between the PBD field and
the FEM solution at ν over the open interval of 2D materials, (−1, 1). A
coarse scan of the error (kept: it is the error curve the report plots)
brackets the minimum; Brent's bounded minimisation (golden section and
parabolic steps, `brent_bounded`) then refines it inside the bracket, so a
second, shallower local minimum elsewhere cannot capture the search.

The refinement starts from what the scan already knows: the scan's best
point and its two neighbours give the first parabola, so no evaluation is
spent re-discovering the bracket (SciPy's ``minimize_scalar(method=
"bounded")`` starts at a golden-section point of the bracket instead).
It stops as SciPy's does: when the bracket around the best point is within
2 (sqrt(eps) |ν| + xatol / 3) on each side, so the minimiser of a
unimodal error lies within `xatol` of the returned ν. Where the scan's best
point is its end, the bound is evaluated, and a point that distance inside
it: an error still falling there has its minimiser at the bound to the
same precision, in two evaluations (Brent's golden-section steps took a
dozen to close on a bound). Measured on the
catalogue's comparisons: 5 instead of 7 refinement steps on astm_square
(ν_fit moves by 1.3e-5), 5 instead of 7 on astm_square_poisson, 2
instead of 18 where the minimum is at the bound (shear_square); each step
is one FEM factorisation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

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
    # the scan's neighbours of its best point seed the first parabola
    known = [(errs[j], grid[j]) for j in (i - 1, i + 1) if 0 <= j < len(grid)]
    converged = None
    edge = hi if (i == len(grid) - 1 and x < hi) else lo if (i == 0 and x > lo) else None
    if edge is not None:  # the scan's best is its end point: the bound itself may be the minimum
        fe = f(edge)
        known.append((fe, edge))
        if fe <= fx:
            inward = -1.0 if edge == hi else 1.0
            probe = edge + inward * 2.0 * (_SQRT_EPS * abs(edge) + xatol / 3.0)
            fp = f(probe)
            if fp > fe:  # still falling at the bound: the minimiser lies between probe and bound
                converged = True
            else:  # a minimum just inside: bracketed by the scan's end and the bound
                a, b = (x, edge) if edge == hi else (edge, x)
                known = [(fe, edge), (fx, x)]
                x, fx = probe, fp
    if converged is None:
        converged = brent_bounded(f, a, b, x, fx, known, xatol=xatol)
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


_SQRT_EPS = math.sqrt(2.2e-16)
_GOLDEN = 0.5 * (3.0 - math.sqrt(5.0))


def brent_bounded(f: Callable[[float], float], a: float, b: float, x: float, fx: float, known=(),
                  xatol: float = 1e-4, maxfun: int = 500) -> bool:
    """Brent's minimisation of `f` on [a, b] (golden section and parabolic
    steps, as SciPy's ``fminbound``), from the point `x` inside with value
    `fx` no larger than at the points of `known`, (value, point) pairs
    already evaluated (the nearest two seed the first parabola).

    Stops when the bracket around the best point found is within
    2 (sqrt(eps) |x| + xatol / 3) of it on each side; returns whether that
    happened within `maxfun` evaluations. The points are `f`'s to record
    (`fit_nu` caches them).
    """
    a, b, x, fx = float(a), float(b), float(x), float(fx)
    if not a <= x <= b:
        raise ValueError(f"x must lie in [a, b] = [{a}, {b}], got {x}")
    seeds = sorted((float(fv), float(v)) for fv, v in known)[:2]
    if seeds:
        (fw, w), (fv, v) = seeds[0], seeds[-1]
        # the last two steps as long as the bracket: the parabola through
        # the seeds is tried at once, and the one after it too
        e = d = b - a
    else:
        w = v = x
        fw = fv = fx
        e = d = 0.0
    for _ in range(maxfun):
        xm = 0.5 * (a + b)
        tol1 = _SQRT_EPS * abs(x) + xatol / 3.0
        tol2 = 2.0 * tol1
        if abs(x - xm) <= tol2 - 0.5 * (b - a):
            return True
        golden = True
        if abs(e) > tol1:
            r = (x - w) * (fx - fv)
            q = (x - v) * (fx - fw)
            p = (x - v) * q - (x - w) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            e_prev, e = e, d
            if abs(p) < abs(0.5 * q * e_prev) and q * (a - x) < p < q * (b - x):
                d = p / q  # the parabola's vertex, kept off the ends by tol2
                if (x + d) - a < tol2 or b - (x + d) < tol2:
                    d = tol1 if xm >= x else -tol1
                golden = False
        if golden:
            e = (a - x) if x >= xm else (b - x)
            d = _GOLDEN * e
        u = x + (d if abs(d) >= tol1 else math.copysign(tol1, d) if d != 0.0 else tol1)
        fu = float(f(u))
        if fu <= fx:
            if u >= x:
                a = x
            else:
                b = x
            v, fv, w, fw, x, fx = w, fw, x, fx, u, fu
        else:
            if u < x:
                a = u
            else:
                b = u
            if fu <= fw or w == x:
                v, fv, w, fw = w, fw, u, fu
            elif fu <= fv or v == x or v == w:
                v, fv = u, fu
    return False
