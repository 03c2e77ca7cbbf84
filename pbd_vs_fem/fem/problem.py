"""Solving a `Case`: mesh, Dirichlet data from the leader regions, solve.

Every DOF whose location lies in a leader region's box (vertex and, for
P2, edge-midpoint DOFs alike; both components, or only the region's
`constrain` component for a roller grip) takes that region's
displacement; where boxes overlap the first region listed wins. All other
boundary is traction-free. E = 1 unless given: under imposed displacement
the field does not depend on E (energy and reactions scale with it).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import skfem

from . import linear as lin
from . import neohookean as nh
from .assembly import Assembler, Space, internal_local, make_space
from .interpolate import PointLocator, vector_matrix
from .material import lame_parameters, neo_hookean_constants
from .mesh import ShapeMesh, mesh_shape
from .solvers import Factorised, OrderedFamily, PardisoFamily, check_method, resolve_method, rigid_body_modes


@dataclass(frozen=True, eq=False)
class _Setup:
    """What one mesh and element order share across materials and loads."""

    shape_mesh: ShapeMesh
    space: Space
    fixed: np.ndarray  # (K,) constrained DOFs
    region_of: np.ndarray  # (K,) index of the leader region of each
    names: tuple[str, ...]
    locator: PointLocator


def leader_dofs(space: Space, regions, constrain=None) -> tuple[np.ndarray, np.ndarray]:
    """Constrained DOFs (K,) and the index of the region of each (K,).

    `regions` is a sequence of (name, Box); a DOF belongs to the first
    region whose box contains its location. `constrain` (one of "xy", "x",
    "y" per region; default all "xy") keeps only the components a region
    prescribes: a roller grip leaves the other one free (traction-free).
    """
    return leader_dofs_at(space.doflocs, regions, constrain)


def leader_dofs_at(loc: np.ndarray, regions, constrain=None) -> tuple[np.ndarray, np.ndarray]:
    """`leader_dofs` for DOF locations `loc` (n_dofs, 2), interleaved (x, y)
    per scalar DOF (for P1, ``np.repeat(mesh.p.T, 2, axis=0)``)."""
    n_dofs = len(loc)
    owner = np.full(n_dofs, -1)
    for k, (name, box) in enumerate(regions):
        inside = box.contains(loc) & (owner < 0)
        if not np.any(inside):
            raise ValueError(f"leader region {name!r} ({box}) contains no mesh DOF; it must overlap the shape")
        owner[inside] = k
    keep = owner >= 0
    if constrain is not None:
        comp = np.arange(n_dofs) % 2
        allowed = np.array([[c in con for c in "xy"] for con in constrain], dtype=bool).reshape(-1, 2)
        keep &= allowed[np.maximum(owner, 0), comp]
    fixed = np.flatnonzero(keep)
    return fixed, owner[fixed]


@lru_cache(maxsize=4)
def _setup_cached(shape, h, regions, order: int, intorder, constrain=None) -> _Setup:
    sm = mesh_shape(shape, h, dict(regions))
    space = make_space(sm.mesh, order, intorder)
    fixed, region_of = leader_dofs(space, regions, constrain)
    return _Setup(sm, space, fixed, region_of, tuple(n for n, _ in regions), PointLocator(sm.mesh))


def _setup(case, intorder=None) -> _Setup:
    """The mesh, space and leader DOFs of `case` at its FEM settings' h and order."""
    regions = tuple((r.name, r.region) for r in case.leaders)
    names = [n for n, _ in regions]
    if len(set(names)) != len(names):
        raise ValueError(f"leader region names must be distinct, got {names}")
    constrain = tuple(getattr(r, "constrain", "xy") for r in case.leaders)
    return _setup_cached(case.shape, float(case.fem.h), regions, case.fem.order, intorder, constrain)


@lru_cache(maxsize=4)
def _stiffness_parts(setup: _Setup) -> lin.StiffnessParts:
    return lin.stiffness_parts(setup.space)


