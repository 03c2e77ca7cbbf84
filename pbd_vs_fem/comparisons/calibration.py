"""Calibration: what each lattice and rule choice is as a material.

The sweep runs lattice (all six) x neighbourhood (k = CN, k = CN - 1, the
second shell) x rule (barycentre, distance-weighted, poisson over a range of
K) x load (tension along x, tension along y, shear) on one standard
specimen, and writes per row ν_gauge, ν_fit (measured under clamped grips,
which prescribe u_y = 0), its uncertainty and status, the error left at
ν_fit and its split into lattice and model-form error, the energy scale
(total PE1 over FEM strain energy at E = 1 and ν_fit: a ratio of quadratic
forms, not a modulus) and an anisotropy measure (the tension-x row against
the tension-y row of the same configuration). Per configuration, the same
on every load row: the rule's bulk operator from its stencil
(`stencil.bulk_tensor`: C, ν_bulk, elastic distance, flags), PE1's
stiffness of affine strains (`stencil.pseudo_energy_stiffness`), ν
under roller grips at 0, 30, 45 and 90 degrees to the lattice (the lattice
turned, `Lattice.rotation`), each at a and a/2 (first-order extrapolation
at 0 degrees), on the specimen twice as large, and for the Poisson rule at
a/2 with K/4, with `roller_status` naming every empty roller column and
why; the strain a rigid rotation of four corner leaders leaves (PBD and
FEM); and ν_fit of clamped tension x at a/2 with its extrapolation.

The standard specimen is a square of side 24 lattice units. A square makes
the x and y loads geometrically identical, so any x/y difference is the
lattice's own anisotropy; 24 units leave a central gauge square (12 x 12)
six units away from the leader bands, with a few hundred sites in it on
every lattice, while one configuration (three loads, one PBD equilibrium
and about 25 FEM solves each) stays near a second, so the full sweep runs
in minutes on two cores. The leader bands are one lattice unit deep (at
least one column of sites on every lattice), clamped (both components
imposed, as the grips of the ASTM cases): tension moves the far band by 1 %
of the side, shear moves the top band along x by 1 % of the side. Strains
of 1 % keep the linear FEM model and the distance-weighted rule in their
small-strain range.

Each configuration is one task (its three loads share the model building
and give the anisotropy). Tasks run over a process pool (or a Dask
cluster); after each finished task the CSV is rewritten atomically, so an
interrupted sweep resumes by skipping the configurations already written.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Optional

import numpy as np
import scipy.sparse as sp

from ..case import COORDINATION, LATTICES, Case, FEMSettings, LeaderRegion, Lattice, Neighbours, Program, Rule
from ..geometry import Box, Rectangle
from ..io import write_text
from . import engines
from .energy import total_pe1
from .fields import follower_field
from .solve import solve_both
from .fit import fit_nu
from .metrics import displacement_error, nu_gauge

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
LOADS = ("tension_x", "tension_y", "shear")
#: Relaxation of the rules without exact equilibrium (distance-weighted):
#: stop once the largest step of a site is below RELAX_TOL x displacement.
RELAX_TOL = 1e-10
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

#: The rule's bulk constants (stencil.bulk_tensor), the same for every load of a configuration.
BULK_COLUMNS = ("C11", "C22", "C12", "C66", "C16", "C26", "nu_bulk", "elastic_distance", "anisotropy_bulk",
                "bulk_flags")
#: PE1's stiffness under affine strain (stencil.pseudo_energy_stiffness): not the rule's operator.
PSEUDO_COLUMNS = ("pseudo_energy_C11", "pseudo_energy_C22", "pseudo_energy_C12", "pseudo_energy_C66")
#: Roller-grip tension (PBD equilibrium, ν_gauge): along x (0°) and y (90°) at spacing a; at a/2 and
#: the first-order extrapolation a -> 0; on the specimen twice as large; at a/2 with K/4 (K ∝ a²).
ROLLER_COLUMNS = ("nu_roller", "nu_roller_90", "nu_roller_half", "nu_roller_extrapolated", "nu_roller_2L",
                  "nu_roller_half_K_a2")
#: Roller-grip tension at 30 and 45 degrees to the lattice (the lattice turned, `ROLLER_ANGLES`), and every
#: angle at a/2; why a roller or rotation column is empty ("ok" if none is); the strain a rigid rotation of
#: the leaders leaves (`rotation_columns`); ν_fit of tension x at a/2 and its first-order extrapolation.
ANGLE_COLUMNS = ("nu_roller_30", "nu_roller_45", "nu_roller_90_half", "nu_roller_30_half", "nu_roller_45_half",
                 "roller_status", "rotation_strain_small", "rotation_strain_30", "rotation_strain_small_fem",
                 "rotation_strain_30_fem", "nu_fit_half", "nu_fit_extrapolated", "nu_fit_half_status")
COLUMNS = (
    "lattice", "neighbourhood", "k", "second_shell", "rule", "K", "load", "a", "specimen",
    "n_sites", "pbd_state", "nu_gauge_pbd", "nu_gauge_fem_at_fit", "nu_fit", "nu_fit_sigma", "fit_status",
    "error_rms_at_fit", "error_rms_lattice", "error_rms_model",
    "error_rms_nu0", "error_rms_nu03", "energy_scale", "anisotropy_nu", "anisotropy_energy",
) + BULK_COLUMNS + PSEUDO_COLUMNS + ROLLER_COLUMNS + ANGLE_COLUMNS + ("status", "seconds")
KEY = ("lattice", "neighbourhood", "rule", "K", "a", "specimen")
#: fit_status "no isotropic continuum fits" where the error left at ν_fit exceeds this fraction of the
#: imposed displacement.
FIT_FRACTION = 0.05
#: Half-width of the ν stencil of the curvature behind nu_fit_sigma.
SIGMA_STEP = 0.01


@dataclass(frozen=True)
class Config:
    """One configuration of the sweep: lattice, neighbourhood, rule (and K)."""

    lattice: str
    neighbourhood: str
    rule: str
    K: float = 0.0

    def __post_init__(self):
        if self.lattice not in LATTICES:
            raise ValueError(f"unknown lattice {self.lattice!r}; accepted: {', '.join(LATTICES)}")
        if self.neighbourhood not in NEIGHBOURHOODS:
            raise ValueError(f"unknown neighbourhood {self.neighbourhood!r}; accepted: {', '.join(NEIGHBOURHOODS)}")
        from ..pbd.rules import names

        if self.rule not in names():
            raise ValueError(f"unknown rule {self.rule!r}; accepted: {', '.join(names())}")

    def key(self, specimen: "Specimen") -> tuple:
        """Everything that defines this configuration's rows."""
        return (self.lattice, self.neighbourhood, self.rule, f"{float(self.K):g}",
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
        )
    out = []
    for lat in LATTICES:
        for nb in NEIGHBOURHOODS:
            out.append(Config(lat, nb, "barycentre"))
            out.append(Config(lat, nb, "distance_weighted"))
            out += [Config(lat, nb, "poisson", K) for K in POISSON_K]
    return tuple(out)


