"""The README's and the docs' numbers, computed, and the file they are
published from.

Every published number in README.md and docs/*.md is written between two
markers::

    by <!--#astm.error_rms_pct-->1.1<!--/--> % of the pull

The key names an entry of ``docs/numbers.json``; the text between the
markers must be that entry's ``text`` (a test checks it), so a sentence can
be rewritten freely as long as its numbers keep their markers. Each entry
holds the ``value`` (unrounded), the ``text`` (the value formatted by its
``format``) and the ``condition`` it holds under. Regenerate with::

    python -m pbd_vs_fem.comparisons.outputs.numbers --write [--calibration DIR] [--only GROUP ...]

(``DIR/calibration.csv`` from ``pbd-vs-fem calibrate --out DIR``; without
it the full sweep runs, minutes on two cores), then copy the new texts into
the documents: ``--sync`` rewrites the marked texts of README.md and
docs/*.md from the file.
Without ``--write`` the command prints the entries whose text would change.

Sources, all as `pbd-vs-fem report` computes them: `compare_case` on
astm_square (lag curve on); the calibration sweep's rows; the report's
relaxation of astm_square (100 000 Jacobi steps saved every 500, plus steps
2650 and 10 000) and its cost study (cold FEM runs against P2 on h = 0.5);
the relaxation step counts, Jacobi against Chebyshev, on astm_square and
astm_square_elastic (`cost.relaxation_step_table`); the neo-Hookean elastic
rule on astm_square_neo_hookean against neo-Hookean FEM; the held square's
refinement (`refinement.held_refinement`, both elastic rules).
Times are wall times of the machine that wrote the file.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ...case import Rule
from ...catalogue import get_case
from ...io import write_text
from ...pbd import inversion
from ...pbd.rules import ELASTIC_NU
from ..measures.engines import pbd
from ..measures.continuum import CLAMP
from ..measures.fields import follower_field, mirror_map
from ..measures.lateral import lateral_metrics
from ..studies import calibration as cal, sweep
from ..studies.calibration_table import config_rows, finite_strain_row
from ..studies.compare import compare_case, loading_axis
from ..studies.cost import STEP_CASES, RelaxationCost, fem_cost, relaxation_step_table
from ..studies.refinement import HELD_H, HELD_SPACINGS, bent_and_sheared, held_refinement, local_orders
from ..studies.solve import solve_both
from .marked_numbers import DOCUMENTS, PATH, entry, mismatches, sync
from .reproduction_command import readme_number_specs
from ..studies.relaxation import (
    PAPER_STEPS,
    RELAX_STEPS,
    distance_to_fixed_point,
    mirror_offset,
    relaxation_run,
    symmetry_table,
)

#: The cases and runs the numbers come from.
ASTM_CASE = "astm_square"
RELAX_EVERY = 500
COST_RUNS = ((1, 4.0), (1, 2.0), (1, 1.0), (2, 8.0), (2, 4.0), (2, 2.0), (2, 1.0))
COST_REFERENCE_H = 0.5
#: The PBD relaxation tolerance the cost sentence quotes (/ d).
COST_TOL = 1e-3

# ------------------------------------------------------------ sources ---
def astm_numbers(comp, wall_seconds=None) -> dict:
    """The main job's numbers from its `Comparison` (lag curve on)."""
    m = comp.metrics
    c = f"{ASTM_CASE}, exact PBD equilibrium against linear FEM P{m['fem_order']} h = {m['fem_h']:g}, plane {m['fem_plane']}"
    out = {
        "astm.nu": entry(m["nu"], "sig:3", c + ": the case's ν"),
        "astm.error_rms_pct": entry(m["error_rms"], "pct:2", c + ": RMS error over the followers / pull, at the case's ν"),
        "astm.nu_fit": entry(m["nu_fit"], "fixed:3", c + ": ν minimising the RMS error"),
        "astm.error_rms_at_fit_pct": entry(m["error_rms_at_fit"], "pct:2", c + ": RMS error at ν_fit / pull"),
        "astm.energy_ratio_mean": entry(m["energy_ratio_mean"], "sig:3",
                                         c + ": total PE1 / FEM strain energy (E = 1, ν_fit), mean over the load levels"),
        "astm.energy_ratio_spread": entry(m["energy_ratio_spread"], "sci:1",
                                           c + ": (max − min) / mean of that ratio over the load levels"),
        "astm.error_rms_lattice_pct": entry(m["error_rms_lattice"], "pct:2",
                                             c + ": RMS of PBD equilibrium − the rule's continuum limit (on the "
                                             "specimen's shape) / pull"),
        "astm.error_rms_model_pct": entry(m["error_rms_model"], "pct:2",
                                           c + ": RMS of the continuum limit (on the specimen's shape) − FEM at "
                                           "ν_fit / pull"),
        **_lateral_entries(m, c),
    }
    if wall_seconds is not None:
        out["astm.wall_seconds"] = entry(wall_seconds, "sig:2",
                                          "wall time of the whole command `pbd-vs-fem compare astm_square` in a fresh "
                                          "process (imports and the 11 files included; mesh cached; the least of "
                                          f"{WALL_ROUNDS} runs), 2-core machine shared with other work")
    return out