@dataclass(frozen=True)
class FEMSolution:
    """A solved case.

    mesh : skfem.MeshTri, vertices (2, Nv), triangles (3, Ne).
    basis : (property) the vector CellBasis (P1 or P2) that `u` lives in.
    u : (n_dofs,) DOF vector, interleaved (x, y) per scalar DOF.
    model, nu, plane, order : what was solved; E the Young modulus, h the
        target mesh size.
    strain_energy : total strain energy (per unit thickness).
    reactions : leader region name -> (2,) force the region exerts on the body
        to hold it (sum of internal forces at its constrained DOFs).
    newton_history : one list of free-DOF residual norms per accepted load
        step (empty for the linear model); load_fractions the load fraction
        after each step.
    seconds : wall time of assembly and solve (meshing excluded).
    fixed_dofs : (K,) the constrained DOFs; space, material, locator and
        deviation serve the evaluation methods (deviation: bound of the
        mesh boundary's distance from the true arcs).
    """

    mesh: skfem.MeshTri
    u: np.ndarray
    model: str
    nu: float
    plane: str
    order: int
    n_dofs: int
    strain_energy: float
    reactions: dict
    newton_history: list
    seconds: float
    E: float = 1.0
    h: float = 0.0
    load_fractions: list = field(default_factory=list)
    fixed_dofs: np.ndarray = field(default=None, repr=False)
    space: Space = field(default=None, repr=False)
    material: Any = field(default=None, repr=False)
    locator: PointLocator = field(default=None, repr=False)
    deviation: float = 0.0

    @property
    def basis(self) -> skfem.CellBasis:
        """The vector CellBasis (P1 or P2) that `u` lives in (built on first use)."""
        return self.space.vector

    def displacement_at(self, points, outside: str = "raise") -> np.ndarray:
        """Displacement (M, 2) at reference points (M, 2).

        Points within the mesh's boundary deviation from the true arcs
        (plus 1e-9 of the body's size) of the mesh are
        evaluated at the nearest mesh boundary point. Farther points raise
        ValueError naming how many and the largest distance, unless
        ``outside="nearest"`` evaluates all of them that way.
        """
        return (self.interpolation_matrix(points, outside) @ self.u).reshape(-1, 2)

    def interpolation_matrix(self, points, outside: str = "raise") -> sp.csr_matrix:
        """(2M, n_dofs) CSR mapping `u` to the interleaved displacement at the points.

        Cached per mesh for the last few point sets, so evaluating many
        solutions (a load history) at the same sites locates them once.
        """
        tol = self.deviation + 1e-9 * float(np.ptp(self.mesh.p, axis=1).max())
        pts = np.ascontiguousarray(points, dtype=float)
        key = (hashlib.sha1(pts.tobytes()).hexdigest(), pts.shape, outside, float(tol), id(self.space))
        cache = self.locator.cache
        if key not in cache:
            if len(cache) >= 8:
                cache.pop(next(iter(cache)))
            cache[key] = vector_matrix(self.space.scalar, self.locator, pts, outside, tol)
        return cache[key]

    def _stress_q(self) -> np.ndarray:
        return self.material.stress(self.space, self.u)

    def _energy_q(self) -> np.ndarray:
        return self.material.energy_density(self.space, self.u)

    def stress_at_nodes(self) -> np.ndarray:
        """(Nv, 3) stress [s_xx, s_yy, s_xy] at the mesh vertices, L2-projected
        onto P1 (Cauchy stress for neo-Hookean, small-strain stress for linear)."""
        s = self._stress_q()
        return project_to_vertices(self.space, np.stack([s[0, 0], s[1, 1], s[0, 1]]))

    def strain_energy_density(self) -> np.ndarray:
        """(Nv,) strain energy density at the mesh vertices, L2-projected onto P1."""
        return project_to_vertices(self.space, self._energy_q()[None])[:, 0]

    def vertex_displacement(self) -> np.ndarray:
        """(Nv, 2) displacement at the mesh vertices (their DOFs come first)."""
        return self.u[: 2 * self.mesh.nvertices].reshape(-1, 2)


def project_to_vertices(space: Space, fq: np.ndarray) -> np.ndarray:
    """L2 projection onto P1 of quadrature fields fq (k, ne, nq); returns (Nv, k)."""
    b1 = skfem.Basis(space.mesh, skfem.ElementTriP1(), quadrature=space.scalar.quadrature)
    phi = np.stack([np.asarray(b[0]) for b in b1.basis])  # (3, ne, nq)
    # the mass matrix by a rule exact for it (the fields' rule may be one point)
    M = skfem.asm(skfem.BilinearForm(lambda u, v, w: u * v), skfem.Basis(space.mesh, skfem.ElementTriP1(), intorder=2))
    rhs = np.einsum("keq,seq,eq->kse", fq, phi, space.dx, optimize=True)
    dofs = b1.element_dofs.ravel()
    out = np.empty((b1.N, fq.shape[0]))
    d = M.diagonal()
    for k in range(fq.shape[0]):
        b = np.bincount(dofs, weights=rhs[k].ravel(), minlength=b1.N)
        # the P1 mass matrix is spectrally equivalent to its diagonal
        x, info = spla.cg(M, b, rtol=1e-12, atol=0.0, M=sp.diags(1.0 / d), maxiter=500)
        out[:, k] = x
    return out