def specimen_case(config: Config, load: str, specimen: Specimen, a: Optional[float] = None) -> Case:
    """The case of one configuration under one load on the specimen (at
    lattice spacing `a`, default the sweep's; b scales with it)."""
    import dataclasses

    if load not in LOADS:
        raise ValueError(f"unknown load {load!r}; accepted: {', '.join(LOADS)}")
    W, H = specimen.width, specimen.height
    if load == "tension_x":
        held, moved, d = Box(xmax=BAND), Box(xmin=W - BAND), (STRAIN * W, 0.0)
    elif load == "tension_y":
        held, moved, d = Box(ymax=BAND), Box(ymin=H - BAND), (0.0, STRAIN * H)
    else:
        held, moved, d = Box(ymax=BAND), Box(ymin=H - BAND), (STRAIN * H, 0.0)
    relax = config.rule == "distance_weighted"
    lat = LATTICE_PARAMS[config.lattice]
    if a is not None and a != lat.a:
        lat = dataclasses.replace(lat, a=a, b=None if lat.b is None else lat.b * a / lat.a)
    return Case(
        name=f"calibration_{config.lattice}_{config.neighbourhood}_{config.rule}_{config.K:g}_{load}",
        description=f"Calibration specimen {W:g} x {H:g}, {load}, strain {STRAIN:g}.",
        shape=Rectangle(W, H),
        lattice=lat,
        neighbours=config.neighbours,
        rule=Rule(config.rule, K=config.K),
        leaders=(
            LeaderRegion("held", held),
            LeaderRegion("moved", moved, Program(velocity=d, ramp_steps=1)),
        ),
        steps=RELAX_STEPS if relax else 1,
        gauge=specimen.gauge,
        relax_tol=RELAX_TOL * STRAIN * max(W, H) if relax else None,
        fem=FEMSettings(nu=specimen.nu, order=specimen.order, h=specimen.h),
    )


def _one_load(config: Config, load: str, specimen: Specimen) -> dict:
    from .compare import CLAMP
    from .continuum import error_split

    case = specimen_case(config, load, specimen)
    solved = solve_both(case, every=None, clamp=CLAMP)
    model, kind, x, sites, field = solved.pbd_model, solved.kind, solved.positions, solved.sites, solved.field
    tr = solved.trajectory
    if solved.exact:
        state = "equilibrium"
    else:
        state = "relaxed" if tr.converged else f"not converged after {int(tr.steps[-1])} steps"
    P = engines.pbd()
    d = case.leader_displacements(case.steps)
    scale = case.max_leader_displacement()
    err = field.error_function(sites.u, d, scale)
    fit = fit_nu(err)
    axis = 1 if load == "tension_y" else 0
    nu_best = fit.nu if fit.identifiable else specimen.nu
    u_fit = field.at(d, nu_best)
    gauge_ok = load != "shear"
    energy = float(total_pe1(P.pe1(model, x), kind)) / float(field.solution(d, nu_best).strain_energy)
    split = error_split(model, sites, u_fit, scale, specimen.h, CLAMP)
    sigma = nu_sigma(err, fit, len(sites))
    return {
        "nu_fit_sigma": sigma,
        "fit_status": fit_status(fit, displacement_error(sites.u, u_fit, scale).rms),
        "error_rms_lattice": split["error_rms_lattice"],
        "error_rms_model": split["error_rms_model"],
        "n_sites": int(len(sites)),
        "pbd_state": state,
        "nu_gauge_pbd": nu_gauge(sites.points, sites.u, case.gauge, axis) if gauge_ok else float("nan"),
        "nu_gauge_fem_at_fit": nu_gauge(sites.points, u_fit, case.gauge, axis) if gauge_ok else float("nan"),
        "nu_fit": fit.nu,
        "error_rms_at_fit": displacement_error(sites.u, u_fit, scale).rms,
        "error_rms_nu0": err(0.0),
        "error_rms_nu03": err(0.3),
        "energy_scale": energy,
    }


def fit_at(config: Config, specimen: Specimen, a: float, load: str = "tension_x") -> tuple[float, str]:
    """ν_fit and its `fit_status` of one load at lattice spacing `a` (the
    refinement column: the same specimen, clamps and FEM settings)."""
    from .compare import CLAMP

    case = specimen_case(config, load, specimen, a=a)
    solved = solve_both(case, every=None, clamp=CLAMP)
    d = case.leader_displacements(case.steps)
    scale = case.max_leader_displacement()
    err = solved.field.error_function(solved.sites.u, d, scale)
    fit = fit_nu(err)
    state = "" if solved.exact or solved.trajectory.converged else f"; PBD not converged after {int(solved.trajectory.steps[-1])} steps"
    return fit.nu, fit_status(fit, float(err(fit.nu)) if fit.identifiable else math.nan) + state


