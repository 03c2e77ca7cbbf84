"""The report: calibration, every paper case, equilibrium against relaxation,
and the cost of PBD against FEM at equal accuracy.

`report` writes ``report.html`` (self-contained: figures embedded as base64
PNG) and ``report.md`` (figures as files beside it). Every sentence with a
number in it is computed from the results it describes.
"""

from __future__ import annotations

import contextlib
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from tqdm.auto import tqdm

from ...case import Case
from ...catalogue import CASES, get_case
from ...figures import coordinate_labels, figure, legend_outside, raster_only, save as save_figure
from ...io import check_output_target, default_every, output_directory, write_text
from ...pbd.model import FOLLOWER, FRAME
from ...pbd.plots import write_figures
from . import reproduction_command
from ..measures.patterns import patterns
from ..studies import calibration as cal, calibration_table, refinement, sweep
from ..studies.compare import compare_case
from ..studies.cost import STEP_BUDGETS, STEP_CASES, STEP_TOL, RelaxationCost, cost_table, fem_cost, relaxation_step_table
from ..studies.relaxation import (
    PAPER_STEPS,
    QUICK_RELAX_STEPS,
    RELAX_STEPS,
    decay_rate,
    distance_to_fixed_point,
    relaxation_run,
    symmetry_table,
)
from ..studies.solve import solve_pbd
from .comparison import format_value, write_comparison
from .page import Page, slug

#: Cases of the quick report.
QUICK_CASES = ("shear_square", "tensile_square_fracture", "astm_square")
#: The case of the relaxation and cost sections.
ASTM_CASE = "astm_square"


def _spaced(n: int) -> str:
    """An integer with thin groups of three: 10000 -> "10 000"."""
    return f"{n:,}".replace(",", " ")


RELAXATION_HEADING = f"The exact equilibrium against the paper's {PAPER_STEPS[0]}- and {_spaced(PAPER_STEPS[1])}-step relaxations"


@dataclass(frozen=True)
class ReportResult:
    html_path: Path
    md_path: Path
    n_cases: int
    seconds: float


# ------------------------------------------------------------ helpers ---
def _f(v, digits=3) -> str:
    return format_value(v, digits)


_FIG_RE = re.compile(r"\((Figs?\.[^()]*(?:\([^()]*\)[^()]*)*)\)")


def paper_figures(case) -> str:
    """The paper's figure(s) a catalogue case stands for, from its description."""
    m = _FIG_RE.search(case.description)
    return m.group(1) if m else "–"


# -------------------------------------------------------- calibration ---
def calibration_figure(rows, path: Path) -> Path:

    ok = [r for r in rows if r.get("status") == "ok" and r["load"] in ("tension_x", "tension_y")]
    labels = sorted({(r["rule"], r["K"]) for r in ok}, key=lambda t: (t[0] == "poisson", t[0], t[1]))
    fig, (a1, a2) = figure(1, 2, figsize=(12, 4.2))
    lattices = sorted({r["lattice"] for r in ok})
    marks = dict(zip(lattices, "os^vDP*X"))
    for i, (rule, K) in enumerate(labels):
        for r in ok:
            if (r["rule"], r["K"]) != (rule, K):
                continue
            x = i + (-0.15 if r["load"] == "tension_x" else 0.15) + 0.05 * ["cn", "cn-1", "2nd-shell"].index(r["neighbourhood"])
            c = "tab:blue" if r["load"] == "tension_x" else "tab:orange"
            a1.plot(x, r["nu_fit"], marks[r["lattice"]], color=c, ms=4, alpha=0.8)
            a2.semilogy(x, max(r["error_rms_at_fit"], 1e-16), marks[r["lattice"]], color=c, ms=4, alpha=0.8)
    names = [f"{rule}\nK={K:g}" if rule == "poisson" else rule.replace("_", "\n") for rule, K in labels]
    for a in (a1, a2):
        a.set_xticks(range(len(labels)))
        a.set_xticklabels(names, fontsize=7)
    a1.axhline(0, color="k", lw=0.5)
    a1.set_ylabel("ν_fit (effective Poisson ratio)")
    a2.set_ylabel("RMS |u_PBD − u_FEM| at ν_fit / d")
    for lat, mk in marks.items():
        a1.plot([], [], mk, color="0.4", label=lat)
    a1.plot([], [], "s", color="tab:blue", label="tension x")
    a1.plot([], [], "s", color="tab:orange", label="tension y")
    legend_outside(a2, fontsize=7, handles=a1.get_legend_handles_labels()[0])
    a1.set_title("ν_fit under clamped grips (tension rows)")
    a2.set_title("error left at ν_fit")
    return save_figure(fig, path)


