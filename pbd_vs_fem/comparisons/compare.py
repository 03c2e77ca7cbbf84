"""Comparison of one case: the PBD model against FEM on the same geometry.

`compare_case` runs both engines and measures, on the follower sites:

- the displacement error against FEM at the given ν (RMS, max, per
  component), normalised by the largest leader displacement;
- ν_gauge of both fields (the same least-squares estimator);
- the axial and the lateral error each on its own scale, the neck at
  mid-span of both, the nominal strain and whether linear FEM is a
  linearisation there (`lateral`);
- ν_fit, the ν whose FEM field is closest, the error left there, and the
  error curve around it;
- that error split in two through the rule's continuum limit
  (`continuum`): the lattice error (PBD against its own continuum limit,
  which refinement removes) and the model-form error (the continuum limit
  against elasticity at ν_fit, which it does not);
- the energy scale, total PE1 against FEM strain energy (E = 1) at each
  load level of the history, and how constant the ratio stays;
- the lag of the relaxation: each saved step against the quasi-static FEM
  solution, and against the PBD equilibrium at the same load.

The PBD state compared is the exact equilibrium for the linear rules
without fracture, otherwise the final step of the run. A fractured body is
not a continuum; its comparison is reported, and flagged, not hidden.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from ..case import Case
from ..io import write_json, write_text
from . import engines
from .energy import EnergyScale, energy_scale, total_pe1
from .fields import SiteField, follower_field, follower_history
from .fit import NU_BOUNDS, NU_SCAN, NuFit, fit_nu
from .history import LagCurve, lag_curve
from .lateral import lateral_metrics
from .solve import solve_both
from .metrics import displacement_error, nu_gauge

#: Where the FEM clamp line of a leader region lies by default (see
#: `continuum.clamp_case` and docs/model.md).
CLAMP = "sites"
#: Target number of saved steps along the run for the lag curve.
LAG_POINTS = 50
#: FEM strain energies (E = 1) below this times d^2 count as none (a rigid
#: motion of the body), d the largest leader displacement.
ENERGY_FLOOR = 1e-10
#: Tolerance on ν of the linear fit (Brent's xatol).
LINEAR_XATOL = 1e-4
#: The neo-Hookean fit (each evaluation a Newton solve): a scan of ± this
#: about the linear ν_fit, then Brent to this tolerance.
NEOHOOKEAN_SPAN = 0.15
NEOHOOKEAN_XATOL = 5e-3


@dataclass(frozen=True, eq=False)
class Comparison:
    """Everything `compare_case` measured, with the arrays the figures need.

    `sites` holds the followers' reference positions and PBD displacements;
    `u_fem` and `u_fem_fit` the FEM field there at ν and at ν_fit;
    `reference`, `kind`, `positions` the whole PBD configuration compared;
    `fem` the FEM solution at ν; `metrics` the flat dict of metrics.json.
    The FEM settings are the case's, `case.fem`.
    """

    case: Case
    sites: SiteField
    u_fem: np.ndarray
    u_fem_fit: np.ndarray
    reference: np.ndarray
    kind: np.ndarray
    positions: np.ndarray
    fem: object
    fit: NuFit
    energy: EnergyScale
    lag: Optional[LagCurve]
    metrics: dict


def loading_axis(case: Case) -> int:
    """0 if the largest leader displacement is along x, 1 if along y."""
    d = case.leader_displacements(np.arange(case.steps + 1))
    i = np.unravel_index(np.argmax(np.abs(d)), d.shape)
    return int(i[-1])


def _lag_steps(case: Case, every: Optional[int]) -> tuple[int, set]:
    every = every or max(1, case.steps // LAG_POINTS)
    extra = set(case.saved_steps) | {case.loading_steps}
    return every, {s for s in extra if 0 < s <= case.steps}


def _fit_nonlinear(case, sites, field, d, scale, scan, note=None):
    """ν_fit for a nonlinear model, where each evaluation is a Newton solve.

    The cheap linear fit gives the starting point; a three-point scan
    around it (± `NEOHOOKEAN_SPAN`) brackets the nonlinear minimum and the
    bounded search refines it to `NEOHOOKEAN_XATOL`.
    """
    if scan is None:
        lin = engines.FEMField(case.with_fem(model="linear"), sites.points)
        nu0 = fit_nu(lin.error_function(sites.u, d, scale), xatol=LINEAR_XATOL).nu
        nu0 = float(case.fem.nu) if not np.isfinite(nu0) else nu0
        lo, hi = NU_BOUNDS
        scan = sorted({float(np.clip(nu0 + k * NEOHOOKEAN_SPAN, lo + 0.01, hi - 0.01)) for k in (-1, 0, 1)})
    err = field.error_function(sites.u, d, scale)
    count = [0]

    def err_said(nu):
        e = err(nu)
        count[0] += 1
        if note is not None:
            note(f"  Newton solve {count[0]} of the ν fit: ν = {nu:.4f}, error {e:.4g}")
        return e

    return fit_nu(err_said, scan=scan, xatol=NEOHOOKEAN_XATOL)


def _fit(case, sites, field, d, scale, fit_scan, note=None) -> tuple[NuFit, float]:
    """ν_fit of the followers' field and the seconds it took."""
    t0 = time.perf_counter()
    if case.fem.model == "linear":
        fit = fit_nu(field.error_function(sites.u, d, scale), scan=fit_scan or NU_SCAN, xatol=LINEAR_XATOL)
    else:
        fit = _fit_nonlinear(case, sites, field, d, scale, fit_scan, note)
    return fit, time.perf_counter() - t0