def nu_sigma(err, fit, n_sites: int) -> float:
    """An uncertainty of ν_fit from the curvature of the error at it.

    With e(ν) the RMS error over M sites, the sum of squares is S = M e²; a
    least-squares fit whose residual at the optimum were independent noise
    would have standard error sigma² = (S / (M - 1)) / (S''/2), i.e.
    sigma = e * sqrt(2 / (M - 1) / (M (e²)'')) with (e²)'' from a central
    difference of ±SIGMA_STEP. The residual here is a smooth field, not
    noise, so this is a lower bound; it is infinite on a flat curve, NaN
    at the search bound (no interior minimum to take the curvature of).
    """
    from .fit import NU_BOUNDS

    if not fit.identifiable:
        return math.inf
    nu = fit.nu
    if nu - SIGMA_STEP <= NU_BOUNDS[0] or nu + SIGMA_STEP >= NU_BOUNDS[1]:
        return math.nan
    e0, em, ep = (float(err(v)) ** 2 for v in (nu, nu - SIGMA_STEP, nu + SIGMA_STEP))
    curv = (ep - 2 * e0 + em) / SIGMA_STEP**2
    if not curv > 0 or n_sites < 2:
        return math.inf
    return float(math.sqrt(e0 * 2.0 / ((n_sites - 1) * curv)))


def fit_status(fit, error_at_fit: float) -> str:
    """"ok", "flat" (no ν is better than another), "at bound" (the best ν
    is at the end of the search range), or "no isotropic continuum fits"
    (the error left exceeds `FIT_FRACTION` of the imposed displacement)."""
    from .fit import NU_BOUNDS

    if not fit.identifiable:
        return "flat"
    if min(abs(fit.nu - b) for b in NU_BOUNDS) < 1e-3:
        return "at bound"
    if error_at_fit > FIT_FRACTION:
        return "no isotropic continuum fits"
    return "ok"


#: Roller-grip tension directions, degrees from the lattice's first primitive vector: 0 and 90 pull along
#: x and y of the lattice as built; 30 and 45 pull along x of the lattice turned by -30 and -45 degrees
#: (`Lattice.rotation`), on the same specimen.
ROLLER_ANGLES = (0, 30, 45, 90)
#: Rigid rotations of the leaders (four corner sites turned about the specimen's centre): the
#: linearised small one (the strain is linear in its angle, reported per radian) and a finite one.
ROTATION_SMALL, ROTATION_FINITE = 1e-3, math.radians(30.0)
#: An equilibrium is accepted where one Jacobi step moves no follower by more than this fraction of the
#: largest displacement (the leaders' or the state's).
EQUILIBRIUM_TOL = 1e-8


def roller_case(config: Config, specimen: Specimen, axis: int = 0, a: Optional[float] = None,
                K: Optional[float] = None, scale: float = 1.0, angle: float = 0.0,
                K_scaling: str = "none") -> Case:
    """Tension between roller grips along x (axis 0) or y (1): the bands
    prescribe only the pulled component, one corner row of the held band
    is clamped (it fixes the free translation). `angle` (degrees) turns the
    lattice by -angle, so that the pull is at +angle to its first vector.
    `K_scaling` is the rule's (`Rule.K_scaling`: "a2" scales K with a²)."""
    import dataclasses

    W, H = specimen.width * scale, specimen.height * scale
    lat = LATTICE_PARAMS[config.lattice]
    if a is not None:
        lat = dataclasses.replace(lat, a=a, b=None if lat.b is None else lat.b * a / lat.a)
    if angle:
        lat = dataclasses.replace(lat, rotation=-float(angle))
    pin = 0.45 * lat.a
    if axis == 0:
        held, moved, corner, d, c = Box(xmax=BAND), Box(xmin=W - BAND), Box(xmax=BAND, ymax=pin), (STRAIN * W, 0.0), "x"
    else:
        held, moved, corner, d, c = Box(ymax=BAND), Box(ymin=H - BAND), Box(ymax=BAND, xmax=pin), (0.0, STRAIN * H), "y"
    return Case(
        name=f"calibration_roller_{config.lattice}_{config.neighbourhood}_{config.rule}_{axis}",
        description=f"Roller-grip tension on {W:g} x {H:g}.", shape=Rectangle(W, H), lattice=lat,
        neighbours=config.neighbours, rule=Rule(config.rule, K=config.K if K is None else K, K_scaling=K_scaling),
        leaders=(LeaderRegion("corner", corner), LeaderRegion("held", held, constrain=c),
                 LeaderRegion("moved", moved, Program(velocity=d, ramp_steps=1), constrain=c)),
        steps=1, gauge=Box(0.25 * W, 0.75 * W, 0.25 * H, 0.75 * H),
    )


def unreached(model) -> np.ndarray:
    """(n_body, 2) bool: the displacement components (of sites not
    prescribed in them) from which the rule's votes reach no prescribed
    site. Their set is closed under the row-stochastic votes, so the
    fixed-point system is singular there: with no source they stay at rest
    under the Jacobi steps; with one (the Poisson coupling) they drift."""
    from scipy.sparse.csgraph import breadth_first_order

    from ..pbd.engine import fixed_point_system, prescribed

    W, _ = fixed_point_system(model)
    nb = model.n_body
    fixed = np.zeros((nb, 2), dtype=bool)
    lid = np.flatnonzero(model.leaders_at(model.case.steps))
    fixed[lid] = prescribed(model.case)[model.leader_region[lid]]
    # edges k -> j where j votes with k; a super-source (index nb) feeds the prescribed sites
    G = W.T.tocoo()
    out = np.zeros((nb, 2), dtype=bool)
    for c in (0, 1):
        src = np.flatnonzero(fixed[:, c])
        rows = np.concatenate([G.row, np.full(len(src), nb)])
        cols = np.concatenate([G.col, src])
        A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(nb + 1, nb + 1))
        reached = np.zeros(nb + 1, dtype=bool)
        reached[breadth_first_order(A, nb, directed=True, return_predecessors=False)] = True
        out[:, c] = ~reached[:nb] & ~fixed[:, c]
    return out