def _models_section(doc: Page, lin, nh):
    doc.heading(f"{lin.case.name}: linear against neo-Hookean FEM at the paper's stretch")
    d = lin.metrics["displacement_scale"]
    shape = lin.case.shape
    L = shape.dim("D") if hasattr(shape, "dim") else shape.bounds[2] - shape.bounds[0]
    doc.para(
        f"The paper pulls the grip by {d:g} units with {L:.4g} units between the grips (a mean strain of "
        f"{d / L:.3g}), far past small strain. The same PBD "
        "equilibrium set against both FEM models (P2, the case's mesh):"
    )
    keys = (("error RMS / d at ν", "error_rms"), ("error max / d at ν", "error_max"), ("ν_gauge FEM at ν", "nu_gauge_fem"),
            ("ν_fit", "nu_fit"), ("error RMS / d at ν_fit", "error_rms_at_fit"), ("PE1 / W mean", "energy_ratio_mean"),
            ("PE1 / W spread", "energy_ratio_spread"), ("FEM seconds (one solve)", "fem_seconds"),
            ("ν fit seconds", "fit_seconds"))
    doc.table(("quantity", "linear", "neo-Hookean"),
              [[k, _f(lin.metrics.get(v)), _f(nh.metrics.get(v))] for k, v in keys])
    dd = doc.out / "cases" / f"{lin.case.name}_neo-hookean"
    doc.figures([dd / n for n in ("overlay.png", "nu_fit_curve.png") if (dd / n).exists()],
                "Neo-Hookean: PBD over the deformed mesh, and the error against ν.")


def _calibration_section(doc: Page, rows, source: str):
    doc.heading("Calibration: lattice and rule as a continuum")
    doc.para(source)
    doc.heading("What the table shows", 3)
    doc.bullets(patterns(rows))
    doc.figures([calibration_figure(rows, doc.out / "figures" / "calibration.png")],
                "ν_fit and the error left at it, per rule; marker: lattice; blue: tension x, orange: tension y.")
    doc.heading("The rule as a material: bulk operator, PE1 stiffness, roller-grip ν", 3)
    doc.para("One row per configuration. C: the stencil's nearest elastic operator (max(C11, C22) = 1); "
             "ν_bulk: its isotropic part's 2D ratio; PE1 C: the pseudo-energy stiffness of affine strains "
             "(not the rule's operator); ν_roller: ν_gauge under roller grips (the pulled component only).")
    cfg = calibration_table.config_rows(rows)
    doc.table([h for _, h in calibration_table.CONFIG_TABLE],
              [[(_f(r.get(c)) if c != "K" or r["rule"] == "poisson" else "") for c, _ in calibration_table.CONFIG_TABLE] for r in cfg],
              name="calibration_configurations")
    doc.heading("Per load, clamped grips", 3)
    doc.para("Clamped grips prescribe u_y = 0: a ν_fit ≈ 0 here is the clamps' statement for every componentwise rule.")
    body = [[(_f(r.get(c)) if c != "K" or r["rule"] == "poisson" else "") for c, _ in calibration_table.LOAD_TABLE] for r in rows]
    doc.table([h for _, h in calibration_table.LOAD_TABLE], body, name="calibration")


# -------------------------------------------------- neo-Hookean rule ---
#: The neo-Hookean elastic rule's catalogue case (its FEM: neo-Hookean).
NEO_RULE_CASE = "astm_square_neo_hookean"
#: The per-lattice readings of the elastic rule's two energies: (column, heading).
NEO_READINGS = (("nu_roller", "ν_roller (bands)"), ("nu_roller_column", "ν_roller (column ends)"),
                ("nu_roller_half", "ν_roller a/2"), ("nu_fit", "ν_fit tension x (clamped)"),
                ("rotation_strain_30", "bond stretch, 30° rotation"))


def neo_rule_rows(rows) -> list[dict]:
    """Per lattice, the elastic rule's readings under both energies (the
    tension-x row of each configuration), and their differences over the
    sweep's strain."""
    cfg = [r for r in calibration_table.config_rows(rows) if r["rule"] == "elastic"]
    neo = {r["lattice"]: r for r in cfg if calibration_table.finite_strain_row(r)}
    lin = {r["lattice"]: r for r in cfg if not calibration_table.finite_strain_row(r)}
    out = []
    for lat in (lat for lat in lin if lat in neo):
        row = {"lattice": lat}
        for key, _ in NEO_READINGS:
            a, b = float(lin[lat].get(key, math.nan)), float(neo[lat].get(key, math.nan))
            row[key] = (a, b, (b - a) / sweep.STRAIN)
        out.append(row)
    return out


