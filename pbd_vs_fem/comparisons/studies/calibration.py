"""Calibration: what each lattice and rule choice is as a material.

The sweep runs lattice (all six) x neighbourhood (k = CN, k = CN - 1, the
second shell) x rule (barycentre, distance-weighted, poisson over a range of
K; and the elastic rule, a material, at k = CN, on its linear and its
neo-Hookean energy: the `model` column) x load (tension along x, tension
along y, shear) on one standard specimen, and writes per row how its PBD
state was reached (`stopping`: the exact fixed point, or the relaxation and
its stopping measure), ν_gauge, ν_fit (measured under clamped grips,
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
a/2 with K/4; ν under roller grips on single-column ends at a and a/2 (the
grips under which a material, the elastic rule, reads its own ν), with
`roller_status` naming every empty roller column and why; the strain a rigid rotation of four corner leaders leaves (PBD and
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

The configurations and their cases are in `sweep`, the roller grips and
rigid rotations in `roller`, the table's columns, files and Markdown in
`calibration_table`; this module measures a configuration and runs the
sweep.
"""


from __future__ import annotations

import math
import multiprocessing
import os
import signal
import time
from concurrent.futures import ProcessPoolExecutor, as_completed as cf_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from tqdm.auto import tqdm

from ...case import COORDINATION, Case
from ...cluster import on_cluster
from ...geometry import Rectangle
from ...io import lock_directory, write_text
from ...pbd import chebyshev, rules
from ..measures import engines, stencil as st
from ..measures.continuum import CLAMP, error_split
from ..measures.energy import total_pe1
from ..measures.fit import NU_BOUNDS, fit_nu
from ..measures.metrics import displacement_error, nu_gauge
from ..measures.patterns import patterns_text
from .calibration_table import calibration_markdown, ordered_rows, read_rows, row_key, rows_to_csv
from .roller import ROLLER_ANGLES, roller_result, rotation_columns
from .solve import solve_both
from .sweep import (
    FIT_FRACTION,
    LATTICE_PARAMS,
    LOADS,
    QUICK_SIDE,
    SPECIMEN_SIDE,
    Config,
    Specimen,
    specimen_case,
    sweep,
)

#: Half-width of the ν stencil of the curvature behind nu_fit_sigma.
SIGMA_STEP = 0.01


def _one_load(config: Config, load: str, specimen: Specimen) -> dict:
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
        "stopping": stopping(solved),
        "nu_gauge_pbd": nu_gauge(sites.points, sites.u, case.gauge, axis) if gauge_ok else float("nan"),
        "nu_gauge_fem_at_fit": nu_gauge(sites.points, u_fit, case.gauge, axis) if gauge_ok else float("nan"),
        "nu_fit": fit.nu,
        "error_rms_at_fit": displacement_error(sites.u, u_fit, scale).rms,
        "error_rms_nu0": err(0.0),
        "error_rms_nu03": err(0.3),
        "energy_scale": energy,
    }


def stopping(solved) -> str:
    """How the compared PBD state was reached, as the `stopping` column
    says it: the exact fixed point (no steps, so no stopping test), or the
    run's relaxation and its stopping measure (`chebyshev.describe`)."""
    if solved.exact:
        return "exact fixed point, solved directly: no steps, no stopping test"
    return chebyshev.describe(solved.trajectory.relaxation) + f"; {int(solved.trajectory.steps[-1])} steps"


def fit_at(config: Config, specimen: Specimen, a: float, load: str = "tension_x") -> tuple[float, str]:
    """ν_fit and its `fit_status` of one load at lattice spacing `a` (the
    refinement column: the same specimen, clamps and FEM settings)."""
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
    if not fit.identifiable:
        return "flat"
    if min(abs(fit.nu - b) for b in NU_BOUNDS) < 1e-3:
        return "at bound"
    if error_at_fit > FIT_FRACTION:
        return "no isotropic continuum fits"
    return "ok"