def _check_leader_displacements(case, d) -> np.ndarray:
    d = np.asarray(d, dtype=float)
    n = len(case.leaders)
    if d.shape != (n, 2):
        raise ValueError(f"leader_displacements must have shape ({n}, 2) for {n} leader regions, got {d.shape}")
    if not np.all(np.isfinite(d)):
        raise ValueError("leader_displacements must be finite numbers")
    return d


def _reactions(setup: _Setup, r_fixed: np.ndarray) -> dict:
    out = {}
    comp = setup.fixed % 2
    for k, name in enumerate(setup.names):
        m = setup.region_of == k
        out[name] = np.array([r_fixed[m & (comp == 0)].sum(), r_fixed[m & (comp == 1)].sum()])
    return out


class _Condensed:
    """The stiffness parts of one setup split into free and constrained
    DOFs once: a material then costs vector sums of their data.

    P1 from `linear.FUSED_MIN_DOFS` DOFs on: the free-DOF parts assembled
    straight into their upper triangles (`linear.condensed_p1` at
    (lam, mu) = (1, 0) and (0, 1)), the right-hand sides and the reactions
    as element-by-element products (`linear.internal_forces_p1`) instead
    of slices of the two full matrices (measured at 1.09e6 DOFs, load 2-3:
    13.9 -> 7.5 s for a `LinearCaseSolver`, PARDISO's factorisation
    included). The full free-DOF matrices (SuperLU, AMG) are built from the
    triangles when asked for."""

    def __init__(self, setup: _Setup):
        n = setup.space.n_dofs
        fixed = setup.fixed
        is_free = np.ones(n, dtype=bool)
        is_free[fixed] = False
        self.free = free = np.flatnonzero(is_free)
        nreg = len(setup.names)
        # E_unit[:, 2k + c]: the constrained values of unit displacement c of region k
        self.E_unit = np.zeros((len(fixed), 2 * nreg))
        self.E_unit[np.arange(len(fixed)), 2 * setup.region_of + fixed % 2] = 1.0
        self.B = rigid_body_modes(setup.space.doflocs)[free]
        self._fixed = fixed
        self._mesh = setup.space.mesh
        self.fused = lin.fused_p1(setup.space)
        self._full = None
        if self.fused:
            zero = np.zeros(len(fixed))
            self.ff_upper = [lin.condensed_p1(self._mesh, a, b, fixed, zero).upper for a, b in lin.UNIT_PARTS]
            self.rhs = [-self._forces(a, b, self._unit_fields(n))[free] for a, b in lin.UNIT_PARTS]
            return
        parts = _stiffness_parts(setup)
        Kl, Km = parts.K_lam, parts.K_mu
        # one pattern for both parts, so one slicing serves both
        self._full = [K[free][:, free] for K in (Kl, Km)]
        self.rhs = [-(K[free][:, fixed] @ self.E_unit) for K in (Kl, Km)]  # (n_free, 2 nreg)
        self.Kc = [K[fixed] for K in (Kl, Km)]  # rows of the constrained DOFs, for reactions

    def _unit_fields(self, n: int) -> np.ndarray:
        U = np.zeros((n, self.E_unit.shape[1]))
        U[self._fixed] = self.E_unit
        return U

    def _forces(self, lam: float, mu: float, U: np.ndarray) -> np.ndarray:
        """K(lam, mu) U, column by column, element by element."""
        return np.column_stack([lin.internal_forces_p1(self._mesh, lam, mu, U[:, j]) for j in range(U.shape[1])])

    @property
    def ff(self) -> list[sp.csr_matrix]:
        """K_lam and K_mu on the free DOFs (full, one pattern)."""
        if self._full is None:
            self._full = lin.symmetric_from_upper(self.ff_upper)
        return self._full

    @property
    def upper(self) -> list[sp.csr_matrix] | None:
        """Their upper triangles where assembled so (the fused path), else None."""
        return self.ff_upper if self.fused else None

    def Kff(self, lam: float, mu: float) -> sp.csr_matrix:
        a, b = self.ff
        return sp.csr_matrix((lam * a.data + mu * b.data, a.indices, a.indptr), shape=a.shape)

    def rhs_of(self, lam: float, mu: float) -> np.ndarray:
        return lam * self.rhs[0] + mu * self.rhs[1]

    def constrained_forces(self, lam: float, mu: float, U: np.ndarray) -> np.ndarray:
        """Internal forces (K U)[fixed] of material (lam, mu) for fields U (n_dofs, k)."""
        if self.fused:
            return self._forces(lam, mu, U)[self._fixed]
        return lam * (self.Kc[0] @ U) + mu * (self.Kc[1] @ U)