def _neo_rule_section(doc: Page, rows, neo_comp):
    doc.heading("The elastic rule on the neo-Hookean energy")
    doc.para(
        "The elastic rule with `model = \"neo-hookean\"`: each follower balances the compressible neo-Hookean "
        "forces of its lattice triangles (the FEM's energy, E = 1), and its fixed point, solved by Newton with load "
        "stepping, is the lattice's finite-strain equilibrium. Its tangent at F = I is the linear rule's P1 "
        "stiffness, so at small strain the two read the same material to first order in the strain."
    )
    if neo_comp is not None:
        m = neo_comp.metrics
        doc.para(
            f"On {neo_comp.case.name} (the paper's pull, nominal strain {_f(m.get('nominal_strain'))}) against "
            f"{m['fem_model']} FEM (P{m['fem_order']}, h = {m['fem_h']:g}): neck ratio (gauge width at mid-span, "
            f"deformed over reference) {_f(m.get('neck_ratio_pbd'))} for the rule against {_f(m.get('neck_ratio_fem'))} "
            f"for the FEM; lateral error {_f(m.get('error_rms_lateral'))} of the FEM's lateral displacement (RMS), "
            f"axial {_f(m.get('error_rms_axial'))} of its axial one."
        )
    else:
        doc.para(f"(The full report compares {NEO_RULE_CASE} with neo-Hookean FEM.)")
    table = neo_rule_rows(rows)
    if not table:
        doc.para("The calibration table holds no pair of elastic rows under both energies.")
        return
    shifts = [abs(r[k][2]) for r in table for k in ("nu_roller", "nu_roller_column") if math.isfinite(r[k][2])]
    doc.para(
        f"In the calibration sweep (strain {sweep.STRAIN:g}), lattice by lattice, linear → neo-Hookean (and, for "
        "the ν readings, their difference over the strain): "
        + (f"the roller readings differ by {min(shifts):.2f} to {max(shifts):.2f} times the strain (first order: "
           "halving the pull halves it), " if shifts else "")
        + "and a 30° rigid rotation of the corner leaders leaves no strain under the neo-Hookean energy "
        "(frame-indifferent), where the linear one leaves tens of percent."
    )
    def cell(key, v):
        a, b, d = v
        return f"{_f(a)} → {_f(b)}" + ("" if key == "rotation_strain_30" else f" ({_f(d)})")

    doc.table(["lattice"] + [h for _, h in NEO_READINGS],
              [[r["lattice"]] + [cell(k, r[k]) for k, _ in NEO_READINGS] for r in table], name="neo_hookean_rule")


# -------------------------------------------------------------- cases ---
CASE_COLS = (
    ("case", "case"), ("PBD state", "pbd_state"), ("sites", "n_sites"), ("error RMS", "error_rms"),
    ("error max", "error_max"), ("ν_gauge PBD", "nu_gauge_pbd"), ("ν_gauge FEM", "nu_gauge_fem"),
    ("ν_fit", "nu_fit"), ("error at ν_fit", "error_rms_at_fit"), ("lattice error", "error_rms_lattice"),
    ("model-form error", "error_rms_model"), ("PE1/W", "energy_ratio_mean"),
    ("PE1/W spread", "energy_ratio_spread"), ("fractured", "fractured"), ("PBD s", "pbd_seconds"), ("FEM s", "fem_seconds"),
)


def paper_like_figures(case, out: Path) -> list[Path]:
    """Run the case's PBD steps and draw the figures the paper shows for it
    (configurations at its saved steps, tracked sites' time series)."""
    with np.errstate(over="ignore", invalid="ignore"):
        s = solve_pbd(case, run=True, every=default_every(case.steps), save_steps=True, fixed_point=False)
    out.mkdir(parents=True, exist_ok=True)
    return write_figures(s.pbd_model, s.trajectory, out)