@dataclass(frozen=True, eq=False)
class _History:
    """The saved steps of the run, their leader displacements (S, n_regions,
    2) and the PBD equilibria at their loads (by rounded load, exact rules)."""

    steps: np.ndarray
    D: np.ndarray
    eq_cache: dict


def _load_key(d) -> tuple:
    return tuple(np.round(np.asarray(d).ravel(), 12))


def _lag_history(solved, scale: float, end_error_rms: float):
    """The lag curve (None without a run) and the `_History` it walked (None
    without a run): each saved step against the quasi-static FEM solution
    at the case's ν, and against the PBD equilibrium at the same load. It
    needs no ν fit, so the comparison draws it while the fit runs."""
    if solved.trajectory is None:
        return None, None
    P = engines.pbd()
    case, traj, field = solved.case, solved.trajectory, solved.field
    steps = np.asarray(traj.steps)
    D = case.leader_displacements(steps)  # (S, n_regions, 2)
    u_hist = follower_history(solved.reference, traj.positions, solved.kind)
    u_q = np.stack([field.at(D[i]) for i in range(len(steps))])
    u_eq = None
    eq_cache: dict[tuple, np.ndarray] = {}
    if solved.exact:
        u_eq = np.empty_like(u_hist)
        keys = [_load_key(D[i]) for i in range(len(steps))]
        first = {k: i for i, k in reversed(list(enumerate(keys)))}
        # every distinct load level in one call: one factorisation or hierarchy
        xs = np.asarray(P.equilibrium(solved.pbd_model, D[list(first.values())]), dtype=float)
        eq_cache.update(zip(first, xs))
        for i in range(len(steps)):
            u_eq[i] = follower_field(solved.reference, eq_cache[keys[i]], solved.kind).u
    lag_result = lag_curve(
        steps, np.abs(D).max(axis=(1, 2)), u_hist, u_q, scale,
        u_equilibrium=u_eq, end_error_rms=end_error_rms,
    )
    return lag_result, _History(steps, D, eq_cache)