def solved_equilibrium(model, leader_displacements=None) -> tuple[Optional[np.ndarray], str]:
    """The PBD equilibrium of a linear rule and "ok", or None and why there
    is none: the fixed-point system is singular (a part of the body reaches
    no leader at all), singular and inconsistent (`unreached` components
    with a source: the Jacobi steps drift without bound), or the direct
    solve returns a state that one Jacobi step moves. Where unreached
    components have no source the state is the Jacobi steps' limit from
    rest (they stay at 0) and the reason says so after "ok: "."""
    from .stencil import stacked_operator

    P = engines.pbd()
    if not engines.has_exact_equilibrium(model.case):
        return None, "no exact equilibrium (the rule's weights depend on the configuration)"
    try:
        with np.errstate(all="ignore"):
            x = np.asarray(P.equilibrium(model, leader_displacements), dtype=float)
    except ValueError as e:
        return None, "singular: " + " ".join(str(e).split()).split(";")[0][:120]
    ref = np.asarray(model.reference, dtype=float)
    disp = (np.asarray(model.case.leader_displacements(model.case.steps)) if leader_displacements is None
            else np.asarray(leader_displacements, dtype=float))
    scale = float(np.abs(disp).max()) or 1.0
    A, c = stacked_operator(model)
    n = model.n_body
    gone = unreached(model)
    note = "ok"
    if gone.any():
        comp = "xy"[int(np.flatnonzero(gone.any(axis=0))[0])]
        from ..pbd import rules

        lateral = rules.lookup(model.case.rule).lateral and gone[:, 1].any()
        if np.abs(np.where(gone, np.stack([c[:n], c[n:]], axis=1), 0.0)).max() > 0 or lateral:
            return None, (f"no equilibrium: u_{comp} of {int(gone.sum())} sites reaches no prescribed site "
                          f"(k = {model.case.k}), so the fixed-point system is singular, and a source drives them: "
                          "the Jacobi steps drift without bound")
        x = x.copy()
        x[:n][gone] = ref[:n][gone]  # their limit from rest
        note = (f"ok: u_{comp} of {int(gone.sum())} sites reaches no prescribed site (k = {model.case.k}) and has no "
                "source; it stays at rest under the Jacobi steps (the steps' limit, not a unique equilibrium)")
    u = x - ref
    if not np.all(np.isfinite(u)):
        return None, "no equilibrium: the direct solve is not finite"
    new = A @ np.concatenate([u[:, 0], u[:, 1]]) + c
    fol = np.flatnonzero(np.asarray(model.kind)[:n] == 1)
    r = max(np.abs(new[:n][fol] - u[fol, 0]).max(initial=0.0), np.abs(new[n:][fol] - u[fol, 1]).max(initial=0.0))
    if not r <= EQUILIBRIUM_TOL * max(scale, float(np.abs(u).max())):
        return None, (f"no equilibrium: one Jacobi step from the direct solve moves a follower by {r / scale:.1e} "
                      f"of the pull (k = {model.case.k}: an ill-conditioned or singular system)")
    return x, note


def roller_result(config: Config, specimen: Specimen, **kw) -> tuple[float, str]:
    """(ν_gauge, "ok") of the PBD equilibrium under roller-grip tension,
    (ν_gauge, "ok: ...") with a note where part of it is the Jacobi steps'
    limit from rest (`solved_equilibrium`), or (NaN, why there is none)."""
    case = roller_case(config, specimen, **kw)
    model = engines.pbd().build_model(case)
    x, status = solved_equilibrium(model)
    if x is None:
        return math.nan, status
    sites = follower_field(np.asarray(model.reference), x, np.asarray(model.kind))
    nu = nu_gauge(sites.points, sites.u, case.gauge, kw.get("axis", 0))
    if not math.isfinite(nu):
        return nu, ("ν_gauge undefined: the gauge's strain along the pull is negligible against its largest "
                    f"strain (k = {case.k}: the rule carries the gauge rigidly along the pull, or strains it far "
                    "more across)")
    return nu, status


def roller_nu(config: Config, specimen: Specimen, **kw) -> float:
    """ν_gauge of the PBD equilibrium under roller-grip tension (NaN where
    there is none; `roller_result` says why)."""
    return roller_result(config, specimen, **kw)[0]


