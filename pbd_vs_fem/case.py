"""The `Case`: one description that feeds both engines.

A case holds the shape, the lattice and neighbourhood, the follower rule,
the leader regions with their displacement programs, fracture, the step
counts and figure settings of the PBD run, and the FEM settings. Neither
engine knows the other; both read a `Case`.

Every class here is a frozen dataclass of plain values. `pbd_vs_fem.casefile`
turns them into TOML and back, with validation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np

from .geometry import ASTMD638, Box, Polygon, Rectangle, Shape
from .rule_kinds import check as _check_rule
from .rule_kinds import lookup as _rule_kind
from .rule_kinds import names as _rule_names

LATTICES = ("square", "rectangular", "centred_rectangular", "oblique", "hexagonal", "honeycomb")
#: Default coordination numbers (DESIGN.md).
COORDINATION = {
    "square": 4,
    "rectangular": 4,
    "centred_rectangular": 6,
    "oblique": 6,
    "hexagonal": 6,
    "honeycomb": 3,
}
#: The FEM side's choices (`FEMSettings`): its material models, planes and element orders.
FEM_MODELS = ("linear", "neo-hookean")
PLANES = ("stress", "strain")
FEM_ORDERS = (1, 2)
#: The Poisson ratios a 2D isotropic material accepts, open intervals by
#: plane: plane stress any nu in (-1, 1) (nu >= 0.5 is a plane-strain
#: material of nu / (1 + nu)), plane strain a 3D material's (-1, 0.5).
NU_INTERVALS = {"stress": (-1.0, 1.0), "strain": (-1.0, 0.5)}
FIGURE_FIELDS = ("pe1", "pe2")
#: What a leader region prescribes: both components (a clamp) or one (a roller grip).
CONSTRAINTS = ("xy", "x", "y")
#: The follower rules' names (the registry in `rule_kinds`).
RULES = _rule_names()
#: Readings of the paper (docs/model.md, "Readings of the paper"): each a
#: hypothesis about the paper's tool, applied to every case at once.
FRAME_RULES = ("copy", "static", "follower")
FICTITIOUS = ("neutral", "reference")
DISTANCES = ("euclidean", "squared", "manhattan")
TIES = ("+x", "-x")
#: rule.K_scaling: K as given, or K a² (K the coefficient at spacing a = 1)
K_SCALINGS = ("none", "a2")
#: relaxation.method: the paper's Jacobi steps, or their Chebyshev semi-iteration
RELAXATION_METHODS = ("jacobi", "chebyshev")


def _positive(owner: str, name: str, v) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0) or not math.isfinite(v):
        raise ValueError(f"{owner}.{name} must be a positive number, got {v!r}")


def _choice(owner: str, name: str, v, accepted) -> None:
    if v not in accepted:
        raise ValueError(f"unknown {owner}.{name} {v!r}; accepted: {', '.join(accepted)}")


@dataclass(frozen=True)
class Lattice:
    """A 2D lattice: one of `LATTICES`, spacing `a`.

    `b` is the second spacing of the rectangular, centred rectangular and
    oblique lattices; `angle` (degrees) the angle between the oblique
    lattice's two primitive vectors. For the honeycomb `a` is the bond length.
    `rotation` (degrees, anticlockwise) turns the whole lattice (primitive
    vectors and basis) about the origin before its sites are clipped to the
    shape; 0 is the orientation of `pbd.lattice`'s docstring.
    """

    kind: str = "square"
    a: float = 1.0
    b: Optional[float] = None
    angle: Optional[float] = None
    rotation: float = 0.0

    def __post_init__(self):
        _choice("lattice", "kind", self.kind, LATTICES)
        _positive("lattice", "a", self.a)
        if self.b is not None:
            _positive("lattice", "b", self.b)
        if self.angle is not None and not (0 < self.angle < 180):
            raise ValueError(f"lattice.angle must be in (0, 180) degrees, got {self.angle!r}")
        if isinstance(self.rotation, bool) or not isinstance(self.rotation, (int, float)) or not math.isfinite(self.rotation):
            raise ValueError(f"lattice.rotation must be a finite angle in degrees, got {self.rotation!r}")
        if self.kind in ("rectangular", "centred_rectangular", "oblique") and self.b is None:
            object.__setattr__(self, "b", {"rectangular": 1.5, "centred_rectangular": 1.5, "oblique": 1.2}[self.kind] * self.a)
        if self.kind == "oblique" and self.angle is None:
            object.__setattr__(self, "angle", 75.0)

    @property
    def coordination(self) -> int:
        return COORDINATION[self.kind]


@dataclass(frozen=True)
class Neighbours:
    """The neighbourhood: the `k` nearest sites (None: the coordination
    number), plus a second shell for second-gradient interaction."""

    k: Optional[int] = None
    second_shell: bool = False
    #: where equally near sites are cut when k cuts a shell: by polar angle
    #: counted from "+x" (smaller first) or from "-x"
    tie: str = "+x"

    def __post_init__(self):
        if self.k is not None and (isinstance(self.k, bool) or not isinstance(self.k, int) or self.k < 1):
            raise ValueError(f"neighbours.k must be an integer >= 1, got {self.k!r}")
        _choice("neighbours", "tie", self.tie, TIES)


@dataclass(frozen=True)
class Frame:
    """The frame rule: `copy` (each frame site moves with its assigned body
    site(s), the nearest, the paper's "same movement of the assigned
    point"), `static` (the frame stays at its reference position) or
    `follower` (it copies the nearest followers, never a leader: "an
    assigned follower of its competence")."""

    rule: str = "copy"

    def __post_init__(self):
        _choice("frame", "rule", self.rule, FRAME_RULES)


@dataclass(frozen=True)
class Relaxation:
    """How the followers relax once the leaders have stopped.

    `method` "jacobi" (default, as the paper ran) repeats the step;
    "chebyshev" combines each step with the positions two steps back under
    a global schedule (`pbd.chebyshev`), from `delay` steps after the
    leaders' last move. `tol`, if set, stops the run once the distance to
    the fixed point (RMS over the followers, over the pull) is below it:
    the distance itself where the fixed point is computed, else its bound
    from the step's increment and the spectral gap.
    """

    method: str = "jacobi"
    delay: int = 0
    tol: Optional[float] = None

    def __post_init__(self):
        _choice("relaxation", "method", self.method, RELAXATION_METHODS)
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or self.delay < 0:
            raise ValueError(f"relaxation.delay must be an integer >= 0, got {self.delay!r}")
        if self.tol is not None:
            _positive("relaxation", "tol", self.tol)


@dataclass(frozen=True)
class Rule:
    """The follower rule: one of `RULES` (the registry in `rule_kinds`).

    `K` is the Poisson rule's coefficient. `K_scaling = "a2"` reads it as
    the coefficient at spacing a = 1 and makes the rule use K a² (lattice.a
    in lattice units): the measured remedy for the Poisson rule's 1/a²
    growth of its effective ν at fixed K (`Case.poisson_K`); "none"
    (default) uses K as given. `anchored` (default) makes
    neighbour k vote for x_k + (x0_j - x0_k); `anchored=False` is the
    paper's literal vote x_k. `nu`, `plane` and `damping` are the elastic
    rule's Poisson ratio, plane stress/strain and relaxation factor, `model`
    its energy ("linear" or "neo-hookean"; None: its defaults, filled in).
    `da` is the form of the Poisson rule's da, one of `rule_kinds.DA_FORMS`
    ("linear", the default: -(y0 - y_c)/h). A parameter that the rule does
    not read must keep its default.
    """

    name: str = "barycentre"
    K: float = 0.0
    anchored: bool = True
    nu: Optional[float] = None
    plane: Optional[str] = None
    damping: Optional[float] = None
    K_scaling: str = "none"
    model: Optional[str] = None
    da: str = "linear"

    def __post_init__(self):
        _choice("rule", "name", self.name, RULES)
        _choice("rule", "K_scaling", self.K_scaling, K_SCALINGS)
        if isinstance(self.K, bool) or not isinstance(self.K, (int, float)) or not math.isfinite(self.K):
            raise ValueError(f"rule.K must be a finite number, got {self.K!r}")
        for k, v in _check_rule(self).items():
            object.__setattr__(self, k, v)
        if self.K < 0:
            raise ValueError(f"rule.K must be >= 0 (the Poisson rule contracts the body), got {self.K!r}")


@dataclass(frozen=True)
class Program:
    """A leader displacement program u(t), t the step number (u(0) = 0).

    Either constant `velocity` (units/step) for `ramp_steps` steps then rest,
    or a `table` of rows (step, ux, uy), linearly interpolated and held after
    its last row.
    """

    velocity: tuple[float, float] = (0.0, 0.0)
    ramp_steps: int = 0
    table: Optional[tuple[tuple[float, float, float], ...]] = None

    def __post_init__(self):
        v = tuple(float(c) for c in self.velocity)
        if len(v) != 2 or not all(math.isfinite(c) for c in v):
            raise ValueError(f"velocity must be two finite numbers, got {self.velocity!r}")
        object.__setattr__(self, "velocity", v)
        if isinstance(self.ramp_steps, bool) or not isinstance(self.ramp_steps, int) or self.ramp_steps < 0:
            raise ValueError(f"ramp_steps must be an integer >= 0, got {self.ramp_steps!r}")
        if self.table is not None:
            t = np.asarray(self.table, dtype=float)
            if t.ndim != 2 or t.shape[1] != 3 or len(t) < 1:
                raise ValueError(f"table must be rows of [step, ux, uy], got shape {t.shape}")
            if np.any(np.diff(t[:, 0]) <= 0) or t[0, 0] < 0:
                raise ValueError("table steps must be >= 0 and strictly increasing")
            object.__setattr__(self, "table", tuple(tuple(map(float, r)) for r in t))

    def displacement(self, step) -> np.ndarray:
        """u at the given step(s): shape (..., 2)."""
        s = np.asarray(step, dtype=float)
        if self.table is not None:
            t = np.asarray(self.table)
            st = np.concatenate([[0.0], t[:, 0]]) if t[0, 0] > 0 else t[:, 0]
            ux = np.concatenate([[0.0], t[:, 1]]) if t[0, 0] > 0 else t[:, 1]
            uy = np.concatenate([[0.0], t[:, 2]]) if t[0, 0] > 0 else t[:, 2]
            return np.stack([np.interp(s, st, ux), np.interp(s, st, uy)], axis=-1)
        n = np.clip(s, 0, self.ramp_steps)
        return np.stack([n * self.velocity[0], n * self.velocity[1]], axis=-1)

    @property
    def last_move(self) -> int:
        """The last step at which the program moves."""
        if self.table is not None:
            return int(math.ceil(self.table[-1][0]))
        return self.ramp_steps if any(self.velocity) else 0


@dataclass(frozen=True)
class LeaderRegion:
    """Body sites inside `region` lead with displacement `program`; from
    `release_step` on (if given) they become followers (category change).

    `constrain` names the components the program prescribes: "xy" (a
    clamp, the default), "x" or "y" (a roller grip: the other component
    follows the rule on the PBD side and is free on the FEM side).
    """

    name: str
    region: Box
    program: Program = field(default_factory=Program)
    release_step: Optional[int] = None
    constrain: str = "xy"

    @property
    def components(self) -> tuple[bool, bool]:
        """Whether the program prescribes (u_x, u_y)."""
        return ("x" in self.constrain, "y" in self.constrain)

    def __post_init__(self):
        _choice("leaders", "constrain", self.constrain, CONSTRAINTS)
        if self.release_step is not None and (
            isinstance(self.release_step, bool) or not isinstance(self.release_step, int) or self.release_step < 1
        ):
            raise ValueError(f"release_step must be an integer >= 1, got {self.release_step!r}")


@dataclass(frozen=True)
class Fracture:
    """Bond breaking: a bond breaks the first step its length exceeds the
    threshold of its shell; broken neighbours are replaced by fictitious
    points placed at factor `s` of the lattice bond (s = 1: elastic edges).

    Readings: `fictitious` "neutral" puts the point at x_j(t-1) + s e_jk,
    "reference" at x0_j + s e_jk (s = 1: the broken neighbour's reference
    position); `distance` is the measure compared with the threshold
    ("euclidean" |d|, "squared" |d|^2, "manhattan" |dx| + |dy|);
    `leader_bonds` False keeps every bond with a leader at one end intact.
    """

    first_shell: float
    second_shell: Optional[float] = None
    s: float = 1.0
    fictitious: str = "neutral"
    distance: str = "euclidean"
    leader_bonds: bool = True

    def __post_init__(self):
        _positive("fracture", "first_shell", self.first_shell)
        if self.second_shell is not None:
            _positive("fracture", "second_shell", self.second_shell)
        if isinstance(self.s, bool) or not isinstance(self.s, (int, float)) or not math.isfinite(self.s) or self.s < 0:
            raise ValueError(f"fracture.s must be a number >= 0, got {self.s!r}")
        _choice("fracture", "fictitious", self.fictitious, FICTITIOUS)
        _choice("fracture", "distance", self.distance, DISTANCES)
        if not isinstance(self.leader_bonds, bool):
            raise ValueError(f"fracture.leader_bonds must be true or false, got {self.leader_bonds!r}")


@dataclass(frozen=True)
class Tracked:
    """A site whose trajectory is plotted: the body site nearest (x, y)."""

    label: str
    x: float
    y: float


@dataclass(frozen=True)
class FEMSettings:
    """How the FEM side solves the case."""

    model: str = "linear"
    nu: float = 0.3
    plane: str = "stress"
    order: int = 2
    h: float = 1.0

    def __post_init__(self):
        _choice("fem", "model", self.model, FEM_MODELS)
        _choice("fem", "plane", self.plane, PLANES)
        lo, hi = NU_INTERVALS[self.plane]
        if isinstance(self.nu, bool) or not isinstance(self.nu, (int, float)) or not (-1 < self.nu < 1):
            raise ValueError(f"fem.nu must be in (-1, 1), got {self.nu!r}")
        if not lo < self.nu < hi:
            raise ValueError(f"fem.nu = {self.nu!r} needs plane stress; accepted for plane {self.plane}: "
                             f"fem.nu in ({lo:g}, {hi:g})")
        if isinstance(self.order, bool) or self.order not in FEM_ORDERS:
            raise ValueError(f"fem.order must be {' or '.join(map(str, FEM_ORDERS))}, got {self.order!r}")
        _positive("fem", "h", self.h)


def _path_safe_name(name) -> None:
    """A case name becomes a directory name (out/NAME, cases/NAME): refuse
    what would write elsewhere."""
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"case name must be a non-empty string, got {name!r}")
    if any(c in name for c in "/\\\0") or name.startswith(".") or name != name.strip():
        raise ValueError(f"case name {name!r} cannot be a directory name; accepted: letters, digits, '_', '-', "
                         "'.', not starting with '.', no path separators")


@dataclass(frozen=True)
class Case:
    """One experiment, run by both engines.

    `steps` is the number of PBD steps; `saved_steps` the steps the paper's
    figure shows; `figure_field` the pseudo-energy it contours; `gauge` the
    section over which the effective Poisson ratio is measured (default:
    the shape's own gauge section); `relax_tol`, if set, stops the run once
    max PE2 falls below it after the leaders have stopped (a residual: it
    does not bound the distance to the fixed point, `relaxation.tol` does);
    `relaxation` how the followers relax.
    """

    name: str
    description: str
    shape: Shape
    lattice: Lattice = field(default_factory=Lattice)
    neighbours: Neighbours = field(default_factory=Neighbours)
    rule: Rule = field(default_factory=Rule)
    leaders: tuple[LeaderRegion, ...] = ()
    fracture: Optional[Fracture] = None
    steps: int = 100
    saved_steps: tuple[int, ...] = ()
    tracked: tuple[Tracked, ...] = ()
    figure_field: str = "pe1"
    gauge: Optional[Box] = None
    relax_tol: Optional[float] = None
    fem: FEMSettings = field(default_factory=FEMSettings)
    frame: Frame = field(default_factory=Frame)
    relaxation: Relaxation = field(default_factory=Relaxation)

    def __post_init__(self):
        _path_safe_name(self.name)
        if not isinstance(self.shape, (Rectangle, ASTMD638, Polygon)):
            raise ValueError(f"shape must be a Rectangle, ASTMD638 or Polygon, got {type(self.shape).__name__}")
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 0:
            raise ValueError(f"steps must be an integer >= 0, got {self.steps!r}")
        object.__setattr__(self, "leaders", tuple(self.leaders))
        object.__setattr__(self, "saved_steps", tuple(int(s) for s in self.saved_steps))
        object.__setattr__(self, "tracked", tuple(self.tracked))
        if not self.leaders:
            raise ValueError("a case needs at least one leader region")
        bad = [s for s in self.saved_steps if s < 0 or s > self.steps]
        if bad:
            raise ValueError(f"saved_steps {bad} lie outside the run's steps 0..{self.steps}")
        _choice("case", "figure_field", self.figure_field, FIGURE_FIELDS)
        if self.relax_tol is not None:
            _positive("case", "relax_tol", self.relax_tol)
        if self.gauge is None:
            object.__setattr__(self, "gauge", self.shape.gauge())
        if self.fracture is not None and self.fracture.second_shell is not None and not self.neighbours.second_shell:
            raise ValueError("fracture.second_shell is set but neighbours.second_shell is false")

    def with_fem(self, **changes) -> "Case":
        """This case with FEM settings changed (`FEMSettings` field names;
        None keeps the case's value), checked once, here."""
        changes = {k: v for k, v in changes.items() if v is not None}
        return replace(self, fem=replace(self.fem, **changes)) if changes else self

    @property
    def k(self) -> int:
        """The number of nearest neighbours of the first shell."""
        return self.neighbours.k if self.neighbours.k is not None else self.lattice.coordination

    def leader_displacements(self, step) -> np.ndarray:
        """Displacement of each leader region at step(s): (..., n_regions, 2)."""
        return np.stack([r.program.displacement(step) for r in self.leaders], axis=-2)

    @property
    def poisson_K(self) -> float:
        """The coefficient the Poisson rule uses: rule.K, times lattice.a²
        under rule.K_scaling = "a2"; 0 for every other rule."""
        if not _rule_kind(self.rule).lateral:
            return 0.0
        K = float(self.rule.K)
        return K * float(self.lattice.a) ** 2 if self.rule.K_scaling == "a2" else K

    @property
    def loading_steps(self) -> int:
        """The last step at which any leader moves."""
        return max(r.program.last_move for r in self.leaders)

    def max_leader_displacement(self) -> float:
        """The largest leader displacement magnitude over the run."""
        # Every program is piecewise linear in the step with breakpoints at
        # its ramp end or table rows, and |u| is convex on each piece: its
        # largest value over the integer steps is at the integers next to a
        # breakpoint or at the ends (no array over all steps: a run of 10^6
        # steps would allocate ~100 MB here).
        cand = [0.0, float(self.steps)]
        for r in self.leaders:
            pr = r.program
            cand += [float(pr.ramp_steps)] if pr.table is None else [row[0] for row in pr.table]
        c = np.asarray(cand)
        s = np.unique(np.clip(np.concatenate([np.floor(c), np.ceil(c)]), 0, self.steps))
        u = self.leader_displacements(s)
        return float(np.max(np.linalg.norm(u, axis=-1))) if u.size else 0.0