def _lateral_entries(m: dict, c: str, prefix: str = "astm.") -> dict:
    """The lateral measures of a comparison's metrics (`lateral`), as entries."""
    return {
        prefix + "error_rms_axial_pct": entry(m["error_rms_axial"], "pct:2",
                                              c + ": RMS of u_x,PBD − u_x,FEM over the followers / RMS of the FEM's u_x"),
        prefix + "error_rms_lateral_pct": entry(m["error_rms_lateral"], "pct:3",
                                                c + ": RMS of u_y,PBD − u_y,FEM over the followers / RMS of the FEM's u_y"),
        prefix + "neck_ratio_pbd": entry(m["neck_ratio_pbd"], "fixed:2",
                                         c + ": PBD gauge width at mid-span (column nearest the gauge centre), deformed / reference"),
        prefix + "neck_ratio_fem": entry(m["neck_ratio_fem"], "fixed:2",
                                         c + ": FEM gauge width at mid-span (the outline's points there), deformed / reference"),
        prefix + "nominal_strain": entry(m["nominal_strain"], "fixed:2",
                                         c + ": pull / reference gap between the grips' leader sites"),
    }


def astm_finite_strain_numbers(case) -> dict:
    """The lateral measures of astm_square's PBD equilibrium against
    neo-Hookean FEM at the case's ν (one Newton solve; `compare --model
    neo-hookean` gives the same entries, beside its ν fit)."""
    nh = case.with_fem(model="neo-hookean")
    s = solve_both(nh, clamp=CLAMP)
    d = nh.leader_displacements(nh.steps)
    m = lateral_metrics(nh, s.reference, s.positions, s.kind, s.pbd_model.leader_region, s.sites.u, s.field.at(d),
                        s.field.solution(d).displacement_at, d, loading_axis(nh))
    f = nh.fem
    c = f"{ASTM_CASE}, exact PBD equilibrium against neo-Hookean FEM P{f.order} h = {f.h:g}, plane {f.plane}, ν = {f.nu:g}"
    return {k: v for k, v in _lateral_entries(m, c, "astm_neo_hookean.").items() if "nominal_strain" not in k}


#: The neo-Hookean elastic rule's case (its FEM the case's own: neo-Hookean).
NEO_RULE_CASE = "astm_square_neo_hookean"


def neo_rule_numbers(case) -> dict:
    """The lateral measures of the neo-Hookean elastic rule's equilibrium
    (`case`: astm_square_neo_hookean, Newton on the whole lattice) against
    the case's neo-Hookean FEM at the case's ν."""
    s = solve_both(case, clamp=CLAMP)
    d = case.leader_displacements(case.steps)
    m = lateral_metrics(case, s.reference, s.positions, s.kind, s.pbd_model.leader_region, s.sites.u, s.field.at(d),
                        s.field.solution(d).displacement_at, d, loading_axis(case))
    f = case.fem
    c = (f"{case.name}, exact equilibrium of the elastic rule on the neo-Hookean energy (ν = {case.rule.nu:g}, plane "
         f"{case.rule.plane}) against {f.model} FEM P{f.order} h = {f.h:g}, plane {f.plane}, ν = {f.nu:g}")
    return {k: v for k, v in _lateral_entries(m, c, "neo_rule.").items() if "nominal_strain" not in k}