def _cases_section(doc: Page, comps):
    doc.heading("Every paper case against FEM")
    doc.para(
        "Each case of the catalogue (the paper's figures) compared with linear FEM (P2, the case's mesh "
        "size, ν = 0.3, plane stress). Errors are RMS / max over the follower sites divided by the largest leader "
        "displacement; the PBD state is the exact equilibrium where the rule has one (barycentre, poisson without "
        "fracture), otherwise the last step of the paper's run. Fractured bodies are not continua: their rows "
        "measure how far the broken pieces are from the intact continuum, and say so."
    )
    rows = [[_f(c.metrics.get(k)) for _, k in CASE_COLS[:1]] + [paper_figures(c.case)]
            + [_f(c.metrics.get(k)) for _, k in CASE_COLS[1:]] for c in comps]
    doc.table([CASE_COLS[0][0], "paper"] + [h for h, _ in CASE_COLS[1:]], rows, name="cases")
    for comp in comps:
        m, case = comp.metrics, comp.case
        doc.heading(case.name, 3)
        doc.para(f"{case.description} Paper: {paper_figures(case)}; saved steps of the figure: "
                 f"{', '.join(map(str, case.saved_steps)) or '–'}.")
        doc.para(
            f"Compared: {m['pbd_state']}, {m['n_sites']} followers, FEM {m['fem_model']} P{m['fem_order']} "
            f"h = {m['fem_h']:g} ({m['fem_dofs']} DOFs). Error RMS {_f(m['error_rms'])} (x {_f(m['error_rms_x'])}, "
            f"y {_f(m['error_rms_y'])}), max {_f(m['error_max'])} at ν = {m['nu']:g}; ν_fit = {_f(m['nu_fit'])}"
            f"{' (at the end of the search range)' if m.get('nu_fit_at_bound') else ''} "
            f"leaves {_f(m['error_rms_at_fit'])}, of which the lattice error (PBD against the rule's own continuum "
            f"limit) is {_f(m.get('error_rms_lattice'))} and the model-form error (that limit against elasticity at "
            f"ν_fit) {_f(m.get('error_rms_model'))}; ν_gauge PBD {_f(m['nu_gauge_pbd'])}, FEM {_f(m['nu_gauge_fem'])}; "
            f"PE1 / W = {_f(m['energy_ratio_mean'])} (spread {_f(m['energy_ratio_spread'])} over "
            f"{len(m['energy_ratio'])} load levels, {m['energy_states']} states)."
            + (f" {m['note']}." if m.get("note") else "")
        )
        d = doc.out / "cases" / case.name
        pbd_figs = sorted((d / "pbd").glob("*.png")) if (d / "pbd").is_dir() else []
        if pbd_figs:
            doc.figures(pbd_figs, f"The PBD run as the paper draws it ({paper_figures(case)}): "
                                  "configurations at the figure's steps, tracked sites over time.")
        figs = [d / n for n in ("overlay.png", "error_map.png", "nu_fit_curve.png", "lag_curve.png") if (d / n).exists()]
        doc.figures(figs, "Against FEM: PBD over the deformed mesh, the error map, the ν_fit curve, the lag of the relaxation.")


def _conclude_cases(doc: Page, comps):
    """The spread of the error over the cases, as a key conclusion."""
    ok = [c for c in comps if c.metrics.get("error_rms") is not None]
    if not ok:
        return
    lo = min(ok, key=lambda c: c.metrics["error_rms"])
    hi = max(ok, key=lambda c: c.metrics["error_rms"])
    broken = sum(bool(c.metrics.get("fractured")) for c in comps)
    nus = {c.metrics.get("nu") for c in ok}
    at = f"at ν = {nus.pop():g}" if len(nus) == 1 else "at each case's ν"
    doc.conclude(
        f"Paper cases: over {len(comps)} cases the RMS error against FEM {at} runs from "
        f"{_f(lo.metrics['error_rms'])} d ({lo.case.name}) to {_f(hi.metrics['error_rms'])} d ({hi.case.name})"
        + (f"; {broken} of them are fractured, not continua." if broken else "."),
        slug("Every paper case against FEM"),
    )