def rotation_case(config: Config, specimen: Specimen, fem: bool = False) -> Case:
    """The specimen held at four corner points only, each its own leader
    region, for a rigid rotation of the leaders about the centre. PBD: the
    body's four extreme sites (least and largest x + y and x - y), each
    alone in its box; FEM (`fem`): the rectangle's corner points (the FEM
    answer does not depend on the lattice)."""
    W, H = specimen.width, specimen.height
    lat = LATTICE_PARAMS[config.lattice]
    base = dict(description=f"Rigid rotation of the corners of {W:g} x {H:g}.", shape=Rectangle(W, H), lattice=lat,
                neighbours=config.neighbours, rule=Rule(config.rule, K=config.K), steps=1,
                fem=FEMSettings(nu=specimen.nu, order=specimen.order, h=specimen.h))
    name = f"calibration_rotation_{config.lattice}_{config.neighbourhood}_{config.rule}"
    if fem:
        inf = math.inf
        boxes = (Box(xmax=0.0, ymax=0.0), Box(xmin=W, ymax=0.0), Box(xmax=0.0, ymin=H), Box(xmin=W, ymin=H))
        return Case(name=name, leaders=tuple(LeaderRegion(f"corner{i}", b) for i, b in enumerate(boxes)), **base)
    probe = engines.pbd().build_model(Case(name=name, leaders=(LeaderRegion("probe", Box(xmax=BAND)),), **base))
    ref = np.asarray(probe.reference, dtype=float)[: probe.n_body]
    s, d = ref[:, 0] + ref[:, 1], ref[:, 0] - ref[:, 1]
    picks = (np.argmin(s), np.argmax(d), np.argmin(d), np.argmax(s))
    t = 0.1 * lat.a
    regs = tuple(LeaderRegion(f"corner{i}", Box(xmin=ref[j, 0] - t, xmax=ref[j, 0] + t, ymin=ref[j, 1] - t,
                                                 ymax=ref[j, 1] + t)) for i, j in enumerate(picks))
    return Case(name=name, leaders=regs, **base)


def corner_rotation(points, angle: float, finite: bool) -> np.ndarray:
    """Displacements (4, 2) of the corner points (4, 2) for a rotation by
    `angle` (radians) about their centre: R(angle) - I if `finite`, else its
    linearisation angle (-y, x)."""
    p = np.asarray(points, dtype=float)
    p = p - 0.5 * (p.min(axis=0) + p.max(axis=0))
    if finite:
        R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        return p @ R.T - p
    return angle * np.stack([-p[:, 1], p[:, 0]], axis=1)


def bond_strain(model, x, linear: bool) -> float:
    """Largest strain of a follower's bonds: e . (u_k - u_j) / |e|^2 (the
    linearised strain, zero for an infinitesimal rotation) if `linear`,
    else | |x_k - x_j| / |e| - 1 |."""
    nbh = model.neighbours
    ref = np.asarray(model.reference, dtype=float)
    fol = np.asarray(model.kind)[nbh.rows] == 1
    e = ref[nbh.indices] - ref[nbh.rows]
    if linear:
        du = (x - ref)[nbh.indices] - (x - ref)[nbh.rows]
        s = np.sum(e * du, axis=1) / np.sum(e * e, axis=1)
    else:
        d = x[nbh.indices] - x[nbh.rows]
        s = np.hypot(d[:, 0], d[:, 1]) / np.hypot(e[:, 0], e[:, 1]) - 1.0
    return float(np.abs(s[fol]).max()) if fol.any() else math.nan


def rotation_columns(config: Config, specimen: Specimen) -> dict:
    """The strain a rigid rotation of the leaders (four corner points) leaves
    in the body: PBD per radian at a small angle (linearised bond strain)
    and at 30 degrees (bond stretch); FEM (linear, the specimen's settings)
    the largest |strain| per radian at the small angle (zero up to rounding:
    linear elasticity is objective to first order) and at 30 degrees (not
    zero: it is objective only to first order)."""
    case = rotation_case(config, specimen)
    model = engines.pbd().build_model(case)
    ref = np.asarray(model.reference, dtype=float)[: model.n_body]
    reg = np.asarray(model.leader_region)[: model.n_body]
    corners = np.array([ref[reg == k][0] for k in range(4)])
    out = {}
    xs, status = solved_equilibrium(model, corner_rotation(corners, ROTATION_SMALL, False))
    xf = solved_equilibrium(model, corner_rotation(corners, ROTATION_FINITE, True))[0] if xs is not None else None
    out["rotation_strain_small"] = bond_strain(model, xs, True) / ROTATION_SMALL if xs is not None else math.nan
    out["rotation_strain_30"] = bond_strain(model, xf, False) if xf is not None else math.nan
    if xs is None or status != "ok":
        out["roller_status"] = status
    fcase = rotation_case(config, specimen, fem=True)
    W, H = specimen.width, specimen.height
    pts = np.array([(0.0, 0.0), (W, 0.0), (0.0, H), (W, H)])
    for key, ang, fin in (("rotation_strain_small_fem", ROTATION_SMALL, False),
                          ("rotation_strain_30_fem", ROTATION_FINITE, True)):
        sol = engines.fem_solve_case(fcase, leader_displacements=corner_rotation(pts, ang, fin))
        s = engines.fem_largest_strain(sol)
        out[key] = s if fin else s / ang
    return out