def calibration_numbers(rows, side: float) -> dict:
    """The calibration sentences' numbers from the sweep's rows."""
    ok = [r for r in rows if r.get("status") == "ok" and math.isfinite(r.get("nu_fit", math.nan))]
    tension = [r for r in ok if r["load"] in ("tension_x", "tension_y")]
    cut = [r["error_rms_at_fit"] for r in tension if r["neighbourhood"] == "cn-1" and r["rule"] == "barycentre"]
    pois = [r for r in tension if r["rule"] == "poisson" and r["load"] == "tension_x" and r["neighbourhood"] == "cn"
            and math.isfinite(r["nu_gauge_pbd"])]
    ks = sorted({r["K"] for r in pois})
    per_k = [np.median([r["nu_gauge_pbd"] for r in pois if r["K"] == k]) / k for k in ks]
    c = f"calibration sweep on the {side:g}-unit square"
    return {
        "cal.side": entry(side, "sig:3", "side of the calibration specimen (lattice units)"),
        "cal.poisson_gauge_per_K": entry(float(np.mean(per_k)) if per_k else math.nan, "sig:3",
                                          c + ": poisson rule, k = CN, tension x: median ν_gauge over the lattices / K, "
                                          f"mean over K = {', '.join(f'{k:g}' for k in ks)}"),
        "cal.cut_error_max_pct": entry(max(cut) if cut else math.nan, "pct:2",
                                        c + ": largest RMS error at ν_fit / pull over the barycentre rule's k = CN − 1 tension rows"),
        **_material_numbers(rows, c),
        **_elastic_numbers(rows, c),
        **neo_calibration_numbers(rows, c),
        **_shear_numbers(rows, c),
    }


def _elastic_numbers(rows, c: str) -> dict:
    """The elastic rule (a material) under roller grips: the largest
    distance of its roller ν on single-column ends from its own ν over the
    lattices, and its roller ν on the square lattice under the sweep's
    BAND-deep bands."""
    keyed = [r for r in rows if all(k in r for k in ("a", "specimen", "nu_roller", "nu_roller_column"))]
    cfg = [r for r in config_rows(keyed) if r["rule"] == "elastic" and not finite_strain_row(r)]
    dev = [abs(r["nu_roller_column"] - ELASTIC_NU) for r in cfg if math.isfinite(r["nu_roller_column"])]
    band = [r["nu_roller"] for r in cfg if r["lattice"] == "square" and math.isfinite(r["nu_roller"])]
    return {
        "cal.elastic_roller_column_dev": entry(max(dev) if dev else math.nan, "fixed:3",
                                                c + f": elastic rule (ν = {ELASTIC_NU:g}), k = CN, roller grips on single-"
                                                "column ends at a: largest |ν_roller − ν| over the lattices"),
        "cal.elastic_roller_band": entry(band[0] if band else math.nan, "fixed:3",
                                          c + f": elastic rule (ν = {ELASTIC_NU:g}), square lattice, roller grips on the "
                                          "sweep's leader bands: ν_roller"),
    }


#: The roller readings the neo-Hookean rule's shift from the linear rule is taken over.
NEO_SHIFT_READINGS = ("nu_roller", "nu_roller_column")