# --------------------------------------------------------- relaxation ---
def relaxation_figure(case, model, tr, x_eq, fem_u_line, path: Path) -> Path:

    ref, kind = np.asarray(model.reference), np.asarray(model.kind)
    x0, y0, x1, y1 = case.shape.bounds
    yc = 0.5 * (y0 + y1)
    line = (np.abs(ref[:, 1] - yc) < 0.26) & (kind != FRAME)
    order = np.argsort(ref[line, 0])
    fig, (a1, a2) = figure(2, 1, figsize=(9, 7.5), gridspec_kw={"height_ratios": [1.3, 1]})
    steps = list(tr.steps)
    for s in PAPER_STEPS:
        if s in steps:
            x = tr.positions[steps.index(s)]
            a1.plot(ref[line, 0][order], (x - ref)[line, 0][order], label=f"step {s}")
    a1.plot(ref[line, 0][order], (x_eq - ref)[line, 0][order], "k--", label="exact equilibrium")
    if fem_u_line is not None:
        a1.plot(ref[line, 0][order], fem_u_line[order], ":", color="tab:red", label="FEM, nu = 0.3")
    a1.set_xlabel("reference x on the centre line (lattice units)")
    a1.set_ylabel("u_x (lattice units)")
    legend_outside(a1)
    a1.set_title(f"{case.name}: u_x along the centre line y = {yc:g}", fontsize=9)
    for s, c in zip(PAPER_STEPS, ("tab:blue", "tab:orange")):
        if s in steps:
            x = tr.positions[steps.index(s)]
            m = kind != FRAME
            a2.scatter(x[m, 0], x[m, 1], s=0.5, c=c, label=f"step {s}")
    a2.scatter(x_eq[kind != FRAME, 0], x_eq[kind != FRAME, 1], s=0.5, c="k", label="exact equilibrium")
    a2.set_aspect(4.0)
    legend_outside(a2, markerscale=8)
    coordinate_labels(a2, "deformed")
    a2.set_title("configurations (leaders and followers; y stretched 4x)")
    return save_figure(fig, path)


def _relaxation_section(doc: Page, comp, model, x_eq, tr, quick: bool):
    case = comp.case
    doc.heading(RELAXATION_HEADING)
    ref, kind = np.asarray(model.reference), np.asarray(model.kind)
    fem_u = comp.u_fem
    rows = symmetry_table(case, model, tr, x_eq, fem_u, PAPER_STEPS)
    rate = decay_rate(tr.steps[tr.steps > case.loading_steps], distance_to_fixed_point(case, model, tr, x_eq)[tr.steps > case.loading_steps])
    doc.table(
        ("state", "RMS distance from the fixed point / d", "max distance / d", "left-right asymmetry / d",
         "up-down asymmetry / d", "RMS error vs FEM (ν = 0.3) / d"),
        [[r.label, _f(r.distance_rms), _f(r.distance_max), _f(r.asymmetry_lr), _f(r.asymmetry_ud), _f(r.error_fem_rms)]
         for r in rows],
    )
    by = {r.label: r for r in rows}
    eq = by["exact equilibrium"]
    text = []
    for s in (f"step {p}" for p in PAPER_STEPS):
        if s in by:
            r = by[s]
            text.append(
                f"At {s} the followers are still {_f(r.distance_rms)} d (RMS; max {_f(r.distance_max)} d) from the fixed "
                f"point, and the left-right asymmetry is {_f(r.asymmetry_lr)} d against {_f(eq.asymmetry_lr)} d at the "
                f"fixed point."
            )
    if math.isfinite(rate) and rate > 0:
        d10 = by.get(f"step {PAPER_STEPS[-1]}")
        more = (math.log(d10.distance_rms / 1e-3) / rate) if d10 and d10.distance_rms > 1e-3 else float("nan")
        text.append(
            f"The distance decays as exp(−t/τ) with τ ≈ {1 / rate:.3g} steps (fit over the late relaxation), so "
            + (f"reaching 1e-3 d from step {_spaced(PAPER_STEPS[-1])} would take about {more:.3g} more steps." if math.isfinite(more) else
               "the run has reached 1e-3 d.")
        )
    late = [by[s] for s in (f"step {p}" for p in PAPER_STEPS) if s in by]
    if late and all(r.asymmetry_lr > 10 * max(eq.asymmetry_lr, 1e-12) for r in late):
        text.append(
            f"So the asymmetric final shape is the unfinished relaxation: the saved steps are "
            f"{min(r.asymmetry_lr for r in late) / max(eq.asymmetry_lr, 1e-300):.3g} times or more as asymmetric as "
            f"the fixed point, which is symmetric up to the lattice's own offset (left-right {_f(eq.asymmetry_lr)} d, "
            f"up-down {_f(eq.asymmetry_ud)} d). The Jacobi step moves the grip's motion one layer per step and damps "
            "the longest modes of the long specimen slowly."
        )
    elif late:
        text.append(
            f"The saved steps are no more than ten times as asymmetric as the fixed point (left-right "
            f"{_f(eq.asymmetry_lr)} d): the asymmetry is not the unfinished relaxation alone."
        )
    doc.para(" ".join(text))
    fol = kind == FOLLOWER
    fem_line = None
    yc = 0.5 * (case.shape.bounds[1] + case.shape.bounds[3])
    sel = (np.abs(ref[:, 1] - yc) < 0.26) & (kind != FRAME)
    if fol.any():
        full = np.full(len(ref), np.nan)
        full[fol] = fem_u[:, 0]
        fem_line = full[sel]
    doc.figures([relaxation_figure(case, model, tr, x_eq, fem_line, doc.out / "figures" / "relaxation.png")],
                f"Centre-line u_x and configurations: steps {' and '.join(map(str, PAPER_STEPS))} of the relaxation against the "
                "exact fixed point.")
    return rows, rate