def config_columns(config: Config, specimen: Specimen) -> dict:
    """The columns of a configuration that no load changes: the bulk tensor,
    the pseudo-energy stiffness and the roller-grip ν."""
    from . import stencil as st

    out = {}
    lat = LATTICE_PARAMS[config.lattice]
    probe = engines.pbd().build_model(st.probe_case(lat, config.neighbours, Rule(config.rule, K=config.K),
                                                    side=max(specimen.width, 12.0)))
    if config.rule in ("barycentre", "poisson"):
        b = st.bulk_tensor(probe)
        out.update({k: b.C[k] for k in st.VOIGT})
        out.update(nu_bulk=b.nu_bulk, elastic_distance=b.elastic_distance, anisotropy_bulk=b.anisotropy,
                   bulk_flags=b.flags or "elastic")
    else:
        out["bulk_flags"] = "nonlinear rule: no stencil"
    pe = st.pseudo_energy_stiffness(probe)
    out.update({f"pseudo_energy_{k}": pe[k] for k in ("C11", "C22", "C12", "C66")})
    a = lat.a
    status = {}  # why a column is empty -> the columns

    def roller(key, **kw):
        nu, why = roller_result(config, specimen, **kw)
        out[key] = nu
        if why != "ok":
            status.setdefault(why, []).append(key)
        return nu

    n0 = roller("nu_roller", axis=0)
    n_half = roller("nu_roller_half", axis=0, a=a / 2)
    out["nu_roller_extrapolated"] = 2 * n_half - n0
    roller("nu_roller_90", axis=1)
    roller("nu_roller_90_half", axis=1, a=a / 2)
    for ang in ROLLER_ANGLES[1:-1]:
        roller(f"nu_roller_{ang}", axis=0, angle=ang)
        roller(f"nu_roller_{ang}_half", axis=0, angle=ang, a=a / 2)
    roller("nu_roller_2L", axis=0, scale=2.0)
    if config.rule == "poisson":
        roller("nu_roller_half_K_a2", axis=0, a=a / 2, K=config.K / a**2, K_scaling="a2")
    rot = rotation_columns(config, specimen)
    why = rot.pop("roller_status", None)
    if why:
        status.setdefault(why, []).extend(["rotation_strain_small", "rotation_strain_30"])
    out.update(rot)
    if not math.isfinite(out["nu_roller_extrapolated"]):  # empty because an input is: the same reason
        for keys in status.values():
            if "nu_roller" in keys or "nu_roller_half" in keys:
                keys.append("nu_roller_extrapolated")
                break
    out["roller_status"] = "; ".join(f"{', '.join(keys)}: {why}" for why, keys in status.items()) or "ok"
    return out


def run_config(config: Config, specimen: Specimen = Specimen()) -> list[dict]:
    """The rows (one per load) of one configuration; failures become rows
    with a status, not exceptions, so that one bad configuration (e.g. a
    neighbourhood that leaves sites unconnected) does not stop a sweep."""
    rows = []
    for load in LOADS:
        t0 = time.perf_counter()
        row = {"lattice": config.lattice, "neighbourhood": config.neighbourhood,
               "k": int(config.neighbours.k or COORDINATION[config.lattice]),
               "second_shell": bool(config.neighbours.second_shell), "rule": config.rule,
               "K": float(config.K), "load": load, "a": float(LATTICE_PARAMS[config.lattice].a),
               "specimen": specimen.label}
        try:
            row.update(_one_load(config, load, specimen))
            row["status"] = "ok"
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as e:
            row["status"] = "failed: " + " ".join(str(e).split())[:160]
        row["seconds"] = time.perf_counter() - t0
        rows.append(row)
    by = {r["load"]: r for r in rows}
    tx, ty = by["tension_x"], by["tension_y"]
    a_nu = tx.get("nu_fit", math.nan) - ty.get("nu_fit", math.nan)
    ex, ey = tx.get("energy_scale", math.nan), ty.get("energy_scale", math.nan)
    a_en = ex / ey - 1.0 if ey else math.nan
    try:
        common = config_columns(config, specimen)
    except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as e:
        common = {"bulk_flags": "failed: " + " ".join(str(e).split())[:160]}
    try:
        half, common["nu_fit_half_status"] = fit_at(config, specimen, LATTICE_PARAMS[config.lattice].a / 2)
        common["nu_fit_half"] = half
        common["nu_fit_extrapolated"] = 2 * half - tx.get("nu_fit", math.nan)
    except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as e:
        common["nu_fit_half_status"] = "failed: " + " ".join(str(e).split())[:160]
    for r in rows:
        r["anisotropy_nu"] = a_nu
        r["anisotropy_energy"] = a_en
        r.update(common)
    return rows


# ---------------------------------------------------------------- files ---
def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    return str(v)


def rows_to_csv(rows: Iterable[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in COLUMNS])
    return buf.getvalue()


_TEXT = {"lattice", "neighbourhood", "rule", "load", "specimen", "pbd_state", "fit_status", "bulk_flags", "status",
         "roller_status", "nu_fit_half_status"}
_NUMERIC = set(COLUMNS) - _TEXT - {"second_shell"}


def read_rows(path) -> list[dict]:
    """Rows of a calibration.csv (numbers parsed; blank cells NaN)."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or "lattice" not in reader.fieldnames:
            raise ValueError(f"{path} is not a calibration table (no 'lattice' column)")
        missing = [c for c in KEY if c not in reader.fieldnames]
        if missing:
            raise ValueError(f"{path} is a calibration table of an older layout (no {', '.join(missing)} column); "
                             "accepted: a table written by this version, or an empty directory")
        rows = []
        for line, r in enumerate(reader, start=2):
            out = {}
            for c in COLUMNS:
                v = r.get(c, "")
                if c in _NUMERIC:
                    try:
                        out[c] = float(v) if v not in ("", None) else math.nan
                    except ValueError:
                        raise ValueError(f"{path}, row {line}, column {c!r}: {v!r} is not a number; accepted: a "
                                         "number or an empty cell (rewrite the table with `pbd-vs-fem calibrate`)") from None
                elif c == "second_shell":
                    out[c] = v == "true"
                else:
                    out[c] = v
            out["k"] = int(out["k"]) if math.isfinite(out["k"]) else out["k"]
            rows.append(out)
    return rows


def row_key(r: dict) -> tuple:
    """Everything that defines a row's configuration (`Config.key`)."""
    return (r["lattice"], r["neighbourhood"], r["rule"], f"{float(r['K']):g}", f"{float(r['a']):g}", r["specimen"])


def _order(rows: list[dict], configs, specimen) -> list[dict]:
    rank = {c.key(specimen): i for i, c in enumerate(configs)}
    return sorted(rows, key=lambda r: (rank.get(row_key(r), len(rank)), LOADS.index(r["load"]) if r["load"] in LOADS else 9))


def _fmt(v, digits=3) -> str:
    if isinstance(v, float):
        if not math.isfinite(v):
            return "–"
        v = v + 0.0  # no "-0"
        return f"{v:.{digits}g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
    return str(v)


