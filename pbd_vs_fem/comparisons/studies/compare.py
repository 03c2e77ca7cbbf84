"""Comparison of one case: the PBD model against FEM on the same geometry.

`compare_case` runs both engines and measures, on the follower sites:

- the displacement error against FEM at the given ν (RMS, max, per
  component), normalised by the largest leader displacement;
- ν_gauge of both fields (the same least-squares estimator);
- the axial and the lateral error each on its own scale, the neck at
  mid-span of both, the nominal strain and whether linear FEM is a
  linearisation there (`measures.lateral`);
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
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ...case import Case
from ..measures import engines
from ..measures.continuum import CLAMP, error_split
from ..measures.energy import EnergyScale, energy_scale, total_pe1
from ..measures.fields import SiteField, follower_field, follower_history
from ..measures.fit import NU_BOUNDS, NU_SCAN, NuFit, fit_nu
from ..measures.history import LagCurve, lag_curve
from ..measures.lateral import lateral_metrics
from ..measures.metrics import displacement_error, nu_gauge
from .solve import solve_both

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
    note = _progress(say)
    clamp = CLAMP if clamp is None else clamp
    every, extra = _lag_steps(case, lag_every)
    # with `ready`, the run that only the lag curve needs follows the state at ν
    run_later = ready is not None and lag and engines.has_exact_equilibrium(case)
    solved = solve_both(case, run=lag and not run_later, steps=case.steps, every=every, save_steps=sorted(extra),
                        clamp=clamp)
    at_nu = _state_at_nu(solved, note)
    if run_later:
        ready(at_nu.state(), ("overlay.png", "error_map.png"))
        solved = _with_run(solved, every, extra)

    # the lag curve needs no ν fit: on the linear model (superpositions of
    # unit solutions) it comes first, so its figure can be drawn while the
    # fit runs; a nonlinear one (a Newton solve per load) follows the fit,
    # as its progress lines say
    early_lag = case.fem.model == "linear"
    lag_result, history = _lag_history(solved, at_nu.scale, at_nu.error.rms) if early_lag else (None, None)
    if ready is not None:
        ready(at_nu.state(lag=lag_result),
              ("lag_curve.png",) if run_later else ("overlay.png", "error_map.png", "lag_curve.png"))

    fit, fit_seconds = _fit(solved.fem_case, solved.sites, solved.field, at_nu.d_final, at_nu.scale, fit_scan, note)
    if ready is not None:
        ready(at_nu.state(fit=fit), ("nu_fit_curve.png",))
    note(f"ν_fit = {fit.nu:.4g} after {fit.evaluations} FEM solves; load history ...")
    nu_best = fit.nu if fit.identifiable else float(case.fem.nu)  # a flat curve: every ν is as good
    # the energy levels: at ν_fit (linear: cheap re-solves); at ν for a
    # nonlinear model, where they reuse the lag curve's Newton solves
    nu_energy = nu_best if case.fem.model == "linear" else float(case.fem.nu)
    u_fit = solved.field.at(at_nu.d_final, nu_best)

    if not early_lag:
        lag_result, history = _lag_history(solved, at_nu.scale, at_nu.error.rms)
    energy = _energy_history(solved, history, at_nu.scale, nu_energy)
    split = error_split(solved.pbd_model, solved.sites, u_fit, at_nu.scale, case.fem.h, clamp)
    metrics = _metrics(solved, at_nu, fit, u_fit, energy, split, lag_result, clamp=clamp, nu_energy=nu_energy,
                       fit_seconds=fit_seconds)
    return at_nu.state(u_fem_fit=u_fit, fit=fit, energy=energy, lag=lag_result, metrics=metrics)


def _progress(say):
    """A `note(text)` that passes each stage to `say` with the seconds since
    the comparison began (nothing without `say`)."""
    t_start = time.perf_counter()

    def note(text):
        if say is not None:
            say(f"[{time.perf_counter() - t_start:6.1f} s] {text}")

    return note


@dataclass(frozen=True, eq=False)
class _AtNu:
    """The compared state at the case's ν: the PBD state, the FEM solution
    at the final load, and the error between them."""

    solved: object
    d_final: np.ndarray
    scale: float
    state_name: str
    u_fem: np.ndarray
    fem: object
    fem_seconds: float
    error: object

    def state(self, **kw) -> Comparison:
        """A `Comparison` of what is known so far (the rest None), updated by `kw`."""
        s = self.solved
        base = dict(case=s.case, sites=s.sites, u_fem=self.u_fem, u_fem_fit=None, reference=s.reference,
                    kind=s.kind, positions=s.positions, fem=self.fem, fit=None, energy=None, lag=None,
                    metrics={"pbd_state": self.state_name, "displacement_scale": float(self.scale),
                             "error_rms": self.error.rms, "error_max": self.error.max})
        return Comparison(**{**base, **kw})


def _state_at_nu(solved, note) -> _AtNu:
    """The FEM field at the case's ν and the final load, and the PBD state's
    error against it (ValueError where the leaders never move)."""
    case = solved.case
    d_final = case.leader_displacements(case.steps)
    scale = case.max_leader_displacement()
    if not scale > 0:
        raise ValueError(f"case {case.name!r}: the leaders never move, so there is nothing to compare")
    traj = solved.trajectory
    state_name = "exact equilibrium" if solved.exact else f"final step {int(traj.steps[-1])} of the relaxation"
    fem = case.fem
    note(f"PBD {state_name}: {len(solved.kind)} sites; FEM {fem.model} P{fem.order} h = {fem.h:g} ...")
    u_fem = solved.field.at(d_final)
    fem_sol = solved.field.solution(d_final)
    note(f"FEM solved ({fem_sol.n_dofs} DOFs); fitting ν ...")
    return _AtNu(solved, d_final, scale, state_name, u_fem, fem_sol, solved.field.seconds,
                 displacement_error(solved.sites.u, u_fem, scale))


def _with_run(solved, every, extra):
    """`solved` with the PBD run the lag curve reads (positions only: the
    energy scale of an exact case takes PE1 at the equilibria of its loads)."""
    case = solved.case
    traj = engines.pbd().run(solved.pbd_model, steps=case.steps, every=every, progress=False,
                             save_steps=sorted(extra), pe1=False)
    return dataclasses.replace(solved, trajectory=traj)


def _metrics(solved, at_nu: _AtNu, fit: NuFit, u_fit, energy: EnergyScale, split: dict, lag_result, *,
             clamp: str, nu_energy: float, fit_seconds: float) -> dict:
    """The flat dict of metrics.json (undefined numbers as None)."""
    case, sites = solved.case, solved.sites
    fem = case.fem
    traj, scale, err, fem_sol = solved.trajectory, at_nu.scale, at_nu.error, at_nu.fem
    axis = loading_axis(case)
    err_fit = displacement_error(sites.u, u_fit, scale)
    broken = int(traj.broken[-1]) if (traj is not None and not solved.exact) else 0
    metrics = {
        "case": case.name,
        "n_sites": int(len(sites)),
        "n_sites_total": int(len(solved.kind)),
        "fem_model": fem.model,
        "fem_dofs": int(fem_sol.n_dofs),
        "fem_order": int(fem.order),
        "fem_h": float(fem.h),
        "fem_plane": fem.plane,
        "fem_clamp": clamp,
        "nu": float(fem.nu),
        "pbd_state": at_nu.state_name,
        "pbd_step": int(case.steps),
        "error_rms": err.rms,
        "error_max": err.max,
        "error_rms_x": err.rms_x,
        "error_rms_y": err.rms_y,
        "error_max_x": err.max_x,
        "error_max_y": err.max_y,
        "displacement_scale": float(scale),
        "loading_axis": "xy"[axis],
        "nu_gauge_pbd": nu_gauge(sites.points, sites.u, case.gauge, axis),
        "nu_gauge_fem": nu_gauge(sites.points, at_nu.u_fem, case.gauge, axis),
        "nu_gauge_fem_at_fit": nu_gauge(sites.points, u_fit, case.gauge, axis),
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
        "energy_states": "equilibrium" if solved.exact else "trajectory",
        "energy_nu": nu_energy,
        "fractured": bool(broken > 0),
        "broken_bonds": broken,
        "pbd_seconds": float(solved.pbd_seconds),
        "pbd_run_seconds": float(traj.seconds) if traj is not None else None,
        "fem_seconds": float(at_nu.fem_seconds),
        "fit_seconds": float(fit_seconds),
    }
    metrics.update(lateral_metrics(case, solved.reference, solved.positions, solved.kind,
                                   solved.pbd_model.leader_region, sites.u, at_nu.u_fem,
                                   fem_sol.displacement_at, at_nu.d_final, axis))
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
    return {k: _nan_to_none(v) for k, v in metrics.items()}