@lru_cache(maxsize=4)
def _condensed(setup: _Setup) -> _Condensed:
    return _Condensed(setup)


class NuFamily:
    """Unit solutions of one setup for any material (a Poisson-ratio fit
    asks for twenty), reusing what does not change between them.

    The free/constrained split of both stiffness parts, the right-hand
    sides and the rigid-body modes are built once (`_Condensed`); a
    material is then a vector sum of matrix data. On the pardiso path (the
    default where MKL loads) the first material's analysis (METIS order,
    symbolic factorisation) serves all: a material costs one numerical
    Cholesky factorisation (`PardisoFamily`). On the direct path each
    material is one SuperLU factorisation (SciPy's SuperLU cannot keep a
    symbolic factorisation between matrices), all in the fill-reducing
    order the first one found (`OrderedFamily`: no ordering pass after it). On the AMG path the
    smoothed-aggregation hierarchy of the first material preconditions CG
    for the others, started from the last solution (rebuilt only if CG
    stalls), so a new material costs CG iterations, not a new hierarchy.

    (The fit's error is not an exact low-order rational function of the
    Lame parameters: the unit solutions ``(lam A + mu C)^-1 (lam R + mu S)``
    have one pole per generalised eigenvalue of (A, C), some near nu = -1,
    and a reduced basis of solutions at other nu was measured to leave
    residuals of 1e-4 after 20 snapshots on astm_square, so every material
    is solved in full.)
    """

    def __init__(self, setup: _Setup, method: str = "auto"):
        self.setup = setup
        self.c = _condensed(setup)
        n_free = len(self.c.free)
        self.method = resolve_method(method, n_free)
        self._amg: Factorised | None = None
        self._ordered: OrderedFamily | PardisoFamily | None = None  # the direct paths' shared ordering
        self._last: np.ndarray | None = None
        self.solves = 0
        self.hierarchies = 0

    def unit_solutions(self, lam: float, mu: float) -> np.ndarray:
        """Free-DOF unit solutions (n_free, 2 n_regions) at (lam, mu)."""
        b = self.c.rhs_of(lam, mu)
        self.solves += 1
        if self.method in ("direct", "pardiso"):
            if self._ordered is None:
                if self.method == "pardiso":
                    self._ordered = PardisoFamily(*(self.c.upper or self.c.ff))
                else:
                    self._ordered = OrderedFamily(*self.c.ff)
            return self._ordered.factorise(lam, mu).solve(b)
        K = self.c.Kff(lam, mu)
        if self._amg is not None:
            try:
                X = self._amg.with_matrix(K).solve(b, x0=self._last)
                self._last = X
                return X
            except RuntimeError:  # the old hierarchy no longer serves: build one for K
                pass
        self._amg = Factorised(K, "amg", self.c.B)
        self.hierarchies += 1
        self._last = X = self._amg.solve(b)
        return X


@lru_cache(maxsize=4)
def _family(setup: _Setup, method: str) -> NuFamily:
    return NuFamily(setup, method)