def _energy_history(solved, hist, scale: float, nu_energy: float) -> EnergyScale:
    """The energy scale, total PE1 against FEM strain energy (E = 1) at ν
    `nu_energy`, at each distinct load of `hist` (from `_lag_history`), or
    at the compared state alone without a run (`hist` None)."""
    P = engines.pbd()
    case, pbd_model, kind = solved.case, solved.pbd_model, solved.kind
    traj, field = solved.trajectory, solved.field
    floor = ENERGY_FLOOR * scale**2
    if hist is None:
        p1 = P.pe1(pbd_model, solved.positions)
        d_final = case.leader_displacements(case.steps)
        return energy_scale(
            np.array([case.steps]), np.array([float(total_pe1(p1, kind))]),
            np.array([float(field.solution(d_final, nu_energy).strain_energy)]), floor=floor,
        )
    levels, pe, we = [], [], []
    seen = set()
    for i in range(len(hist.steps)):
        key = _load_key(hist.D[i])
        if solved.exact:
            if key in seen:
                continue
            seen.add(key)
            p1 = P.pe1(pbd_model, hist.eq_cache[key])
        else:
            p1 = traj.pe1[i]
        levels.append(int(hist.steps[i]))
        pe.append(float(total_pe1(p1, kind)))
        we.append(float(field.solution(hist.D[i], nu_energy).strain_energy))
    return energy_scale(np.array(levels), np.array(pe), np.array(we), floor=floor)


def _nan_to_none(v):
    """JSON has no NaN or infinity: undefined numbers become null."""
    if isinstance(v, (list, tuple)):
        return [_nan_to_none(x) for x in v]
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