# --------------------------------------------------------------- cost ---
def cost_figure(relax_steps, relax_dist, sec_per_step, eq_seconds, fem, path: Path) -> Path:

    fig, ax = figure(figsize=(8, 4.5))
    m = relax_steps > 0
    ax.loglog(relax_steps[m] * sec_per_step, np.maximum(relax_dist[m], 1e-16), "-", label="PBD relaxation (distance to its fixed point)")
    ax.axvline(eq_seconds, color="k", ls="--", lw=0.8, label=f"PBD exact equilibrium ({eq_seconds:.3g} s)")
    for o, mk in ((1, "o"), (2, "s")):
        s = fem.order == o
        ax.loglog(fem.seconds[s], np.maximum(fem.error_rms[s], 1e-16), mk + "-", label=f"FEM P{o} (error vs P2 h = {fem.reference_h:g})")
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("RMS error / d against the method's converged answer")
    legend_outside(ax, where="below", ncol=2)
    ax.set_title("cost at equal accuracy, astm_square")
    return save_figure(fig, path)


def _cost_section(doc: Page, comp, model, x_eq, tr, eq_seconds, quick: bool):
    case = comp.case
    doc.heading("Cost of PBD against FEM at equal accuracy")
    dist = distance_to_fixed_point(case, model, tr, x_eq)
    steps = np.asarray(tr.steps)
    sec_per_step = float(tr.seconds) / max(int(steps[-1]), 1)
    runs = ((1, 4.0), (2, 4.0), (2, 2.0)) if quick else ((1, 4.0), (1, 2.0), (1, 1.0), (2, 8.0), (2, 4.0), (2, 2.0), (2, 1.0))
    fem = fem_cost(case, comp.sites.points, nu=comp.case.fem.nu, runs=runs, reference_h=1.0 if quick else 0.5)


    relax = RelaxationCost(steps, dist, sec_per_step, eq_seconds)
    tols = sorted({1e-1, 1e-2, 1e-3, float(f"{comp.metrics['error_rms_at_fit']:.2g}")}, reverse=True)
    table = cost_table(relax, fem, tols)
    doc.para(
        "Each method against its own converged answer on astm_square: PBD relaxation (the paper's algorithm, "
        f"{sec_per_step * 1e3:.3g} ms per step, {len(comp.reference)} sites) by its RMS distance from the exact fixed "
        f"point; FEM by its RMS distance, at the same follower sites, from P2 on h = {fem.reference_h:g}. One tolerance is "
        f"the error left between the two models at ν_fit ({comp.metrics['error_rms_at_fit']:.2g}): below it, more "
        "accuracy on either side is not visible in the comparison. FEM times are cold runs (meshing, assembly, "
        "factorisation, solve, evaluation at the sites)."
    )
    doc.table(("tolerance / d", "PBD relaxation steps", "PBD relaxation s", "PBD exact equilibrium s", "cheapest FEM", "FEM s"),
              [[_f(r["tolerance"]), _f(r["pbd_relaxation_steps"]), _f(r["pbd_relaxation_seconds"]),
                _f(r["pbd_equilibrium_seconds"]), r["fem_run"], _f(r["fem_seconds"])] for r in table])
    doc.table(("FEM run", "DOFs", "seconds", "error vs reference / d"),
              [[f"P{o} h = {h:g}", int(n), _f(s), _f(e)] for o, h, n, s, e in zip(fem.order, fem.h, fem.dofs, fem.seconds, fem.error_rms)])
    sent = []
    for r in table:
        ps, fs, es = r["pbd_relaxation_seconds"], r["fem_seconds"], r["pbd_equilibrium_seconds"]
        if math.isfinite(ps) and math.isfinite(fs):
            sent.append(f"to {r['tolerance']:.2g} d: PBD relaxation {ps:.3g} s vs FEM {fs:.3g} s ({r['fem_run']}), "
                        f"ratio {ps / fs:.3g}; PBD exact equilibrium {es:.3g} s")
        elif math.isfinite(fs):
            sent.append(f"to {r['tolerance']:.2g} d: PBD relaxation did not get there in {int(steps[-1])} steps; "
                        f"FEM {fs:.3g} s ({r['fem_run']}); PBD exact equilibrium {es:.3g} s")
        elif math.isfinite(ps):
            sent.append(f"to {r['tolerance']:.2g} d: PBD relaxation {ps:.3g} s; no FEM run of the list got there")
    doc.bullets(sent)
    doc.figures([cost_figure(steps, dist, sec_per_step, eq_seconds, fem, doc.out / "figures" / "cost.png")],
                "Error against the method's own converged answer, against wall time.")
    _steps_section(doc, quick)
    return table, fem