def neo_calibration_numbers(rows, c: str) -> dict:
    """The neo-Hookean elastic rule's rows against the linear rule's, lattice
    by lattice: the least and largest |ν_roller(neo) − ν_roller(linear)| /
    STRAIN over `NEO_SHIFT_READINGS` (first order in the strain: the
    small-strain limit of the one is the other), its largest distance from
    ν on single-column ends, and the largest bond stretch a 30° rigid
    rotation of its corner leaders leaves, beside the linear rule's least."""
    keyed = [r for r in rows if all(k in r for k in ("a", "specimen", "rotation_strain_30", *NEO_SHIFT_READINGS))]
    cfg = [r for r in config_rows(keyed) if r["rule"] == "elastic"]
    neo = {r["lattice"]: r for r in cfg if finite_strain_row(r)}
    lin = {r["lattice"]: r for r in cfg if not finite_strain_row(r)}
    shifts = [abs(neo[lat][k] - lin[lat][k]) / sweep.STRAIN for lat in neo if lat in lin for k in NEO_SHIFT_READINGS
              if math.isfinite(neo[lat][k]) and math.isfinite(lin[lat][k])]
    dev = [abs(r["nu_roller_column"] - ELASTIC_NU) for r in neo.values() if math.isfinite(r["nu_roller_column"])]
    rot = [r["rotation_strain_30"] for r in neo.values() if math.isfinite(r["rotation_strain_30"])]
    rot_lin = [r["rotation_strain_30"] for r in lin.values() if math.isfinite(r["rotation_strain_30"])]
    e = f"{c}: elastic rule (ν = {ELASTIC_NU:g}), k = CN, neo-Hookean energy against the linear one, at strain {sweep.STRAIN:g}"
    return {
        "cal.neo_roller_shift_min": entry(min(shifts) if shifts else math.nan, "fixed:2",
                                           e + ": least |ν_roller(neo-Hookean) − ν_roller(linear)| / strain over the "
                                           "lattices, band and single-column roller ends"),
        "cal.neo_roller_shift_max": entry(max(shifts) if shifts else math.nan, "fixed:2",
                                           e + ": the same, largest"),
        "cal.neo_roller_column_dev": entry(max(dev) if dev else math.nan, "fixed:3",
                                            e + ": largest |ν_roller − ν| on single-column ends over the lattices "
                                            "(neo-Hookean)"),
        "cal.neo_rotation_strain_30": entry(max(rot) if rot else math.nan, "sci:1",
                                             e + ": largest bond stretch a 30° rigid rotation of four corner leaders "
                                             "leaves (neo-Hookean), over the lattices"),
        "cal.linear_rotation_strain_30": entry(min(rot_lin) if rot_lin else math.nan, "fixed:2",
                                                e + ": least bond stretch the same rotation leaves under the linear "
                                                "energy, over the lattices"),
    }


def _shear_numbers(rows, c: str) -> dict:
    """How the shear rows' ν fits end: how many of them at the search bound
    and how many with no isotropic continuum fitting (`fit_status`)."""
    shear = [r for r in rows if r.get("load") == "shear" and r.get("status") == "ok"]
    at_bound = sum(r.get("fit_status") == "at bound" for r in shear)
    no_fit = sum(r.get("fit_status") == "no isotropic continuum fits" for r in shear)
    return {
        "cal.shear_rows": entry(len(shear), "int", c + ": shear rows computed"),
        "cal.shear_at_bound": entry(at_bound, "int", c + ": shear rows whose ν_fit ends at the search bound"),
        "cal.shear_no_fit": entry(no_fit, "int",
                                   c + ": shear rows flagged 'no isotropic continuum fits' (residual at the fit "
                                   "beyond the stated fraction of the pull)"),
    }


def _material_numbers(rows, c: str) -> dict:
    """The rebuilt columns' numbers: the bulk operator's distance from an
    elastic one per lattice (barycentre, k = CN), and the Poisson rule's
    roller-grip ν at a/2 and on twice the side against the value at a."""
    keyed = [r for r in rows if all(k in r for k in ("a", "specimen", "nu_roller", "elastic_distance"))]
    cfg = config_rows(keyed)
    out = {}
    for lat in ("rectangular", "centred_rectangular", "oblique"):
        d = [r["elastic_distance"] for r in cfg if r["lattice"] == lat and r["neighbourhood"] == "cn"
             and r["rule"] == "barycentre" and math.isfinite(r["elastic_distance"])]
        out[f"cal.elastic_distance_{lat}"] = entry(d[0] if d else math.nan, "fixed:3",
                                                    f"stencil of the barycentre rule, k = CN, {lat} lattice of the "
                                                    "sweep: relative distance of D from the nearest Navier operator")
    pois = [r for r in cfg if r["rule"] == "poisson" and isinstance(r["nu_roller"], float)
            and math.isfinite(r["nu_roller"]) and abs(r["nu_roller"]) > 1e-9]

    def med(key):
        v = [r[key] / r["nu_roller"] for r in pois if math.isfinite(r.get(key, math.nan))]
        return float(np.median(v)) if v else math.nan

    out["cal.poisson_roller_half"] = entry(med("nu_roller_half"), "sig:2",
                                            c + ": poisson rule, roller-grip ν_gauge at a/2 over that at a, same K, median")
    out["cal.poisson_roller_size"] = entry(med("nu_roller_2L"), "sig:2",
                                            c + ": poisson rule, roller-grip ν_gauge on twice the side over that on the side, median")
    out["cal.poisson_roller_K_a2"] = entry(med("nu_roller_half_K_a2"), "sig:2",
                                            c + ": poisson rule, roller-grip ν_gauge at a/2 with K/4 over that at a, median")
    return out


