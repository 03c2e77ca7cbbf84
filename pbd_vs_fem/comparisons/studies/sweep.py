"""The calibration's configuration space: the lattices and their parameters,
the neighbourhoods, rules and loads swept, the standard specimen, and the
case of one configuration under one load (see `calibration`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional

from ... import rule_kinds
from ...case import (COORDINATION, LATTICES, Case, FEMSettings, Lattice, LeaderRegion, Neighbours, Program, Relaxation,
                     Rule)
from ...geometry import Box, Rectangle
from ...pbd import rules

#: Side of the standard specimen (lattice units) and of the quick one.
SPECIMEN_SIDE = 24.0
QUICK_SIDE = 12.0
#: Imposed strain of every load.
STRAIN = 0.01
#: Depth of the leader bands (lattice units).
BAND = 1.0
#: Poisson coefficients of the sweep.
POISSON_K = (0.001, 0.003, 0.01, 0.03)
NEIGHBOURHOODS = ("cn", "cn-1", "2nd-shell")
#: The elastic rule (a material: P1 elasticity on the lattice's triangles at its ν) is swept at one
#: neighbourhood: its balance reads the triangles, not the neighbour lists.
ELASTIC_NEIGHBOURHOOD = "cn"
#: The elastic rule's energies swept (`Rule.model`): the linear one and the neo-Hookean one, whose
#: small-strain limit it is; at the sweep's `STRAIN` their readings differ by O(STRAIN).
ELASTIC_MODELS = ("linear", "neo-hookean")
LOADS = ("tension_x", "tension_y", "shear")
#: Relaxation of the rules without exact equilibrium (distance-weighted):
#: the paper's Jacobi steps, stopped once the bound on the RMS distance to
#: the fixed point over the followers (`pbd.chebyshev.residual_bound`:
#: rho |dx| / (1 - lambda_max) from the step's increment, the spectrum of
#: the step at the reference weights) is below RELAX_TOL of the pull
#: (`Relaxation.tol`), or after RELAX_STEPS steps.
RELAX_TOL = 1e-8
RELAX_STEPS = 20_000
#: FEM settings of the calibration (P2 on h = 2: against h = 1 on the 24-unit
#: specimen ν_fit moves by < 1e-3 and the error left at it by < 2 % (square
#: barycentre and hexagonal second-shell Poisson, all three loads), at an
#: eighth of the cost; the field error of the FEM side stays far below the
#: PBD-FEM differences being measured).
FEM_ORDER, FEM_H = 2, 2.0
#: The lattices of the sweep and their parameters (the catalogue's choices).
LATTICE_PARAMS = {
    "square": Lattice("square"),
    "rectangular": Lattice("rectangular", a=1.0, b=1.5),
    "centred_rectangular": Lattice("centred_rectangular", a=1.0, b=1.5),
    "oblique": Lattice("oblique", a=1.0, b=1.2, angle=75.0),
    "hexagonal": Lattice("hexagonal"),
    "honeycomb": Lattice("honeycomb"),
}

#: fit_status "no isotropic continuum fits" where the error left at ν_fit exceeds this fraction of the
#: imposed displacement.
FIT_FRACTION = 0.05

@dataclass(frozen=True)
class Config:
    """One configuration of the sweep: lattice, neighbourhood, rule (and K,
    and the elastic rule's energy `model`: None for the other rules, filled
    in with the rule's default)."""

    lattice: str
    neighbourhood: str
    rule: str
    K: float = 0.0
    model: Optional[str] = None

    def __post_init__(self):
        if self.lattice not in LATTICES:
            raise ValueError(f"unknown lattice {self.lattice!r}; accepted: {', '.join(LATTICES)}")
        if self.neighbourhood not in NEIGHBOURHOODS:
            raise ValueError(f"unknown neighbourhood {self.neighbourhood!r}; accepted: {', '.join(NEIGHBOURHOODS)}")
        # ValueError naming the accepted rules, or the energies where the rule reads none or another
        object.__setattr__(self, "model", self.rule_of().model)

    def rule_of(self, K: Optional[float] = None, K_scaling: str = "none") -> Rule:
        """The configuration's `Rule` (at coefficient `K` and `K_scaling`
        where given: the roller grips' K/4 at a/2)."""
        return Rule(self.rule, K=self.K if K is None else K, K_scaling=K_scaling, model=self.model)

    @property
    def finite_strain(self) -> bool:
        """The rule is the elastic rule on a finite-strain energy (asked of the registry)."""
        energy = rules.elastic_model(self.rule_of())
        return energy is not None and energy.finite_strain

    def small_strain(self) -> "Config":
        """The configuration of this one's small-strain limit: the elastic
        rule's first energy that is not finite-strain (its tangent at F = I:
        the neo-Hookean rule's is the linear P1 stiffness exactly); the
        configuration itself for every other rule."""
        if not self.finite_strain:
            return self
        linear = next(m for m in rule_kinds.ELASTIC_MODELS.values() if not m.finite_strain)
        return dataclasses.replace(self, model=linear.name)

    @property
    def label(self) -> str:
        """The rule and its energy, for case names: "poisson", "elastic_neo-hookean"."""
        return self.rule if self.model is None else f"{self.rule}_{self.model}"

    def key(self, specimen: "Specimen") -> tuple:
        """Everything that defines this configuration's rows."""
        return (self.lattice, self.neighbourhood, self.rule, f"{float(self.K):g}", self.model or "",
                f"{LATTICE_PARAMS[self.lattice].a:g}", specimen.label)

    @property
    def neighbours(self) -> Neighbours:
        cn = COORDINATION[self.lattice]
        if self.neighbourhood == "cn":
            return Neighbours()
        if self.neighbourhood == "cn-1":
            return Neighbours(k=cn - 1)
        return Neighbours(second_shell=True)


@dataclass(frozen=True)
class Specimen:
    """The rectangle the sweep loads: its shape and the FEM settings."""

    width: float = SPECIMEN_SIDE
    height: float = SPECIMEN_SIDE
    nu: float = 0.3
    order: int = FEM_ORDER
    h: float = FEM_H

    @property
    def label(self) -> str:
        """The specimen as one string (a resume key)."""
        return f"{self.width:g}x{self.height:g} nu{self.nu:g} P{self.order} h{self.h:g}"

    @property
    def gauge(self) -> Box:
        W, H = self.width, self.height  # (`h` is the mesh size)
        return Box(0.25 * W, 0.75 * W, 0.25 * H, 0.75 * H)


def sweep(quick: bool = False) -> tuple[Config, ...]:
    """The configurations of the full (or quick) sweep, in table order."""
    if quick:
        return (
            Config("square", "cn", "barycentre"),
            Config("square", "cn", "poisson", 0.01),
            Config("hexagonal", "cn", "barycentre"),
            Config("hexagonal", "cn", "distance_weighted"),
            Config("hexagonal", "cn", "elastic"),
            Config("hexagonal", "cn", "elastic", model="neo-hookean"),
        )
    out = []
    for lat in LATTICES:
        for nb in NEIGHBOURHOODS:
            out.append(Config(lat, nb, "barycentre"))
            out.append(Config(lat, nb, "distance_weighted"))
            out += [Config(lat, nb, "poisson", K) for K in POISSON_K]
            if nb == ELASTIC_NEIGHBOURHOOD:
                out += [Config(lat, nb, "elastic", model=m) for m in ELASTIC_MODELS]
    return tuple(out)


def specimen_case(config: Config, load: str, specimen: Specimen, a: Optional[float] = None) -> Case:
    """The case of one configuration under one load on the specimen (at
    lattice spacing `a`, default the sweep's; b scales with it)."""
    if load not in LOADS:
        raise ValueError(f"unknown load {load!r}; accepted: {', '.join(LOADS)}")
    W, H = specimen.width, specimen.height
    if load == "tension_x":
        held, moved, d = Box(xmax=BAND), Box(xmin=W - BAND), (STRAIN * W, 0.0)
    elif load == "tension_y":
        held, moved, d = Box(ymax=BAND), Box(ymin=H - BAND), (0.0, STRAIN * H)
    else:
        held, moved, d = Box(ymax=BAND), Box(ymin=H - BAND), (STRAIN * H, 0.0)
    relax = not rules.lookup(config.rule).exact_equilibrium  # relaxed by the Jacobi steps to RELAX_TOL
    lat = LATTICE_PARAMS[config.lattice]
    if a is not None and a != lat.a:
        lat = dataclasses.replace(lat, a=a, b=None if lat.b is None else lat.b * a / lat.a)
    return Case(
        name=f"calibration_{config.lattice}_{config.neighbourhood}_{config.label}_{config.K:g}_{load}",
        description=f"Calibration specimen {W:g} x {H:g}, {load}, strain {STRAIN:g}.",
        shape=Rectangle(W, H),
        lattice=lat,
        neighbours=config.neighbours,
        rule=config.rule_of(),
        leaders=(
            LeaderRegion("held", held),
            LeaderRegion("moved", moved, Program(velocity=d, ramp_steps=1)),
        ),
        steps=RELAX_STEPS if relax else 1,
        gauge=specimen.gauge,
        relaxation=Relaxation(tol=RELAX_TOL) if relax else Relaxation(),
        fem=FEMSettings(nu=specimen.nu, order=specimen.order, h=specimen.h),
    )


