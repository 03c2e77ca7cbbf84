"""Elasticity with the whole boundary held at a displacement map.

The reference of a manufactured refinement case: every boundary point is
prescribed by one smooth map u(X), so the field has no traction-free edge
and no clamp corner, and its regularity is the map's. Linear or
neo-Hookean (`FEMSettings.model`), on the same body-fitted mesh and
spaces as `solve_case`; the Dirichlet data are the map at the boundary
DOFs' locations (P2: vertices and edge midpoints).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..case import FEMSettings
from . import interpolate, linear, neohookean
from .assembly import Space, make_space
from .material import lame_parameters, neo_hookean_constants
from .mesh import mesh_shape
from .solvers import solve_dirichlet

#: A displacement map: reference points (M, 2) -> displacements (M, 2).
DisplacementMap = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True, eq=False)
class HeldSolution:
    """u (n_dofs,) interleaved (x, y) per scalar DOF of `space`."""

    space: Space
    u: np.ndarray
    locator: interpolate.PointLocator

    def displacement_at(self, points) -> np.ndarray:
        """Displacement (M, 2) at reference points (M, 2) inside the mesh."""
        return (interpolate.vector_matrix(self.space.scalar, self.locator, points) @ self.u).reshape(-1, 2)


def boundary_dofs(space: Space) -> np.ndarray:
    """The vector DOFs (both components) on the mesh boundary, sorted."""
    scalar = space.scalar.get_dofs().all()
    return np.sort(np.concatenate([2 * scalar, 2 * scalar + 1]))


def _linear(space: Space, settings: FEMSettings, fixed: np.ndarray, values: np.ndarray, method: str) -> np.ndarray:
    K = linear.stiffness(space, *lame_parameters(1.0, settings.nu, settings.plane))
    return solve_dirichlet(K, np.zeros(space.n_dofs), fixed, values, method, space.doflocs)


def _neo_hookean(space: Space, settings: FEMSettings, fixed: np.ndarray, values: np.ndarray, method: str) -> np.ndarray:
    material = neohookean.NeoHookean(*neo_hookean_constants(1.0, settings.nu, settings.plane))
    return neohookean.solve(space, material, fixed, values, method=method).u


#: Each FEM model's solve with Dirichlet data on every boundary DOF, and
#: its quadrature order on P2 (the neo-Hookean integrand is not polynomial:
#: 6 points, as `solve_case` takes; None: the space's default).
_MODEL_SOLVES = {"linear": (_linear, None), "neo-hookean": (_neo_hookean, 4)}


def solve_held(shape, displacement: DisplacementMap, settings: FEMSettings, method: str = "auto") -> HeldSolution:
    """Solve on `shape` meshed at ``settings.h`` (P``settings.order``, the
    model, nu and plane of `settings`, E = 1) with every boundary DOF held
    at ``displacement`` of its location."""
    solve, intorder = _MODEL_SOLVES[settings.model]
    mesh = mesh_shape(shape, settings.h).mesh
    space = make_space(mesh, settings.order, intorder if settings.order == 2 else None)
    fixed = boundary_dofs(space)
    values = np.asarray(displacement(space.doflocs[fixed]), dtype=float)[np.arange(len(fixed)), fixed % 2]
    u = solve(space, settings, fixed, values, method)
    return HeldSolution(space, u, interpolate.PointLocator(mesh))