def compare_case(
    case: Case,
    *,
    lag: bool = True,
    lag_every: Optional[int] = None,
    fit_scan=None,
    clamp: Optional[str] = None,
    say=None,
    ready=None,
) -> Comparison:
    """Compare the PBD model of `case` with FEM; see the module docstring.

    The FEM side solves with the case's settings, `case.fem` (change them
    with `Case.with_fem`).

    Parameters
    ----------
    lag : run the PBD relaxation for the lag curve (needed anyway, and
        always done, when the case has no exact equilibrium).
    lag_every : save every this many steps for the lag curve (default: about
        `LAG_POINTS` along the run, plus the figure's steps and the end of
        loading).
    fit_scan : the coarse ν scan of the fit (default `fit.NU_SCAN`; for the
        neo-Hookean model three points about the linear ν_fit).
    clamp : where the FEM's (and the continuum limit's) Dirichlet data of a
        leader region ends: "box" (the region as written), "sites" (the
        outermost leader sites) or "half" (half a spacing beyond them);
        default `CLAMP` (docs/model.md, "Where the FEM clamp line lies").
    say : called with a line of progress at each stage (and each Newton
        solve of a nonlinear fit), e.g. ``print``; None says nothing.
    ready : called as ``ready(state, names)`` as soon as `state` (a
        partial `Comparison`: what is not yet computed is None or missing
        from its `metrics`) holds what the figures `names` of
        `figure_data.FIGURES` show, so that they can be drawn while the
        comparison goes on: the state at the case's ν first (its PBD
        relaxation run then follows, where the compared state needs none),
        then the lag curve, then the ν fit.
    """
    from .continuum import error_split

    fem = case.fem
    t_start = time.perf_counter()

    def note(text):
        if say is not None:
            say(f"[{time.perf_counter() - t_start:6.1f} s] {text}")

    clamp = CLAMP if clamp is None else clamp
    every, extra = _lag_steps(case, lag_every)
    # with `ready`, the run that only the lag curve needs follows the state at ν
    run_later = ready is not None and lag and engines.has_exact_equilibrium(case)
    solved = solve_both(case, run=lag and not run_later, steps=case.steps, every=every, save_steps=sorted(extra),
                        clamp=clamp)
    pbd_model = solved.pbd_model
    kind, reference, positions, sites = solved.kind, solved.reference, solved.positions, solved.sites
    exact, traj, field = solved.exact, solved.trajectory, solved.field
    d_final = case.leader_displacements(case.steps)
    scale = case.max_leader_displacement()
    if not scale > 0:
        raise ValueError(f"case {case.name!r}: the leaders never move, so there is nothing to compare")
    state_name = "exact equilibrium" if exact else f"final step {int(traj.steps[-1])} of the relaxation"

    note(f"PBD {state_name}: {len(kind)} sites; FEM {fem.model} P{fem.order} h = {fem.h:g} ...")
    u_fem = field.at(d_final)
    fem_sol = field.solution(d_final)
    note(f"FEM solved ({fem_sol.n_dofs} DOFs); fitting ν ...")
    fem_seconds = field.seconds
    err = displacement_error(sites.u, u_fem, scale)

    def state(**kw):
        base = dict(case=case, sites=sites, u_fem=u_fem, u_fem_fit=None, reference=reference, kind=kind,
                    positions=positions, fem=fem_sol, fit=None, energy=None, lag=None,
                    metrics={"pbd_state": state_name, "displacement_scale": float(scale),
                             "error_rms": err.rms, "error_max": err.max})
        return Comparison(**{**base, **kw})

    if run_later:
        ready(state(), ("overlay.png", "error_map.png"))
        # only positions are read from this run (the energy scale of an
        # exact case takes PE1 at the equilibria of its loads)
        traj = engines.pbd().run(pbd_model, steps=case.steps, every=every, progress=False, save_steps=sorted(extra),
                                 pe1=False)
        solved = dataclasses.replace(solved, trajectory=traj)
    pbd_seconds = solved.pbd_seconds

    # the lag curve needs no ν fit: on the linear model (superpositions of
    # unit solutions) it comes first, so its figure can be drawn while the
    # fit runs; a nonlinear one (a Newton solve per load) follows the fit,
    # as its progress lines say
    early_lag = fem.model == "linear"
    lag_result, history = _lag_history(solved, scale, err.rms) if early_lag else (None, None)
    if ready is not None:
        ready(state(lag=lag_result), ("lag_curve.png",) if run_later else ("overlay.png", "error_map.png", "lag_curve.png"))

    axis = loading_axis(case)
    nu_pbd = nu_gauge(sites.points, sites.u, case.gauge, axis)
    nu_fem = nu_gauge(sites.points, u_fem, case.gauge, axis)

    fit, fit_seconds = _fit(solved.fem_case, sites, field, d_final, scale, fit_scan, note)
    if ready is not None:
        ready(state(fit=fit), ("nu_fit_curve.png",))
    note(f"ν_fit = {fit.nu:.4g} after {fit.evaluations} FEM solves; load history ...")
    nu_best = fit.nu if fit.identifiable else float(fem.nu)  # a flat curve: every ν is as good
    # the energy levels: at ν_fit (linear: cheap re-solves); at ν for a
    # nonlinear model, where they reuse the lag curve's Newton solves
    nu_energy = nu_best if fem.model == "linear" else float(fem.nu)
    u_fit = field.at(d_final, nu_best)
    err_fit = displacement_error(sites.u, u_fit, scale)
    nu_fit_gauge = nu_gauge(sites.points, u_fit, case.gauge, axis)

    if not early_lag:
        lag_result, history = _lag_history(solved, scale, err.rms)
    energy = _energy_history(solved, history, scale, nu_energy)
    energy_states = "equilibrium" if exact else "trajectory"

    broken = int(traj.broken[-1]) if (traj is not None and not exact) else 0
    split = error_split(pbd_model, sites, u_fit, scale, fem.h, clamp)
    metrics = {
        "case": case.name,
        "n_sites": int(len(sites)),
        "n_sites_total": int(len(kind)),
        "fem_model": fem.model,
        "fem_dofs": int(fem_sol.n_dofs),
        "fem_order": int(fem.order),
        "fem_h": float(fem.h),
        "fem_plane": fem.plane,
        "fem_clamp": clamp,
        "nu": float(fem.nu),
        "pbd_state": state_name,
        "pbd_step": int(case.steps),
        "error_rms": err.rms,
        "error_max": err.max,
        "error_rms_x": err.rms_x,
        "error_rms_y": err.rms_y,
        "error_max_x": err.max_x,
        "error_max_y": err.max_y,
        "displacement_scale": float(scale),
        "loading_axis": "xy"[axis],
        "nu_gauge_pbd": nu_pbd,
        "nu_gauge_fem": nu_fem,
        "nu_gauge_fem_at_fit": nu_fit_gauge,
        "nu_fit": fit.nu,
        "error_rms_at_fit": err_fit.rms,
        "error_max_at_fit": err_fit.max,
        "error_rms_lattice": split["error_rms_lattice"],
        "error_rms_model": split["error_rms_model"],
        "error_rms_x_at_fit": err_fit.rms_x,
        "error_rms_y_at_fit": err_fit.rms_y,
        "nu_fit_evaluations": fit.evaluations,
        "nu_fit_converged": fit.converged,
        "nu_fit_identifiable": fit.identifiable,
        "nu_fit_at_bound": bool(fit.identifiable and min(abs(fit.nu - b) for b in NU_BOUNDS) < 1e-3),
        "nu_fit_curve_nu": [float(v) for v in fit.curve_nu],
        "nu_fit_curve_error": [float(v) for v in fit.curve_error],
        "energy_ratio_mean": energy.mean,
        "energy_ratio_spread": energy.spread,
        "energy_ratio_final": float(energy.ratio[-1]) if len(energy.ratio) else float("nan"),
        "energy_ratio_steps": [int(s) for s in energy.steps],
        "energy_ratio": [float(v) for v in energy.ratio],
        "energy_states": energy_states,
        "energy_nu": nu_energy,
        "fractured": bool(broken > 0),
        "broken_bonds": broken,
        "pbd_seconds": float(pbd_seconds),
        "pbd_run_seconds": float(traj.seconds) if traj is not None else None,
        "fem_seconds": float(fem_seconds),
        "fit_seconds": float(fit_seconds),
    }
    metrics.update(lateral_metrics(case, reference, positions, kind, pbd_model.leader_region, sites.u, u_fem,
                                   fem_sol.displacement_at, d_final, axis))
    rigid = float(fem_sol.strain_energy) <= ENERGY_FLOOR * scale**2
    metrics["fem_rigid_motion"] = bool(rigid)
    notes = []
    if broken:
        notes.append(
            f"the PBD body is fractured ({broken} broken bonds): it is not a continuum, and the "
            "FEM comparison measures how far the pieces are from the intact continuum"
        )
    if rigid:
        notes.append("the FEM body moves rigidly (no leader region holds it), so it stores no energy and ν plays no part")
    if "continuum_note" in split:
        metrics["continuum_note"] = split["continuum_note"]
    if notes:
        metrics["note"] = "; ".join(notes)
    if lag_result is not None:
        metrics.update(lag_result.summary())
    metrics = {k: _nan_to_none(v) for k, v in metrics.items()}
    return Comparison(
        case=case, sites=sites, u_fem=u_fem, u_fem_fit=u_fit,
        reference=reference, kind=kind, positions=positions, fem=fem_sol, fit=fit,
        energy=energy, lag=lag_result, metrics=metrics,
    )