def _steps_section(doc: Page, quick: bool):
    """Steps to within `STEP_TOL` of the fixed point, Jacobi against Chebyshev."""
    budgets = {"jacobi": QUICK_RELAX_STEPS if quick else STEP_BUDGETS["jacobi"], "chebyshev": None}
    res = relaxation_step_table([get_case(n) for n in STEP_CASES], STEP_TOL, budgets)
    doc.heading("Steps to the fixed point: Jacobi against Chebyshev", 3)
    doc.para(
        f"Steps from the reference state (loading included) until the followers are within {STEP_TOL:g} of the pull "
        "(RMS) of the exact fixed point, measured at every step, under the paper's Jacobi steps (up to "
        f"{_spaced(budgets['jacobi'])} steps) and under their Chebyshev semi-iteration once the leaders stop (up to "
        "the case's own steps, the paper's budget). A run that does not arrive is extrapolated on the slowest mode "
        "from the distance it left: an upper estimate."
    )
    doc.table(("case", "method", "steps to the tolerance", "how", "steps run", "wall s"),
              [[r.case, r.method, str(int(r.steps)) if r.measured else f"{r.steps:.3g}",
                "measured" if r.measured else "extrapolated", r.run_steps, _f(r.seconds)]
               for r in res], name="relaxation_steps")


# ------------------------------------------------------------- report ---
def load_calibration(calibration_dir) -> tuple[list[dict], str]:
    """The rows of ``calibration_dir/calibration.csv`` and a sentence saying where they came from."""
    p = Path(calibration_dir) / "calibration.csv"
    if not p.is_file():
        raise ValueError(f"no calibration table at {p}; accepted: a directory written by `pbd-vs-fem calibrate`")
    rows = calibration_table.read_rows(p)
    if not rows:
        raise ValueError(f"the calibration table {p} has no rows; accepted: a table written by `pbd-vs-fem calibrate`")
    return rows, f"Calibration table read from {p} ({len(rows)} rows)."


def report(out, *, quick: bool = False, calibration_dir=None, cases=None, jobs: Optional[int] = None,
           progress: bool = True) -> ReportResult:
    """Write report.html and report.md to `out`.

    Parameters
    ----------
    quick : a small report (tiny sweep, three cases, shorter relaxation,
        coarser refinement references, no neo-Hookean comparison, figures as
        PNG without the PDF copies)
    calibration_dir : reuse the calibration.csv in this directory instead of
        running the sweep
    cases : the cases to compare: catalogue names or `Case` objects
        (default: the whole catalogue, or `QUICK_CASES`)
    jobs : worker processes of the sweep
    """
    final = check_output_target(out)
    with output_directory(final, keep=("calibration/calibration.csv",)) as tmp:  # the sweep resumes
        # the quick report is a preview: its figures come as PNG only
        with raster_only() if quick else contextlib.nullcontext():
            res = _report(tmp, quick=quick, calibration_dir=calibration_dir, cases=cases, jobs=jobs, progress=progress)
    return ReportResult(final / res.html_path.name, final / res.md_path.name, res.n_cases, res.seconds)