#: The per-load table (clamped grips): (column, heading).
LOAD_TABLE = (("lattice", "lattice"), ("neighbourhood", "neighbours"), ("k", "k"), ("rule", "rule"), ("K", "K"),
              ("load", "load (clamped)"), ("nu_gauge_pbd", "ν_gauge"), ("nu_fit", "ν_fit"), ("nu_fit_sigma", "σ(ν_fit)"),
              ("fit_status", "fit"), ("error_rms_at_fit", "error at ν_fit"), ("error_rms_lattice", "lattice error"),
              ("error_rms_model", "model-form error"), ("energy_scale", "PE1 / W"), ("status", "status"))
#: The per-configuration table: the rule's bulk operator, PE1's stiffness, roller-grip ν.
CONFIG_TABLE = (("lattice", "lattice"), ("neighbourhood", "neighbours"), ("rule", "rule"), ("K", "K"),
                ("C11", "C11"), ("C22", "C22"), ("C12", "C12"), ("C66", "C66"), ("C16", "C16"), ("C26", "C26"),
                ("nu_bulk", "ν_bulk"), ("elastic_distance", "elastic distance"), ("bulk_flags", "flags"),
                ("pseudo_energy_C11", "PE1 C11"), ("pseudo_energy_C12", "PE1 C12"), ("pseudo_energy_C66", "PE1 C66"),
                ("nu_roller", "ν_roller 0°"), ("nu_roller_30", "ν_roller 30°"), ("nu_roller_45", "ν_roller 45°"),
                ("nu_roller_90", "ν_roller 90°"), ("nu_roller_half", "ν_roller a/2"),
                ("nu_roller_extrapolated", "ν_roller a→0"), ("nu_roller_30_half", "ν_roller 30° a/2"),
                ("nu_roller_45_half", "ν_roller 45° a/2"), ("nu_roller_90_half", "ν_roller 90° a/2"),
                ("nu_roller_2L", "ν_roller 2L"), ("nu_roller_half_K_a2", "ν_roller a/2, K/4"),
                ("roller_status", "roller status"),
                ("rotation_strain_small", "PBD strain / θ, small rotation"), ("rotation_strain_30", "PBD strain, 30° rotation"),
                ("rotation_strain_small_fem", "FEM strain / θ, small rotation"), ("rotation_strain_30_fem", "FEM strain, 30° rotation"),
                ("nu_fit", "ν_fit tension x"), ("nu_fit_half", "ν_fit a/2"), ("nu_fit_extrapolated", "ν_fit a→0"),
                ("nu_fit_half_status", "fit a/2"))


def config_rows(rows: list[dict]) -> list[dict]:
    """One row per configuration (its first load's row)."""
    seen, out = set(), []
    for r in rows:
        k = row_key(r)
        if k not in seen:
            seen.add(k)
            out.append(r)
    return out


def config_table_markdown(rows: list[dict]) -> str:
    """The per-configuration table as Markdown."""
    head = [h for _, h in CONFIG_TABLE]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in config_rows(rows):
        lines.append("| " + " | ".join(_fmt(r.get(c)) if c != "K" or r["rule"] == "poisson" else ""
                                       for c, _ in CONFIG_TABLE) + " |")
    return "\n".join(lines) + "\n"


def table_markdown(rows: list[dict]) -> str:
    """The per-load calibration table as Markdown."""
    cols = tuple(c for c, _ in LOAD_TABLE)
    head = tuple(h for _, h in LOAD_TABLE)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(c)) if c != "K" or r["rule"] == "poisson" else "" for c in cols) + " |")
    return "\n".join(lines) + "\n"


def calibration_markdown(rows: list[dict], specimen: Specimen, seconds: Optional[float] = None) -> str:
    from .patterns import patterns_markdown

    head = (
        f"# Calibration: lattice x neighbourhood x rule x load\n\n"
        f"Specimen: {specimen.width:g} x {specimen.height:g} lattice units, leader bands {BAND:g} deep, "
        f"strain {STRAIN:g}; gauge section the central half in x and y; FEM linear P{specimen.order}, "
        f"h = {specimen.h:g}, plane stress, clamped on the outermost leader columns. Errors are RMS over "
        f"the followers divided by the imposed displacement; PE1 / W is total PE1 over the FEM strain energy "
        f"at E = 1 and ν_fit (a ratio of quadratic forms, not a modulus). ν_fit and ν_gauge are measured "
        f"under clamped grips, which prescribe u_y = 0; ν_roller under roller grips (the pulled component "
        f"only, one corner row pinned) at 0, 30, 45 and 90 degrees to the lattice (the lattice turned), at a and "
        f"a/2, with roller status naming each empty roller column and why; the rotation strains are the largest "
        f"strain a rigid rotation of four corner leaders leaves (PBD bonds, FEM strain components). C is the stencil's nearest elastic operator (max(C11, C22) = 1), "
        f"PE1 C the pseudo-energy stiffness of affine strains; σ(ν_fit) the least-squares standard error "
        f"from the curvature of the error at ν_fit (a lower bound); fit 'no isotropic continuum fits' "
        f"where the error left exceeds {FIT_FRACTION:g} of the pull.\n\n"
    )
    if seconds is not None:
        head += f"{len(rows)} rows, {seconds:.0f} s.\n\n"
    return (head + "## Patterns\n\n" + patterns_markdown(rows) + "\n## The rule as a material\n\n"
            + config_table_markdown(rows) + "\n## Per load (clamped grips)\n\n" + table_markdown(rows))