# ------------------------------------------------------------- tables ---
def format_value(v, digits: int = 4) -> str:
    """A metric as table text: n/a for missing or non-finite numbers,
    `digits` significant figures (e-notation below 1e-3), no "-0"."""
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            return "n/a"
        v += 0.0
        return f"{v:.{digits}g}" if (abs(v) >= 1e-3 or v == 0) else f"{v:.{max(digits - 1, 1)}e}"
    return str(v)


_fmt = format_value


#: The rows of the short table: (label, metrics key).
TABLE_ROWS = (
    ("case", "case"),
    ("PBD state", "pbd_state"),
    ("follower sites", "n_sites"),
    ("FEM model", "fem_model"),
    ("FEM DOFs", "fem_dofs"),
    ("nu (FEM)", "nu"),
    ("error RMS / d", "error_rms"),
    ("error max / d", "error_max"),
    ("axial error RMS / RMS of FEM u_axial", "error_rms_axial"),
    ("lateral error RMS / RMS of FEM u_lateral", "error_rms_lateral"),
    ("neck ratio PBD (mid-span width / reference)", "neck_ratio_pbd"),
    ("neck ratio FEM (mid-span width / reference)", "neck_ratio_fem"),
    ("nominal strain (pull / leader gap)", "nominal_strain"),
    ("FEM regime", "fem_regime_note"),
    ("nu_gauge PBD", "nu_gauge_pbd"),
    ("nu_gauge FEM", "nu_gauge_fem"),
    ("nu_fit", "nu_fit"),
    ("error RMS at nu_fit / d", "error_rms_at_fit"),
    ("lattice error RMS / d (PBD vs its continuum limit)", "error_rms_lattice"),
    ("model-form error RMS / d (continuum limit vs FEM at nu_fit)", "error_rms_model"),
    ("energy ratio PE1 / W (E = 1)", "energy_ratio_mean"),
    ("energy ratio spread", "energy_ratio_spread"),
    ("fractured", "fractured"),
    ("PBD seconds", "pbd_seconds"),
    ("FEM seconds", "fem_seconds"),
)


