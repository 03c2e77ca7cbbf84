"""The compressible neo-Hookean strain energy of 2x2 deformation gradients.

``W = mu/2 (tr C - 3) - mu ln J + lam/2 (ln J)^2``, C = F^T F the 3D right
Cauchy-Green tensor of F = diag(F2, l3). In plane strain l3 = 1, so
``tr C - 3 = tr C2 - 2`` and this is the design card's
``W = mu/2 (tr C - 2) - mu ln J + lam/2 (ln J)^2``. In plane stress the
out-of-plane stretch l3 is the root of ``dW/dl3 = 0``,
``mu (l3^2 - 1) + lam ln(J2 l3) = 0``, and the tangent is condensed
consistently. The constants at E = 1 are those of the FEM's neo-Hookean
model (3D Lamé constants; a plane-stress sheet with nu = 0.5 has no 3D
parent and is the 2D material with the 2D constants), so the small-strain
limit is linear elasticity with the same (nu, plane).

This is the energy both engines use: the FEM (`fem.neohookean`) at its
quadrature points, the PBD `elastic` rule with ``model = "neo-hookean"``
on the lattice's triangles; a test checks the two agree to rounding. Pure
numpy, vectorised over trailing axes: a displacement gradient H = F - I
of shape (2, 2, ...) (taking H rather than F keeps small strains free of
cancellation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Material:
    """Constants (lam, mu) and whether the out-of-plane stretch is solved
    (`condense`: plane stress of a 3D material)."""

    lam: float
    mu: float
    condense: bool


def material(nu: float, plane: str) -> Material:
    """The neo-Hookean constants at E = 1 for Poisson ratio `nu` in plane
    'stress' (nu <= 0.5) or 'strain' (nu < 0.5)."""
    if plane not in ("stress", "strain"):
        raise ValueError(f"unknown plane {plane!r}; accepted: stress, strain")
    hi_ok = nu < 0.5 or (plane == "stress" and nu == 0.5)
    if not (-1.0 < nu and hi_ok):
        raise ValueError(f"nu = {nu!r} is outside (-1, 0.5) (plane stress also admits 0.5)")
    mu = 1.0 / (2.0 * (1.0 + nu))
    if plane == "stress" and nu == 0.5:
        return Material(nu / (1.0 - nu * nu), mu, False)
    return Material(nu / ((1.0 + nu) * (1.0 - 2.0 * nu)), mu, plane == "stress")


def out_of_plane_stretch(lnJ2: np.ndarray, lam: float, mu: float) -> np.ndarray:
    """ln l3 of the plane-stress stretch: ``mu (l3^2 - 1) + lam ln(J2 l3) = 0``
    by Newton on s = ln l3 from the linearised root (g convex and, for
    lam >= 0, increasing: monotone after the first step)."""
    s = -lam * lnJ2 / (2 * mu + lam)
    for _ in range(60):
        g = mu * np.expm1(2 * s) + lam * (lnJ2 + s)
        ds = -g / (2 * mu * np.exp(2 * s) + lam)
        s = s + np.clip(ds, -1.0, 1.0)
        if np.max(np.abs(ds), initial=0.0) < 1e-15 * (1 + np.max(np.abs(s), initial=0.0)):
            break
    return s


def jacobian(H: np.ndarray) -> np.ndarray:
    """The in-plane J2 = det(I + H) (...)."""
    return (1.0 + H[0, 0]) * (1.0 + H[1, 1]) - H[0, 1] * H[1, 0]


def green_strain(H: np.ndarray) -> np.ndarray:
    """The Green-Lagrange strain (H + H^T + H^T H) / 2, shape (2, 2, ...)."""
    return 0.5 * (H + np.swapaxes(H, 0, 1) + np.einsum("kI...,kJ...->IJ...", H, H))


def response(mat: Material, H: np.ndarray, tangent: bool = True):
    """Energy density W (...), first Piola stress P (2, 2, ...), tangent
    A (2, 2, 2, 2, ...) = dP_iJ/dF_kL (None unless `tangent`) and the
    out-of-plane stretch l3 (...) at displacement gradients H (2, 2, ...),
    det(I + H) > 0."""
    lam, mu = mat.lam, mat.mu
    eye = np.eye(2).reshape((2, 2) + (1,) * (H.ndim - 2))
    detH = H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0]
    j = H[0, 0] + H[1, 1] + detH  # J2 - 1
    J2 = 1.0 + j
    cof0 = np.stack([np.stack([H[1, 1], -H[1, 0]]), np.stack([-H[0, 1], H[0, 0]])])
    Fit = (eye + cof0) / J2  # F^-T
    lnJ2 = np.log1p(j)
    s = out_of_plane_stretch(lnJ2, lam, mu) if mat.condense else np.zeros_like(j)
    lnJ = lnJ2 + s
    # tr C - 3 = (|F|^2 - 2) + (l3^2 - 1)
    trC3 = 2 * (H[0, 0] + H[1, 1]) + np.einsum("ij...,ij...->...", H, H) + np.expm1(2 * s)
    W = 0.5 * mu * trC3 - mu * lnJ + 0.5 * lam * lnJ * lnJ
    # F - F^-T = (j I + J2 H - cof0) / J2
    P = mu * (j * eye + J2 * H - cof0) / J2 + lam * lnJ * Fit
    l3 = np.exp(s)
    if not tangent:
        return W, P, None, l3
    I = np.eye(2)
    IkJL = np.einsum("ik,JL->iJkL", I, I).reshape((2, 2, 2, 2) + (1,) * (H.ndim - 2))
    A = (mu * IkJL
         + lam * np.einsum("iJ...,kL...->iJkL...", Fit, Fit)
         - (lam * lnJ - mu) * np.einsum("iL...,kJ...->iJkL...", Fit, Fit))
    if mat.condense:
        c = (lam / l3) ** 2 / (2 * mu + lam / l3 ** 2)
        A = A - c * np.einsum("iJ...,kL...->iJkL...", Fit, Fit)
    return W, P, A, l3