class LinearCaseSolver:
    """Linear elasticity on a case's mesh, set up once for many leader loads.

    The settings are the case's (`case.fem`: nu, order, h, plane; its model
    is not asked, this is the linear model); another setting is another
    case, ``case.with_fem(nu=...)``. Construction meshes (cached per shape,
    regions and h), assembles (cached per mesh and order; a new nu only
    recombines two matrices), and finds the unit displacement of every
    leader region and component (`NuFamily`, which keeps what does not
    change between Poisson ratios). `solve` is then a superposition: a
    dense product with (n_dofs, 2 n_regions) unit solutions.
    """

    def __init__(self, case, *, E: float = 1.0, method: str = "auto"):
        check_method(method)
        fem = case.fem
        material = LinearMaterial(*lame_parameters(E, fem.nu, fem.plane))
        self.case, self.nu, self.order, self.h, self.plane, self.E = case, fem.nu, fem.order, float(fem.h), fem.plane, E
        self._setup = setup = _setup(case)
        family = _family(setup, method)
        c = family.c
        fixed = setup.fixed
        n = setup.space.n_dofs
        nreg = len(setup.names)
        U = np.zeros((n, 2 * nreg))
        U[fixed] = c.E_unit
        U[c.free] = family.unit_solutions(material.lam, material.mu)
        Rf = c.constrained_forces(material.lam, material.mu, U)  # internal forces at constrained DOFs
        G = np.stack([np.array(list(_reactions(setup, Rf[:, j]).values())).ravel() for j in range(2 * nreg)], axis=1)
        self._U, self._G = U, G
        self._material = material
        self.method = family.method

    @property
    def n_dofs(self) -> int:
        return self._setup.space.n_dofs

    def solve(self, leader_displacements) -> FEMSolution:
        """The solution for leader displacements (n_regions, 2)."""
        t0 = time.perf_counter()
        d = _check_leader_displacements(self.case, leader_displacements).ravel()
        u = self._U @ d
        r = self._G @ d
        s = self._setup
        reactions = {name: r[2 * k: 2 * k + 2].copy() for k, name in enumerate(s.names)}
        return FEMSolution(
            mesh=s.space.mesh, u=u, model="linear", nu=self.nu, plane=self.plane,
            order=self.order, n_dofs=s.space.n_dofs, strain_energy=0.5 * float(d @ r), reactions=reactions,
            newton_history=[], seconds=time.perf_counter() - t0, E=self.E, h=self.h, fixed_dofs=s.fixed,
            space=s.space, material=self._material, locator=s.locator, deviation=s.shape_mesh.deviation,
        )


def solve_case(case, *, leader_displacements=None, E: float = 1.0, method: str = "auto",
               start: FEMSolution | None = None) -> FEMSolution:
    """Solve `case` by FEM at its settings (`case.fem`: model, nu, plane,
    order, h; another setting is another case, ``case.with_fem(...)``).

    leader_displacements : (n_regions, 2), default the displacement at the
        last step, ``case.leader_displacements(case.steps)``.
    method : linear solver, "auto" | "direct" | "amg" | "pardiso" (`solvers.METHODS`; auto: PARDISO where it loads).
    start : a solution of the same mesh (the same shape, regions, h and
        order: another ν or load) that the neo-Hookean Newton starts from
        (a warm start: the prescribed values move from its own to the new
        ones in one step where that converges, halved steps where not;
        from the reference state if that fails). The solution is the
        same to the Newton tolerance; the linear model needs no start.

    Raises ValueError for a bad setting (naming it and what is accepted),
    and `neohookean.LoadError` if load stepping cannot reach the load.
    """
    check_method(method)
    d = case.leader_displacements(case.steps) if leader_displacements is None else leader_displacements
    d = _check_leader_displacements(case, d)
    solved = _MODEL_SOLVES[case.fem.model](case, d, E, method, start)
    setup = solved.setup
    fem = case.fem
    return FEMSolution(
        mesh=setup.space.mesh, u=solved.u, model=fem.model, nu=fem.nu, plane=fem.plane, order=fem.order,
        n_dofs=setup.space.n_dofs, strain_energy=solved.energy, reactions=_reactions(setup, solved.r_int[setup.fixed]),
        newton_history=solved.history, seconds=solved.seconds, E=E, h=float(fem.h), load_fractions=solved.fractions,
        fixed_dofs=setup.fixed, space=setup.space, material=solved.material, locator=setup.locator,
        deviation=setup.shape_mesh.deviation,
    )


@dataclass(frozen=True)
class LinearMaterial:
    """Linear isotropic 2D material by its effective Lame constants."""

    lam: float
    mu: float

    def stress(self, space: Space, u: np.ndarray) -> np.ndarray:
        """Small-strain stress (2, 2, ne, nq) at the quadrature points."""
        return lin.stress(lin.strain(space, u), self.lam, self.mu)

    def energy_density(self, space: Space, u: np.ndarray) -> np.ndarray:
        """Strain energy density (ne, nq) at the quadrature points."""
        return lin.energy_density(lin.strain(space, u), self.lam, self.mu)


@dataclass(frozen=True, eq=False)
class _Solved:
    """What one model's solve gives `solve_case`."""

    setup: _Setup
    u: np.ndarray
    material: Any
    r_int: np.ndarray  # (n_dofs,) internal forces
    energy: float
    seconds: float
    history: list = field(default_factory=list)
    fractions: list = field(default_factory=list)