def relaxation_numbers(case, model, tr, x_eq, u_fem) -> dict:
    """The dog-bone sentence's numbers: distance of steps 2650 and 10 000
    from the fixed point, and the fixed point's left-right asymmetry."""
    rows = {r.label: r for r in symmetry_table(case, model, tr, x_eq, u_fem, PAPER_STEPS)}
    eq = follower_field(np.asarray(model.reference), x_eq, np.asarray(model.kind))
    x0, _, x1, _ = case.shape.bounds
    lr = mirror_map(eq.points, axis=0, centre=0.5 * (x0 + x1)).defect(eq.u, mirror_offset(case))
    c = f"{case.name}, Jacobi relaxation from the reference state (150 loading steps, then rest)"
    d = case.max_leader_displacement()
    r2650, r10000 = rows["step 2650"], rows["step 10000"]
    return {
        "dogbone.pull": entry(d, "sig:3", f"{case.name}: the largest leader displacement (lattice units)"),
        "dogbone.distance_max_2650": entry(r2650.distance_max, "sig:2",
                                            c + ": largest distance of a follower at step 2650 from the fixed point / pull"),
        "dogbone.distance_max_2650_units": entry(r2650.distance_max * d, "sig:3", c + ": the same in lattice units"),
        "dogbone.distance_max_10000": entry(r10000.distance_max, "sig:2", c + ": the same at step 10 000 / pull"),
        "dogbone.distance_max_10000_units": entry(r10000.distance_max * d, "sig:3",
                                                   c + ": the same at step 10 000 in lattice units"),
        "dogbone.asymmetry_lr_max_pct": entry(float(np.nanmax(np.hypot(lr[:, 0], lr[:, 1]))) / d, "pct:1",
                                               f"{case.name}, exact fixed point: largest left-right mirror defect / pull"),
        "dogbone.distance_2650": entry(rows["step 2650"].distance_rms, "sig:2",
                                        c + ": RMS distance of the followers at step 2650 from the exact fixed point / pull"),
        "dogbone.distance_10000": entry(rows["step 10000"].distance_rms, "sig:2",
                                         c + ": the same at step 10 000"),
        "dogbone.asymmetry_lr_pct": entry(rows["exact equilibrium"].asymmetry_lr, "pct:2",
                                           f"{case.name}, exact fixed point: RMS left-right mirror defect / pull"),
        "dogbone.asymmetry_lr_max": entry(float(np.nanmax(np.hypot(lr[:, 0], lr[:, 1]))), "sig:2",
                                           f"{case.name}, exact fixed point: largest left-right mirror defect (lattice units)"),
    }