def _report(out: Path, *, quick, calibration_dir, cases, jobs, progress) -> ReportResult:
    t0 = time.perf_counter()
    out = Path(out)
    if calibration_dir is not None:
        rows, source = load_calibration(calibration_dir)
    else:
        res = cal.calibrate(out / "calibration", quick=quick, jobs=jobs, progress=progress)
        rows = list(res.rows)
        source = (f"Calibration sweep{' (quick)' if quick else ''}: {len(rows)} rows written to "
                  f"{res.csv_path.relative_to(out)}.")
    names = list(cases) if cases is not None else (list(QUICK_CASES) if quick else list(CASES))
    case_objs = [n if isinstance(n, Case) else get_case(n) for n in names]
    comps = []
    it = case_objs
    if progress:
        it = tqdm(case_objs, desc="cases", unit="case")
    for case in it:
        comp = compare_case(case)
        write_comparison(comp, out / "cases" / case.name)
        paper_like_figures(case, out / "cases" / case.name / "pbd")
        comps.append(comp)

    doc = Page(out)
    doc.heading("PBD against FEM: report" + (" (quick)" if quick else ""), 1)
    astm = next((c for c in comps if c.case.name == ASTM_CASE), None)
    if astm is None:
        astm = compare_case(get_case(ASTM_CASE))
    am = astm.metrics
    main = doc.heading(f"Main case: {ASTM_CASE}")
    main_text = (
        f"Main case {ASTM_CASE}: exact PBD equilibrium against linear FEM (P{am['fem_order']}, h = {am['fem_h']:g}, "
        f"ν = {am['nu']:g}): error RMS {_f(am['error_rms'])} d, max {_f(am['error_max'])} d; ν_gauge PBD "
        f"{_f(am['nu_gauge_pbd'])} vs FEM {_f(am['nu_gauge_fem'])}; ν_fit {_f(am['nu_fit'])} leaves "
        f"{_f(am['error_rms_at_fit'])} d; PE1 / W = {_f(am['energy_ratio_mean'])}."
    )
    doc.para(main_text)
    doc.conclude(main_text, main)
    _calibration_section(doc, rows, source)
    for sentence in patterns(rows)[:2]:
        doc.conclude(f"Calibration: {sentence}", slug("Calibration: lattice and rule as a continuum"))
    _cases_section(doc, comps)
    _conclude_cases(doc, comps)
    _neo_rule_section(doc, rows, next((c for c in comps if c.case.name == NEO_RULE_CASE), None))
    reproduction_command.report_section(doc, out, quick=quick, progress=progress)
    if not quick:
        nh = compare_case(astm.case.with_fem(model="neo-hookean"))
        write_comparison(nh, out / "cases" / f"{astm.case.name}_neo-hookean")
        _models_section(doc, astm, nh)

    case = astm.case
    steps = QUICK_RELAX_STEPS if quick else RELAX_STEPS
    model, x_eq, eq_seconds, tr = relaxation_run(case, steps=steps, every=50 if quick else 500, extra=PAPER_STEPS)
    relax_rows, _ = _relaxation_section(doc, astm, model, x_eq, tr, quick)
    late = [r for r in relax_rows if r.label.startswith("step ")]
    if late:
        r = late[-1]
        doc.conclude(f"Relaxation: at {r.label} of the paper's run the followers are still {_f(r.distance_rms)} d "
                     f"(RMS) from the exact fixed point, which the direct solve reaches in {eq_seconds:.3g} s.",
                     slug(RELAXATION_HEADING))
    cost_rows, _ = _cost_section(doc, astm, model, x_eq, tr, eq_seconds, quick)
    for r in cost_rows[:1]:
        ps, fs = r["pbd_relaxation_seconds"], r["fem_seconds"]
        doc.conclude(f"Cost: to {r['tolerance']:.2g} d, PBD relaxation "
                     + (f"{ps:.3g} s" if math.isfinite(ps) else "does not get there")
                     + f", FEM {fs:.3g} s ({r['fem_run']}), PBD exact equilibrium {r['pbd_equilibrium_seconds']:.3g} s.",
                     slug("Cost of PBD against FEM at equal accuracy"))
    refinement.report_section(doc, out, quick)

    seconds = time.perf_counter() - t0
    doc.intro.append(
        f"This report took {seconds:.0f} s to build ({len(comps)} cases{', quick settings' if quick else ''}"
        f"{', calibration table reused' if calibration_dir is not None else ', calibration sweep included'}). "
        "Figures link to their full-resolution PNG" + ("" if quick else "; a PDF of each lies beside it")
        + ". Long tables are collapsed, with their full CSV linked."
    )
    html_path = write_text(out / "report.html", doc.html("PBD against FEM"))
    md_path = write_text(out / "report.md", doc.markdown())
    return ReportResult(html_path, md_path, len(comps), seconds)


def report_cli(out, *, quick=False, calibration_dir=None, cases=None, progress: bool = True) -> str:
    """`pbd-vs-fem report`: write the report (progress bars where `progress`), return a one-line summary."""
    res = report(out, quick=quick, calibration_dir=calibration_dir, cases=cases, progress=progress)
    return f"report: {res.n_cases} cases in {res.seconds:.1f} s; wrote {res.html_path} and {res.md_path}"
