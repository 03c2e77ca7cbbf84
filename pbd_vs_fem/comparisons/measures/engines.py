"""The two engines, as the comparison layer uses them.

`comparisons` is the only package that imports both `pbd_vs_fem.pbd` and
`pbd_vs_fem.fem`; every call into them goes through this module, so that a
change of either engine's API is absorbed in one place.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, Optional

import numpy as np

from ... import pbd as _pbd
from ...case import Case
from ...fem import interpolate, linear, mesh, problem
from ...pbd import inversion, rules
from .metrics import rms_distance


def pbd():
    """The PBD engine package."""
    return _pbd


def pbd_poisson_k_beyond_bound(case: Case, allow: bool = False) -> Optional[str]:
    """`pbd.inversion.check_poisson_k` on the case's model: ValueError where
    its Poisson K folds the relaxed state, unless `allow` (then the sentence
    saying so is returned; None where K is below the bound). Builds the
    model only for the Poisson rule."""
    if not rules.lookup(case.rule).lateral:
        return None
    model = pbd().build_model(case)
    if not allow:
        inversion.check_poisson_k(model)
        return None
    return inversion.beyond_bound(model)


def fem_solve_case(case: Case, **kw):
    """`pbd_vs_fem.fem.solve_case` of the case with the FEM settings among
    `kw` (model, nu, order, h, plane: ``case.with_fem``); the rest are
    solve_case's own (leader_displacements, E, method, start)."""
    settings = {k: kw.pop(k) for k in ("model", "nu", "order", "h", "plane") if k in kw}
    return problem.solve_case(case.with_fem(**settings), **kw)


def fem_largest_strain(solution) -> float:
    """The largest |component| of the linear strain of a FEM solution of
    `fem_solve_case` over its DOF locations."""
    return float(np.abs(linear.strain(solution.space, solution.u)).max())


def fem_linear_solver(case: Case, *, nu: float, order: int, h: float, plane: str):
    """`pbd_vs_fem.fem.LinearCaseSolver` (assembled and factorised once)."""
    return problem.LinearCaseSolver(case.with_fem(nu=nu, order=order, h=h, plane=plane))


def fem_clear_caches() -> int:
    """Empty the FEM side's memoised meshes and assemblies, so that the next
    solve is timed cold. Returns how many caches were cleared."""
    n = 0
    for mod in (mesh, problem, linear, interpolate):
        for obj in vars(mod).values():
            if callable(getattr(obj, "cache_clear", None)) and getattr(obj, "__module__", None) == mod.__name__:
                obj.cache_clear()
                n += 1
    return n


def has_exact_equilibrium(case: Case) -> bool:
    """Whether the PBD engine solves the relaxed state of `case` directly
    (asked of the rule registry: a linear rule, no fracture)."""
    return rules.has_exact_equilibrium(case)


class FEMField:
    """FEM displacement at fixed points as a function of leader displacement
    (and, for the linear model, of ν), with solves cached. The settings are
    the case's (`case.fem`); ν may be varied per call (the ν fit).

    Linear: one `LinearCaseSolver` per ν (its solve is a superposition of
    unit solutions, so every load of a history is cheap). Neo-Hookean: one
    Newton solve per distinct (ν, load), warm-started from the solved state
    nearest to it (`_nearest`: the previous ν of a fit, the previous load of
    a history), the same field to the Newton tolerance as a cold solve.
    """

    def __init__(self, case: Case, points: np.ndarray):
        self.case = case
        self.points = np.asarray(points, dtype=float)
        self._solvers: dict[float, object] = {}
        self._solutions: dict[tuple, object] = {}
        self._fields: dict[tuple, np.ndarray] = {}
        self.seconds = 0.0  # total FEM time spent (setup, solves, interpolation)

    def _key(self, nu, d) -> tuple:
        return (float(nu),) + tuple(np.round(np.asarray(d, dtype=float).ravel(), 12))

    def solution(self, d, nu: Optional[float] = None):
        """The FEM solution at leader displacements `d` (n_regions, 2)."""
        s = self.case.fem
        nu = float(s.nu) if nu is None else float(nu)
        key = self._key(nu, d)
        if key in self._solutions:
            return self._solutions[key]
        t0 = time.perf_counter()
        if s.model == "linear":
            if nu not in self._solvers:
                self._solvers[nu] = fem_linear_solver(self.case, nu=nu, order=s.order, h=s.h, plane=s.plane)
            sol = self._solvers[nu].solve(np.asarray(d, dtype=float))
        else:
            sol = fem_solve_case(
                self.case, model=s.model, nu=nu, order=s.order, h=s.h, plane=s.plane,
                leader_displacements=np.asarray(d, dtype=float), start=self._nearest(nu, d),
            )
        self.seconds += time.perf_counter() - t0
        if len(self._solutions) > 64:
            self._solutions.clear()
        self._solutions[key] = sol
        return sol

    def _nearest(self, nu: float, d):
        """The start of the Newton solve at (ν, loads `d`), None before the
        first solve: at zero load the reference state (the solution: one
        Newton check instead of a load-stepped solve); else the cached
        solution nearest to it (the smallest |Δν| + |Δd| / |d|), or, where
        the two nearest at the same load differ in ν and ν lies within their
        distance of the nearer (a ν fit's next point), the secant through
        them (about a Newton iteration fewer per solve)."""
        d = np.asarray(d, dtype=float).ravel()
        size = float(np.linalg.norm(d))
        if not self._solutions:
            return None
        if size == 0.0:
            any_solution = next(iter(self._solutions.values()))
            return dataclasses.replace(any_solution, u=np.zeros_like(any_solution.u))
        near = sorted(((abs(key[0] - nu) + float(np.linalg.norm(np.asarray(key[1:]) - d)) / size, key, sol)
                       for key, sol in self._solutions.items()), key=lambda t: t[0])
        (_, k1, s1), load = near[0], self._key(nu, d)[1:]
        same = [(k, s) for _, k, s in near[1:] if k[1:] == load and k[0] != k1[0]]
        if k1[1:] != load or not same:
            return s1
        k2, s2 = same[0]
        if abs(nu - k1[0]) > abs(k2[0] - k1[0]):
            return s1
        w = (nu - k1[0]) / (k2[0] - k1[0])
        return dataclasses.replace(s1, u=s1.u + w * (s2.u - s1.u))

    def at(self, d, nu: Optional[float] = None) -> np.ndarray:
        """FEM displacement (M, 2) at the points, for loads `d` and ν."""
        nu = float(self.case.fem.nu) if nu is None else float(nu)
        key = self._key(nu, d)
        if key not in self._fields:
            sol = self.solution(d, nu)
            t0 = time.perf_counter()
            self._fields[key] = sol.displacement_at(self.points)
            self.seconds += time.perf_counter() - t0
        return self._fields[key]

    def error_function(self, u_pbd: np.ndarray, d, scale: float) -> Callable[[float], float]:
        """ν -> normalised RMS error of `u_pbd` against FEM at ν (loads `d`)."""
        u_pbd = np.asarray(u_pbd, dtype=float)

        def err(nu: float) -> float:
            try:
                u = self.at(d, nu)
            except RuntimeError:  # a Newton solve that cannot reach the load at this ν
                return float("inf")
            return rms_distance(u_pbd, u, scale)

        return err