def table_rows(metrics: dict) -> list[tuple[str, str]]:
    """(label, formatted value) pairs of the short table."""
    return [(label, _fmt(metrics.get(key))) for label, key in TABLE_ROWS]


def table_text(metrics: dict) -> str:
    rows = table_rows(metrics)
    w = max(len(r[0]) for r in rows)
    return "\n".join(f"{a:<{w}}  {b}" for a, b in rows)


def table_markdown(metrics: dict) -> str:
    lines = ["| quantity | value |", "|---|---|"]
    lines += [f"| {a} | {b} |" for a, b in table_rows(metrics)]
    return "\n".join(lines) + "\n"


def table_csv(metrics: dict) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["quantity", "key", "value"])
    for label, key in TABLE_ROWS:
        v = metrics.get(key)
        w.writerow([label, key, "" if v is None else v])
    return buf.getvalue()


def write_comparison(comp: Comparison, out, figures: bool = True, painters=None, sent=()) -> list[Path]:
    """Write metrics.json, comparison.csv, comparison.md and the figures to
    `out`. With `painters` (`pbd_vs_fem.painters.Painters`) the figures are
    theirs: those in `sent` were submitted already, the rest are submitted
    here, and all are waited for before this returns."""
    from . import figure_data

    out = Path(out)
    if figures and painters is not None:
        figure_data.submit(painters, comp, out, [n for n, *_ in figure_data.FIGURES if n not in sent])
    elif painters is not None:
        painters.cancel()
    files = [
        write_json(out / "metrics.json", comp.metrics),
        write_text(out / "comparison.csv", table_csv(comp.metrics)),
        write_text(out / "comparison.md", f"# {comp.case.name}: PBD against FEM\n\n" + table_markdown(comp.metrics)),
    ]
    if figures:
        if painters is not None:
            painters.finish()
        else:
            figure_data.draw_here(comp, out)
        from ..figures import saved_files

        for name, *_ in figure_data.FIGURES:
            if figure_data.has_figure(comp, name):
                files += saved_files(out / name)
    return files


def compare_case_cli(case: Case, out, say=None, allow_inversion: bool = False, painters=None) -> str:
    """`pbd-vs-fem compare`: compare, write the files (a whole directory,
    `io.output_directory`), return the short table. A Poisson K at or beyond
    the case's inversion bound is refused unless `allow_inversion` (then the
    text ends with a note saying so).

    With `painters` (`pbd_vs_fem.painters.start()`, which the command line
    calls before it loads the case) the figures are drawn by the painter's
    processes, each as soon as `compare_case` has what it shows (its
    ``ready``): the same files (tested). Without, they are drawn here
    after the comparison."""
    from ..io import check_output_target, output_directory
    from . import figure_data

    try:
        check_output_target(out)  # before minutes of work, not after
        folds = engines.pbd_poisson_k_beyond_bound(case, allow=allow_inversion)
        t0 = time.perf_counter()
        with output_directory(out) as tmp:
            sent: list[str] = []

            def ready(state, names):
                sent.extend(figure_data.submit(painters, state, tmp, names))

            comp = compare_case(case, say=say, ready=ready if painters is not None else None)
            files = write_comparison(comp, tmp, painters=painters, sent=sent)
    except BaseException:
        if painters is not None:
            painters.cancel()
        raise
    text = table_text(comp.metrics)
    text += f"\nwall time {time.perf_counter() - t0:.1f} s; wrote {len(files)} files to {out}"
    return text + (f"\nnote: {folds}" if folds is not None else "")