def config_columns(config: Config, specimen: Specimen) -> dict:
    """The columns of a configuration that no load changes: the bulk tensor,
    the pseudo-energy stiffness and the roller-grip ν."""
    out = {}
    lat = LATTICE_PARAMS[config.lattice]
    # a finite-strain rule's stencil is that of its tangent at F = I (its small-strain limit)
    probe = engines.pbd().build_model(st.probe_case(lat, config.neighbours, config.small_strain().rule_of(),
                                                    side=max(specimen.width, 12.0)))
    kind = rules.lookup(config.rule)
    if kind.linear:  # a linear rule has a stencil
        b = st.bulk_tensor(probe)
        out.update({k: b.C[k] for k in st.VOIGT})
        out.update(nu_bulk=b.nu_bulk, elastic_distance=b.elastic_distance, anisotropy_bulk=b.anisotropy,
                   bulk_flags=b.flags or "elastic")
        if config.finite_strain:
            out["bulk_flags"] += " (the small-strain tangent at F = I: the linear rule's stencil)"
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
    roller("nu_roller_column", axis=0, column=True)
    roller("nu_roller_column_half", axis=0, a=a / 2, column=True)
    if "K" in kind.params:  # the lateral coupling's K scales with a² (K_scaling "a2")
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
               "K": float(config.K), "model": config.model or "", "load": load, "a": float(LATTICE_PARAMS[config.lattice].a),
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
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _executor_results(tasks, jobs, scheduler):
    """Yield (config, rows) as tasks finish, on processes or a Dask cluster."""
    if scheduler:
        for (_, c, _s), rows in on_cluster(scheduler, [(run_config, c, s) for c, s in tasks]):
            yield c, rows
        return
    if jobs == 1:
        for c, s in tasks:
            yield c, run_config(c, s)
        return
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
        bar = tqdm(total=len(configs), initial=len(configs) - len(todo), desc="calibration", unit="config")
    try:
        for _, new in _executor_results([(c, specimen) for c in todo], jobs, scheduler):
            rows += new
            rows = ordered_rows(rows, configs, specimen)
            write_text(csv_path, rows_to_csv(rows))
            if bar is not None:
                bar.update(1)
    except KeyboardInterrupt as err:
        # the finished rows are in the CSV already; the summary says what is there
        if rows:
            write_text(md_path, calibration_markdown(ordered_rows(rows, configs, specimen), specimen))
        n_done = len({row_key(r) for r in rows})
        if not n_done:
            raise type(err)(f"calibration interrupted before its first configuration finished (0 of {len(configs)}): "
                            "nothing kept") from None
        raise type(err)(
            f"calibration interrupted: {n_done} of {len(configs)} configurations kept in {csv_path}"
            + (f" and {md_path}" if rows else "") + "; run the same command again to resume"
        ) from None
    finally:
        if bar is not None:
            bar.close()
    rows = ordered_rows(rows, configs, specimen)
    write_text(csv_path, rows_to_csv(rows))
    seconds = time.perf_counter() - t0
    write_text(md_path, calibration_markdown(rows, specimen))
    return CalibrationResult(tuple(rows), csv_path, md_path, len(todo), len(configs) - len(todo), seconds)


def calibrate_cli(out, *, quick=False, base_case=None, jobs=None, scheduler=None, progress: bool = True) -> str:
    """`pbd-vs-fem calibrate`: run the sweep (a progress bar where `progress`), return a short summary."""
    res = calibrate(out, quick=quick, base_case=base_case, jobs=jobs, scheduler=scheduler, progress=progress)
    return (
        f"calibration: {len(res.rows)} rows ({res.computed} configurations computed, {res.skipped} already written) "
        f"in {res.seconds:.1f} s\n" + patterns_text(res.rows) + f"\nwrote {res.csv_path} and {res.md_path}"
    )