def cost_numbers(relax, fem) -> dict:
    """The cost sentence's numbers: PBD relaxation to `COST_TOL`, and the
    cheapest FEM run that gets there, its error and time."""
    ok = np.flatnonzero(fem.error_rms <= COST_TOL)
    i = ok[np.argmin(fem.seconds[ok])] if len(ok) else None
    c = f"{ASTM_CASE}, each method against its own converged answer (RMS / pull at the followers)"
    run = f"P{int(fem.order[i])} h = {fem.h[i]:g}" if i is not None else "none"
    return {
        "cost.tol": entry(COST_TOL, "sci:1", c + ": the tolerance"),
        "cost.pbd_steps": entry(relax.steps_to(COST_TOL), "thousands",
                                 c + f": Jacobi steps to get within the tolerance (saved every {RELAX_EVERY})"),
        "cost.pbd_seconds": entry(relax.seconds_to(COST_TOL), "sig:2", c + ": their wall time"),
        "cost.fem_error": entry(fem.error_rms[i] if i is not None else math.nan, "sci:1",
                                 c + f": error of the cheapest FEM run within the tolerance ({run}) against P2 on "
                                 f"h = {fem.reference_h:g}"),
        "cost.fem_seconds": entry(fem.seconds[i] if i is not None else math.nan, "sig:1",
                                   c + f": wall time of that cold FEM run ({run}: mesh, assembly, solve, evaluation)"),
        "cost.pbd_equilibrium_seconds": entry(relax.equilibrium_seconds, "sig:1",
                                               c + ": wall time of the exact PBD fixed point (model build and direct solve)"),
    }


def relaxation_steps_numbers(results) -> dict:
    """The step counts of `cost.relaxation_steps` results (one per case and
    method): measured counts as integers, extrapolated ones to two figures."""
    out = {}
    for r in results:
        if r.measured:
            how = "measured: the first step within it"
        else:
            how = (f"extrapolated on the slowest mode (rho = 1 − {1.0 - r.rho:.3g}) from the distance "
                   f"{r.distance:.3g} left after {r.run_steps} steps: an upper estimate")
        out[f"relax.{r.method}.{r.case}"] = entry(
            r.steps, "int" if r.measured else "sci:2",
            f"{r.case}, {r.method} relaxation: steps from the reference state (loading included) to an RMS distance "
            f"over the followers of {r.tol:g} of the pull from the exact fixed point ({how})")
    if results:
        out["relax.tol"] = entry(results[0].tol, "sci:1", "the tolerance of the relaxation step counts: RMS distance "
                                  "over the followers to the exact fixed point / pull")
    return out


#: The held square's refinements: name -> (the rule's energy, the FEM's energy).
HELD_RUNS = {
    "linear": ("linear", "linear"),
    "neo_hookean": ("neo-hookean", "neo-hookean"),
    "linear_vs_neo_hookean": ("linear", "neo-hookean"),
}
#: The grid (points a side) the map's strain is read on.
HELD_MAP_GRID = 401


def held_runs(spacings=HELD_SPACINGS, h: float = HELD_H) -> dict:
    """The `Level`s of each of `HELD_RUNS` on the held square at `spacings`
    (FEM P2 at mesh size h)."""
    return {name: held_refinement(Rule("elastic", model=rule), spacings, h=h, reference_model=fem)
            for name, (rule, fem) in HELD_RUNS.items()}


def map_strain(displacement=bent_and_sheared, n: int = HELD_MAP_GRID, step: float = 1e-6):
    """The largest displacement-gradient component and the largest principal
    Green strain of `displacement` over an n x n grid of the unit square
    (central differences)."""
    g = np.linspace(0.0, 1.0, n)
    p = np.column_stack([c.ravel() for c in np.meshgrid(g, g)])
    e = np.eye(2) * step
    grad = np.stack([(displacement(p + e[j]) - displacement(p - e[j])) / (2 * step) for j in range(2)], axis=2)
    F = grad + np.eye(2)
    green = 0.5 * (np.einsum("mki,mkj->mij", F, F) - np.eye(2))
    return float(np.abs(grad).max()), float(np.linalg.eigvalsh(green).max())