# ---------------------------------------------------------------- sweep ---
def _specimen_from(base: Optional[Case], quick: bool) -> Specimen:
    if base is None:
        s = QUICK_SIDE if quick else SPECIMEN_SIDE
        return Specimen(s, s)
    x0, y0, x1, y1 = base.shape.bounds
    if not isinstance(base.shape, Rectangle):
        raise ValueError(
            f"calibration needs a rectangular specimen; case {base.name!r} has a {type(base.shape).__name__}; "
            "accepted: a case whose shape is a rectangle"
        )
    return Specimen(float(x1 - x0), float(y1 - y0), nu=base.fem.nu, order=base.fem.order, h=base.fem.h)


def _worker_init():
    """Workers leave Ctrl-C to the parent, which stops them (no traceback
    from each worker, no orphan left computing)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _executor_results(tasks, jobs, scheduler):
    """Yield (config, rows) as tasks finish, on processes or a Dask cluster."""
    if scheduler:
        try:
            from distributed import Client, as_completed
        except ImportError:  # pragma: no cover
            raise ValueError("--scheduler needs dask.distributed; accepted: pip install 'pbd-vs-fem[dask]'") from None
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as e:
            raise ValueError(f"cannot reach the Dask scheduler at {scheduler!r} ({e}); accepted: a running scheduler's address") from None
        try:
            futs = {client.submit(run_config, c, s, pure=False): c for c, s in tasks}
            for f in as_completed(futs):
                yield futs[f], f.result()
        finally:
            client.close()
        return
    if jobs == 1:
        for c, s in tasks:
            yield c, run_config(c, s)
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed as cf_completed
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    ex = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init)
    try:
        futs = {ex.submit(run_config, c, s): c for c, s in tasks}
        for f in cf_completed(futs):
            yield futs[f], f.result()
    except BaseException:
        # interrupted (Ctrl-C, SIGTERM) or failed: stop the workers now
        # rather than let them finish their configurations unseen
        procs = list((getattr(ex, "_processes", None) or {}).values())
        ex.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5)
            if p.is_alive():  # pragma: no cover
                p.kill()
                p.join()
        raise
    else:
        ex.shutdown(wait=True)


@dataclass(frozen=True)
class CalibrationResult:
    rows: tuple
    csv_path: Path
    md_path: Path
    computed: int
    skipped: int
    seconds: float


def calibrate(out, *, quick: bool = False, base_case: Optional[Case] = None, jobs: Optional[int] = None,
              scheduler: Optional[str] = None, configs=None, progress: bool = True) -> CalibrationResult:
    """Run (or resume) the sweep into `out`/calibration.csv and calibration.md.

    Parameters
    ----------
    quick : a tiny sweep on a 12 x 12 specimen
    base_case : take the specimen (a rectangle) and FEM settings from this case
    jobs : worker processes (default: all cores); 1 runs in this process
    scheduler : address of a Dask distributed scheduler to run the tasks on
    configs : the configurations (default `sweep(quick)`)
    """
    from ..io import lock_directory

    out = Path(out)
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    specimen = _specimen_from(base_case, quick)
    with lock_directory(out):  # two sweeps into one table would overwrite each other's rows
        return _calibrate(out, specimen, quick, jobs, scheduler, configs, progress)


def _calibrate(out, specimen, quick, jobs, scheduler, configs, progress) -> CalibrationResult:
    configs = tuple(sweep(quick) if configs is None else configs)
    csv_path, md_path = out / "calibration.csv", out / "calibration.md"
    rows = [r for r in read_rows(csv_path)]
    other = sorted({r["specimen"] for r in rows} - {specimen.label})
    if other:
        raise ValueError(f"{csv_path} holds rows of another specimen ({', '.join(other)}); accepted: an empty "
                         f"directory or one calibrated on {specimen.label}")
    done = {}
    for r in rows:
        done.setdefault(row_key(r), set()).add(r["load"])
    complete = {k for k, v in done.items() if set(LOADS) <= v}
    rows = [r for r in rows if row_key(r) in complete]  # drop partial configurations
    todo = [c for c in configs if c.key(specimen) not in complete]
    jobs = jobs or os.cpu_count() or 1
    t0 = time.perf_counter()
    bar = None
    if progress and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(configs), initial=len(configs) - len(todo), desc="calibration", unit="config")
    try:
        for _, new in _executor_results([(c, specimen) for c in todo], jobs, scheduler):
            rows += new
            rows = _order(rows, configs, specimen)
            write_text(csv_path, rows_to_csv(rows))
            if bar is not None:
                bar.update(1)
    except KeyboardInterrupt as err:
        # the finished rows are in the CSV already; the summary says what is there
        if rows:
            write_text(md_path, calibration_markdown(_order(rows, configs, specimen), specimen))
        n_done = len({row_key(r) for r in rows})
        raise type(err)(
            f"calibration interrupted: {n_done} of {len(configs)} configurations kept in {csv_path}"
            + (f" and {md_path}" if rows else "") + "; run the same command again to resume"
        ) from None
    finally:
        if bar is not None:
            bar.close()
    rows = _order(rows, configs, specimen)
    write_text(csv_path, rows_to_csv(rows))
    seconds = time.perf_counter() - t0
    write_text(md_path, calibration_markdown(rows, specimen))
    return CalibrationResult(tuple(rows), csv_path, md_path, len(todo), len(configs) - len(todo), seconds)


def calibrate_cli(out, *, quick=False, base_case=None, jobs=None, scheduler=None) -> str:
    """`pbd-vs-fem calibrate`: run the sweep, return a short summary."""
    res = calibrate(out, quick=quick, base_case=base_case, jobs=jobs, scheduler=scheduler)
    from .patterns import patterns_text

    return (
        f"calibration: {len(res.rows)} rows ({res.computed} configurations computed, {res.skipped} already written) "
        f"in {res.seconds:.1f} s\n" + patterns_text(res.rows) + f"\nwrote {res.csv_path} and {res.md_path}"
    )
