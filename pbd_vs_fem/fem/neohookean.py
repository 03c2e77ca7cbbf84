"""Compressible neo-Hookean elasticity, solved by Newton with load stepping.

``W = mu/2 (tr C - 3) - mu ln J + lam/2 (ln J)^2`` with the 3D right
Cauchy-Green tensor C. In plane strain the out-of-plane stretch is 1, so
``tr C - 3 = tr C2 - 2`` (C2 the in-plane block) and this is the card's
``W = mu/2 (tr C - 2) - mu ln J + lam/2 (ln J)^2``. In plane stress the
out-of-plane stretch l3 is solved at each quadrature point from
``dW/dl3 = 0``, ``mu (l3^2 - 1) + lam ln(J2 l3) = 0``, and the tangent is
condensed consistently:
``A = A_0 - (lam / l3)^2 F^-T (x) F^-T / (2 mu + lam / l3^2)``.
Its small-strain limit is the linear plane-stress model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..neohookean_energy import out_of_plane_stretch, response  # the energy both engines use, written once
from .assembly import Assembler, Space, internal_local, tangent_local
from .solvers import Factorised, NotPositiveDefinite, Pardiso, resolve_method, rigid_body_modes, upper_triangle


@dataclass(frozen=True)
class NeoHookean:
    """Material constants: lam, mu (see `material.neo_hookean_constants`);
    `condense` solves the out-of-plane stretch (plane stress)."""

    lam: float
    mu: float
    condense: bool

    def stress(self, space: Space, u: np.ndarray) -> np.ndarray:
        """Cauchy stress (2, 2, ne, nq) at the quadrature points."""
        return cauchy_stress(self, space, u)

    def energy_density(self, space: Space, u: np.ndarray) -> np.ndarray:
        """Strain energy density W (ne, nq) per reference area."""
        return energy_density(self, space, u)


class LoadError(RuntimeError):
    """Load stepping could not reach the full load."""


@dataclass(frozen=True)
class NewtonResult:
    """u (n_dofs,) at full load; `history` one list of residual norms per
    accepted load step; `fractions` the load fraction after each step."""

    u: np.ndarray
    history: list = field(default_factory=list)
    fractions: list = field(default_factory=list)


class TangentSolver:
    """Solves the free-DOF tangent systems of the Newton iterations on one
    mesh, keeping what does not change between them: the tangents share
    one sparsity pattern, so on the pardiso path the analysis (METIS
    ordering, symbolic factorisation) of the first serves every later one,
    which costs a numerical factorisation only. A tangent that is not
    positive definite, and the other methods, are factorised afresh
    (`Factorised`)."""

    def __init__(self, method: str = "auto"):
        self.method = method
        self._chol: Pardiso | None = None
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None
        self.analyses = 0

    def _same_pattern(self, U) -> bool:
        return (self._pattern is not None and np.array_equal(self._pattern[0], U.indptr)
                and np.array_equal(self._pattern[1], U.indices))

    def solve(self, K, rhs: np.ndarray, near_nullspace: np.ndarray | None = None) -> np.ndarray:
        """x with K x = rhs."""
        method = resolve_method(self.method, K.shape[0])
        if method == "pardiso":
            U = upper_triangle(K)
            try:
                if self._chol is not None and self._same_pattern(U):
                    self._chol.refactorise(U.data)
                else:
                    self._chol = None
                    self._chol = Pardiso(U)
                    self._pattern = (U.indptr.copy(), U.indices.copy())
                    self.analyses += 1
                return self._chol.solve(rhs)
            except NotPositiveDefinite:  # an indefinite tangent: the pivoting LU
                self._chol = None
                method = "direct"
        return Factorised(K, method, near_nullspace).solve(rhs)


@dataclass(frozen=True, eq=False)
class _Balance:
    """What every Newton iteration of one `solve` reads: the space, the
    material, the prescribed and free DOFs, the dead load at full load,
    the assembler and tangent solver kept across iterations, and the
    rigid-body modes at the free DOFs (the near-nullspace of an iterative
    tangent solve)."""

    space: Space
    mat: NeoHookean
    fixed: np.ndarray
    free: np.ndarray
    f_ext: np.ndarray
    assembler: Assembler
    solver: TangentSolver
    modes: np.ndarray

    def forces(self, u: np.ndarray, tangent: bool = True):
        """Internal forces (n_dofs,) and tangent at `u`, or None where det F
        <= 0 at a quadrature point."""
        H = self.space.gradient(u)
        if not np.all((1 + H[0, 0]) * (1 + H[1, 1]) - H[0, 1] * H[1, 0] > 0):
            return None
        _, P, A, _ = response(self.mat, H, tangent)
        r = self.assembler.vector(internal_local(self.space, P))
        K = self.assembler.matrix(tangent_local(self.space, A)) if tangent else None
        return r, K


def _load_step(b: _Balance, u: np.ndarray, target: np.ndarray, t_new: float, max_iter: int,
               rtol: float) -> tuple[np.ndarray, list, str | None]:
    """Newton iterations from the converged state `u` to the prescribed
    values `target` and the dead load at load fraction `t_new`. Returns
    the last iterate, the free residual norms of the iterations after the
    first, and why the step failed (None: it converged)."""
    fixed, free = b.fixed, b.free
    trial = u.copy()
    # first iteration: the tangent at the converged state carries the
    # Dirichlet increment into the body (a consistent predictor)
    du_fixed = target - trial[fixed]
    res = []
    st = b.forces(trial)
    for it in range(max_iter):
        r, K = st
        rhs = t_new * b.f_ext[free] - r[free]
        if it == 0:
            rhs = rhs - K[free][:, fixed] @ du_fixed
            predictor = float(np.linalg.norm(rhs))
        else:
            norm = float(np.linalg.norm(rhs))
            res.append(norm)
            # internal-force scale: the reactions, the applied load, or (for
            # a stress-free state such as a rigid rotation) the force the
            # step's Dirichlet increment exerts in the linearised predictor
            scale = max(float(np.linalg.norm(r[fixed])), float(np.linalg.norm(t_new * b.f_ext)),
                        predictor, 1e-300)
            if norm <= rtol * scale:
                return trial, res, None
            if not np.isfinite(norm) or (len(res) >= 3 and res[-1] > res[-2] > res[-3]):
                return trial, res, "residual growing"
        try:
            du = b.solver.solve(K[free][:, free], rhs, b.modes)
        except RuntimeError as err:  # singular tangent (direct) or CG breakdown (AMG)
            return trial, res, f"linear solve failed ({err})"
        if it == 0:
            trial[fixed] = target
        trial[free] += du
        st = b.forces(trial)
        if st is None:
            return trial, res, "det F <= 0"
    return trial, res, f"no convergence in {max_iter} iterations"


def _start_state(n: int, start: np.ndarray | None) -> np.ndarray:
    """The state load stepping starts from: the reference, or `start`."""
    u = np.zeros(n) if start is None else np.array(start, dtype=float)
    if u.shape != (n,):
        raise ValueError(f"start must have shape ({n},), got {u.shape}")
    return u


def solve(space: Space, mat: NeoHookean, fixed: np.ndarray, values: np.ndarray,
          f_ext: np.ndarray | None = None, *, first_increment: float = 0.1, max_increment: float = 0.25,
          min_increment: float = 1e-4, max_iter: int = 20, rtol: float = 1e-9, method: str = "auto",
          assembler: Assembler | None = None, start: np.ndarray | None = None,
          solver: TangentSolver | None = None) -> NewtonResult:
    """Newton with load stepping to ``u[fixed] = values`` and external load `f_ext`.

    Both are scaled by the load fraction t; `f_ext` (n_dofs,) is a dead
    load (nominal tractions, e.g. from `assembly.traction`). `start`
    (n_dofs,): a state to start from instead of the reference (a solution
    at a nearby material or load, a warm start); the prescribed values
    then move from its own to `values` along the load steps (no `f_ext`
    with it). `solver`: the tangent solver to use (one kept per mesh
    spares PARDISO's analysis of every tangent after the first). A step fails
    when det F <= 0 at a quadrature point, the residual grows on two
    successive iterations, the tangent system cannot be solved, or
    `max_iter` iterations pass; a failed step is retried with half the
    increment, a quick one lets the increment grow by half. Convergence:
    free-DOF residual below `rtol` times the internal-force scale (the
    largest of the reaction norm, the load norm and the predictor's
    out-of-balance force).

    Raises
    ------
    LoadError
        naming the load fraction reached when the increment falls below
        `min_increment`.
    """
    n = space.n_dofs
    fixed = np.asarray(fixed)
    free = np.setdiff1d(np.arange(n), fixed)
    if start is not None and f_ext is not None:
        raise ValueError("a warm start (start) takes no external load f_ext")
    f_ext = np.zeros(n) if f_ext is None else np.asarray(f_ext, dtype=float)
    b = _Balance(space, mat, fixed, free, f_ext, assembler or Assembler(space), solver or TangentSolver(method),
                 rigid_body_modes(space.doflocs)[free])
    u = _start_state(n, start)
    v0 = u[fixed].copy()
    path = values - v0  # the prescribed values at load fraction t: v0 + t path
    t, dt = 0.0, min(first_increment, 1.0)
    history, fractions = [], []
    while t < 1.0 - 1e-14:
        dt = min(dt, 1.0 - t)
        t_new = t + dt
        trial, res, failure = _load_step(b, u, v0 + t_new * path, t_new, max_iter, rtol)
        if failure is None:
            u, t = trial, t_new
            history.append(res)
            fractions.append(t)
            if len(res) <= 6:
                dt = min(1.5 * dt, max_increment)
            continue
        dt *= 0.5
        if dt < min_increment:
            raise LoadError(
                f"neo-Hookean load stepping reached load fraction {t:.4g} of 1; "
                f"the increment fell below {min_increment:g} (last failure: {failure})"
            )
    return NewtonResult(u=u, history=history, fractions=fractions)


def energy_density(mat: NeoHookean, space: Space, u: np.ndarray) -> np.ndarray:
    """W at the quadrature points (ne, nq)."""
    return response(mat, space.gradient(u), tangent=False)[0]


def cauchy_stress(mat: NeoHookean, space: Space, u: np.ndarray) -> np.ndarray:
    """In-plane Cauchy stress ``P F^T / J`` (2, 2, ne, nq)."""
    H = space.gradient(u)
    F = np.eye(2).reshape(2, 2, 1, 1) + H
    _, P, _, l3 = response(mat, H, tangent=False)
    J = (F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]) * l3
    return np.einsum("iJ...,kJ...->ik...", P, F) / J