def held_numbers(runs: dict, h: float = HELD_H) -> dict:
    """The held square's table from `held_runs`: per spacing the body
    sites, each run's error and (from the coarser spacing) the order of
    each rule against FEM of its own energy; and the map's strain."""
    c = ("held square (the unit square on the square lattice, every boundary site a leader moved to "
         "`bent_and_sheared` of its reference position), exact equilibrium of the elastic rule on the {rule} energy "
         f"(ν = {ELASTIC_NU:g}, plane stress) against {{fem}} FEM P2 h = 1/{1 / h:g} with the same map on every "
         "boundary DOF")
    err = ": RMS of u_PBD − u_FEM over the followers / largest boundary displacement, a = 1/{n}"
    order = ": order log(e(a_coarse) / e(a)) / log(a_coarse / a) from a = 1/{m} to a = 1/{n}"
    out = {}
    for name, levels in runs.items():
        rule, fem = HELD_RUNS[name]
        cn = c.format(rule=rule.replace("hookean", "Hookean"), fem=fem.replace("hookean", "Hookean"))
        n = [round(1 / lv.a) for lv in levels]
        for k, lv in zip(n, levels):
            out[f"held.{name}.error_{k}"] = entry(lv.error_rms, "sci:3", cn + err.format(n=k))
        if rule == fem:
            for m, k, o in zip(n, n[1:], local_orders(levels)):
                out[f"held.{name}.order_{k}"] = entry(o, "fixed:2", cn + order.format(m=m, n=k))
    for lv in runs["linear"]:
        k = round(1 / lv.a)
        out[f"held.sites_{k}"] = entry(lv.n_sites, "int", f"held square at a = 1/{k}: body sites, boundary included")
    gradient, green = map_strain()
    m = f"`bent_and_sheared` on the unit square (central differences on a {HELD_MAP_GRID}² grid)"
    out["held.map.gradient_max"] = entry(gradient, "fixed:2", m + ": largest displacement-gradient component")
    out["held.map.green_strain_max"] = entry(green, "fixed:2", m + ": largest principal Green strain")
    return out


#: Runs of the whole command timed for ``astm.wall_seconds`` (the least is published).
WALL_ROUNDS = 3


def command_wall(case_name: str, rounds: int = WALL_ROUNDS) -> float:
    """The least wall time of `rounds` runs of ``pbd-vs-fem compare
    case_name`` in fresh processes, after one that fills the mesh cache."""
    root = str(Path(__file__).resolve().parents[3])
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "pbd_vs_fem.cli", "compare", case_name, "--out", os.path.join(tmp, "o")]
        for _ in range(rounds + 1):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, env=env)
            times.append(time.perf_counter() - t0)
    return min(times[1:])


#: The groups of entries `compute` can recompute alone (`--only`): each
#: is a source above; "astm" the main comparison (and its wall time),
#: "relaxation" the 100 000-step relaxation and the cost study.
GROUPS = ("astm", "cal", "relaxation", "steps", "neo_rule", "reproduction", "poisson", "held")


def compute(calibration_dir=None, progress: bool = True, only=None) -> dict:
    """Every entry, computed as the report computes it (the entries of the
    `GROUPS` named in `only`, where given)."""
    only = GROUPS if only is None else tuple(only)
    unknown = [g for g in only if g not in GROUPS]
    if unknown:
        raise ValueError(f"unknown number group {unknown[0]!r}; accepted: {', '.join(GROUPS)}")
    case = get_case(ASTM_CASE)
    out = {}
    comp = compare_case(case) if {"astm", "relaxation"} & set(only) else None
    if "astm" in only:
        out.update(astm_numbers(comp, command_wall(ASTM_CASE)))
        out.update(astm_finite_strain_numbers(case))
    if "cal" in only:
        if calibration_dir is None:
            with tempfile.TemporaryDirectory() as tmp:
                rows = list(cal.calibrate(tmp, progress=progress).rows)
        else:
            rows = cal.read_rows(Path(calibration_dir) / "calibration.csv")
            if not rows:
                raise ValueError(f"no calibration rows in {calibration_dir}; accepted: a directory written by `pbd-vs-fem calibrate`")
        out.update(calibration_numbers(rows, cal.SPECIMEN_SIDE))
    if "relaxation" in only:
        model, x_eq, eq_seconds, tr = relaxation_run(case, steps=RELAX_STEPS, every=RELAX_EVERY, extra=PAPER_STEPS)
        out.update(relaxation_numbers(case, model, tr, x_eq, comp.u_fem))
        steps = np.asarray(tr.steps)
        relax = RelaxationCost(steps, distance_to_fixed_point(case, model, tr, x_eq), float(tr.seconds) / max(int(steps[-1]), 1), eq_seconds)
        fem = fem_cost(case, comp.sites.points, nu=comp.case.fem.nu, runs=COST_RUNS, reference_h=COST_REFERENCE_H)
        out.update(cost_numbers(relax, fem))
    if "steps" in only:
        out.update(relaxation_steps_numbers(relaxation_step_table([get_case(n) for n in STEP_CASES])))
    if "neo_rule" in only:
        out.update(neo_rule_numbers(get_case(NEO_RULE_CASE)))
    if "reproduction" in only:
        out.update({k: entry(*v) for k, v in readme_number_specs(progress=progress).items()})
    if "poisson" in only:
        out.update(poisson_bound_numbers())
    if "held" in only:
        out.update(held_numbers(held_runs()))
    return dict(sorted(out.items()))