def _solve_linear(case, d: np.ndarray, E: float, method: str, start=None) -> _Solved:
    fem = case.fem
    material = LinearMaterial(*lame_parameters(E, fem.nu, fem.plane))
    lam, mu = material.lam, material.mu
    setup = _setup(case)
    t0 = time.perf_counter()
    if lin.fused_p1(setup.space):
        # one material, one load: the condensed system assembled directly,
        # not the two stiffness parts a later nu would reuse
        u = _fused_solve(setup, lam, mu, d, method)
        r_int = lin.internal_forces_p1(setup.space.mesh, lam, mu, u)
    else:
        K = _stiffness_parts(setup).combine(lam, mu)
        u = _dirichlet_solve(setup, lam, mu, d, method)
        r_int = K @ u
    return _Solved(setup, u, material, r_int, 0.5 * float(u @ r_int), time.perf_counter() - t0)


def _solve_neo_hookean(case, d: np.ndarray, E: float, method: str, start: FEMSolution | None = None) -> _Solved:
    fem = case.fem
    material = nh.NeoHookean(*neo_hookean_constants(E, fem.nu, fem.plane))
    # P1: F is constant per element (1 point is exact); P2: 6 points
    setup = _setup(case, intorder=0 if fem.order == 1 else 4)
    if start is not None and not _same_space(start, setup.space):
        raise ValueError("start must be a solution on this case's mesh (the same shape, regions, h and order)")
    t0 = time.perf_counter()
    values = d[setup.region_of, setup.fixed % 2]
    kit = _newton_kit(setup, method)
    res = None
    if start is not None:
        try:
            res = nh.solve(setup.space, material, setup.fixed, values, method=method, start=start.u,
                           first_increment=1.0, **kit)
        except nh.LoadError:  # too far from the start: from the reference state
            res = None
    if res is None:
        res = nh.solve(setup.space, material, setup.fixed, values, method=method, **kit)
    _, P, _, _ = nh.response(material, setup.space.gradient(res.u), tangent=False)
    r_int = _internal(setup.space, P)
    energy = float(np.sum(material.energy_density(setup.space, res.u) * setup.space.dx))
    return _Solved(setup, res.u, material, r_int, energy, time.perf_counter() - t0, res.history, res.fractions)


def _same_space(solution: FEMSolution, space: Space) -> bool:
    """Whether `solution` lives on `space`'s mesh and element order (the
    same objects, or a mesh of the same vertices and triangles)."""
    m, other = space.mesh, solution.mesh
    same_mesh = other is m or (other.p.shape == m.p.shape and other.t.shape == m.t.shape
                               and np.array_equal(other.t, m.t) and np.array_equal(other.p, m.p))
    return same_mesh and solution.n_dofs == space.n_dofs


@lru_cache(maxsize=4)
def _newton_kit_cached(setup: _Setup, method: str) -> tuple:
    return Assembler(setup.space), nh.TangentSolver(method)


def _newton_kit(setup: _Setup, method: str) -> dict:
    """The assembler and tangent solver the Newton solves on one mesh share
    (the assembly's pattern and PARDISO's analysis found once)."""
    assembler, solver = _newton_kit_cached(setup, method)
    return {"assembler": assembler, "solver": solver}


#: The solve of each FEM model (`case.FEM_MODELS` names them).
_MODEL_SOLVES = {"linear": _solve_linear, "neo-hookean": _solve_neo_hookean}


def _internal(space: Space, P: np.ndarray) -> np.ndarray:
    return np.bincount(space.element_dofs.ravel(), weights=internal_local(space, P).ravel(),
                       minlength=space.n_dofs)


def _dirichlet_solve(setup: _Setup, lam: float, mu: float, d, method) -> np.ndarray:
    c = _condensed(setup)
    u = np.zeros(setup.space.n_dofs)
    u[setup.fixed] = c.E_unit @ d.ravel()
    u[c.free] = Factorised(c.Kff(lam, mu), method, c.B).solve(c.rhs_of(lam, mu) @ d.ravel())
    return u


def _fused_solve(setup: _Setup, lam: float, mu: float, d, method) -> np.ndarray:
    values = d[setup.region_of, setup.fixed % 2]
    c = lin.condensed_p1(setup.space.mesh, lam, mu, setup.fixed, values)
    u = np.zeros(setup.space.n_dofs)
    u[setup.fixed] = values
    B = rigid_body_modes(setup.space.doflocs)[c.free] if resolve_method(method, len(c.free)) == "amg" else None
    u[c.free] = Factorised(c.upper, method, B, upper=True).solve(c.rhs)
    return u
