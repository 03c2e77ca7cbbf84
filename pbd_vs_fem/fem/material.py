"""The one place where (E, nu, plane) becomes Lamé constants.

A 2D isotropic material has in-plane stress ``sigma = lam tr(eps) I + 2 mu eps``
with the *effective* 2D constants returned by `lame_parameters`. Written
here rather than taken from ``skfem.models.elasticity.plane_stress``, whose
return convention changed in scikit-fem 12.0.2.

Plane stress admits any nu in (-1, 1): a 2D material with nu >= 0.5 has no
3D parent in plane stress, but its constants are those of a plane-strain
material with nu / (1 + nu), so the 2D problem is well posed. Plane strain
needs a 3D material, nu in (-1, 0.5).
"""

from __future__ import annotations

import math

from ..case import NU_INTERVALS, PLANES


def _check(E, nu, plane) -> None:
    if plane not in PLANES:
        raise ValueError(f"unknown plane {plane!r}; accepted: {', '.join(PLANES)}")
    if isinstance(E, bool) or not isinstance(E, (int, float)) or not (E > 0) or not math.isfinite(E):
        raise ValueError(f"Young's modulus E must be a positive number, got {E!r}")
    if isinstance(nu, bool) or not isinstance(nu, (int, float)) or not math.isfinite(nu):
        raise ValueError(f"Poisson ratio nu must be a number, got {nu!r}")
    lo, hi = NU_INTERVALS[plane]
    if not (lo < nu < hi):
        raise ValueError(f"Poisson ratio nu = {nu!r} is outside ({lo:g}, {hi:g}) accepted for plane {plane}")


def lame_parameters(E: float, nu: float, plane: str = "stress") -> tuple[float, float]:
    """Effective 2D Lamé constants (lam, mu) of an isotropic material.

    Plane stress: ``lam = E nu / (1 - nu^2)``; plane strain:
    ``lam = E nu / ((1 + nu)(1 - 2 nu))``; both ``mu = E / (2 (1 + nu))``.
    """
    _check(E, nu, plane)
    mu = E / (2.0 * (1.0 + nu))
    if plane == "stress":
        return E * nu / (1.0 - nu * nu), mu
    return E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)), mu


def lame_3d(E: float, nu: float) -> tuple[float, float]:
    """3D Lamé constants (lam, mu); nu in (-1, 0.5)."""
    return lame_parameters(E, nu, "strain")


def neo_hookean_constants(E: float, nu: float, plane: str = "stress") -> tuple[float, float, bool]:
    """Constants (lam, mu, condense) of the compressible neo-Hookean model.

    `condense` says whether the out-of-plane stretch is solved locally
    (plane stress of a 3D material, nu < 0.5). Plane strain uses the 3D
    constants with unit out-of-plane stretch. Plane stress with nu >= 0.5
    has no 3D parent; it is then the 2D neo-Hookean material with the 2D
    constants of `lame_parameters` (plane-strain kinematics), whose
    small-strain limit is still the linear plane-stress model with nu.
    """
    _check(E, nu, plane)
    if plane == "strain":
        lam, mu = lame_3d(E, nu)
        return lam, mu, False
    if nu < 0.5:
        lam, mu = lame_3d(E, nu)
        return lam, mu, True
    lam, mu = lame_parameters(E, nu, "stress")
    return lam, mu, False