#: The catalogue's Poisson cases whose inversion bound the docs quote.
POISSON_BOUND_CASES = ("shear_square_poisson", "shear_square_poisson_2g", "astm_square_poisson",
                       "astm_square_poisson_2g", "astm_rect_centred_cn5_poisson")


def poisson_bound_numbers() -> dict:
    """`pbd.inversion.poisson_k_bound` of the catalogue's Poisson cases, and
    the share of lattice triangles their own K flips at the relaxed state."""
    P = pbd()
    out = {}
    for name in POISSON_BOUND_CASES:
        case = get_case(name)
        model = P.build_model(case)
        b = inversion.poisson_k_bound(model)
        c = f"{name}: smallest Poisson K whose exact relaxed state flips a lattice triangle (any load level)"
        out[f"poisson.bound.{name}"] = entry(b.K, "sig:3", c)
        flipped = float(np.mean(inversion.area_ratios(model, P.equilibrium(model)) <= 0))
        out[f"poisson.flipped.{name}"] = entry(flipped, "pct:2", f"{name}: share of lattice triangles flipped "
                                                f"at the exact relaxed state under the case's K = {case.rule.K:g}")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m pbd_vs_fem.comparisons.outputs.numbers", description=__doc__.splitlines()[0])
    p.add_argument("--write", action="store_true", help="compute and write the numbers file")
    p.add_argument("--sync", action="store_true", help="rewrite the documents' marked numbers from the numbers file")
    p.add_argument("--calibration", type=Path, default=None, help="reuse DIR/calibration.csv instead of running the sweep")
    p.add_argument("--path", type=Path, default=PATH, help=f"the numbers file (default: {PATH})")
    p.add_argument("--keep", nargs="*", default=(), metavar="KEY",
                   help="with --write, keep these entries as the file has them (e.g. the wall times "
                        "astm.wall_seconds cost.pbd_seconds cost.fem_seconds cost.pbd_equilibrium_seconds, "
                        "measured once on a quieter machine)")
    p.add_argument("--only", nargs="+", default=None, choices=GROUPS, metavar="GROUP",
                   help=f"with --write, recompute only these groups of entries ({', '.join(GROUPS)}) and keep the "
                        "others as the file has them")
    p.add_argument("--documents", type=Path, nargs="*", default=list(DOCUMENTS),
                   help="the documents with marked numbers (default: README.md and docs/*.md)")
    args = p.parse_args(argv)
    if args.write:
        got = compute(args.calibration, only=args.only)
        if args.only:  # the other entries stay as the file has them
            got = dict(sorted({**json.loads(args.path.read_text(encoding="utf-8")), **got}.items()))
        if args.keep:
            old = json.loads(args.path.read_text(encoding="utf-8"))
            got.update({k: old[k] for k in args.keep if k in old})
        write_text(args.path, json.dumps(got, indent=2, ensure_ascii=False) + "\n")
        print(f"wrote {args.path}")
    numbers = json.loads(args.path.read_text(encoding="utf-8"))
    docs = {str(p): p.read_text(encoding="utf-8") for p in args.documents}
    if args.sync:
        for p in args.documents:
            write_text(p, sync(docs[str(p)], numbers))
            print(f"wrote {p}")
        return 0
    diff = mismatches(docs, numbers)
    print("\n".join(diff) if diff else "the documents match the numbers file")
    return 1 if diff else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
