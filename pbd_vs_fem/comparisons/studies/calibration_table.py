"""The calibration table: its columns, calibration.csv written and read
back, and the Markdown summary (see `calibration`)."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Iterable, Optional

from ... import rule_kinds
from ...pbd import rules
from ..measures.patterns import patterns_markdown
from .sweep import BAND, FIT_FRACTION, LOADS, STRAIN, Specimen

#: The rule's bulk constants (stencil.bulk_tensor), the same for every load of a configuration.
BULK_COLUMNS = ("C11", "C22", "C12", "C66", "C16", "C26", "nu_bulk", "elastic_distance", "anisotropy_bulk",
                "bulk_flags")
#: PE1's stiffness under affine strain (stencil.pseudo_energy_stiffness): not the rule's operator.
PSEUDO_COLUMNS = ("pseudo_energy_C11", "pseudo_energy_C22", "pseudo_energy_C12", "pseudo_energy_C66")
#: Roller-grip tension (PBD equilibrium, ν_gauge): along x (0°) and y (90°) at spacing a; at a/2 and
#: the first-order extrapolation a -> 0; on the specimen twice as large; at a/2 with K/4 (K ∝ a²); on
#: single-column ends at a and a/2 (`roller.column_ends`: where the elastic rule reads its ν).
ROLLER_COLUMNS = ("nu_roller", "nu_roller_90", "nu_roller_half", "nu_roller_extrapolated", "nu_roller_2L",
                  "nu_roller_half_K_a2", "nu_roller_column", "nu_roller_column_half")
#: Roller-grip tension at 30 and 45 degrees to the lattice (the lattice turned, `ROLLER_ANGLES`), and every
#: angle at a/2; why a roller or rotation column is empty ("ok" if none is); the strain a rigid rotation of
#: the leaders leaves (`rotation_columns`); ν_fit of tension x at a/2 and its first-order extrapolation.
ANGLE_COLUMNS = ("nu_roller_30", "nu_roller_45", "nu_roller_90_half", "nu_roller_30_half", "nu_roller_45_half",
                 "roller_status", "rotation_strain_small", "rotation_strain_30", "rotation_strain_small_fem",
                 "rotation_strain_30_fem", "nu_fit_half", "nu_fit_extrapolated", "nu_fit_half_status")
COLUMNS = (
    "lattice", "neighbourhood", "k", "second_shell", "rule", "K", "model", "load", "a", "specimen",
    "n_sites", "pbd_state", "stopping", "nu_gauge_pbd", "nu_gauge_fem_at_fit", "nu_fit", "nu_fit_sigma", "fit_status",
    "error_rms_at_fit", "error_rms_lattice", "error_rms_model",
    "error_rms_nu0", "error_rms_nu03", "energy_scale", "anisotropy_nu", "anisotropy_energy",
) + BULK_COLUMNS + PSEUDO_COLUMNS + ROLLER_COLUMNS + ANGLE_COLUMNS + ("status", "seconds")
KEY = ("lattice", "neighbourhood", "rule", "K", "model", "a", "specimen")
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


_TEXT = {"lattice", "neighbourhood", "rule", "model", "load", "specimen", "pbd_state", "stopping", "fit_status",
         "bulk_flags", "status", "roller_status", "nu_fit_half_status"}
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
    return (r["lattice"], r["neighbourhood"], r["rule"], f"{float(r['K']):g}", r.get("model") or "", f"{float(r['a']):g}",
            r["specimen"])


def ordered_rows(rows: list[dict], configs, specimen) -> list[dict]:
    """`rows` in the order of `configs`, each configuration's loads in `LOADS` order."""
    rank = {c.key(specimen): i for i, c in enumerate(configs)}
    return sorted(rows, key=lambda r: (rank.get(row_key(r), len(rank)), LOADS.index(r["load"]) if r["load"] in LOADS else 9))


def finite_strain_row(row: dict) -> bool:
    """Whether the row's rule is the elastic rule on a finite-strain energy
    (its `model` column, asked of the registry; blank: not an elastic row,
    or a table written before the column)."""
    energy = rule_kinds.ELASTIC_MODELS.get(row.get("model") or "")
    return energy is not None and energy.finite_strain


def _reads_K(row: dict) -> bool:
    """Whether the row's rule reads K (the others' K column is left blank)."""
    return "K" in rules.lookup(row["rule"]).params


def _fmt(v, digits=3) -> str:
    if isinstance(v, float):
        if not math.isfinite(v):
            return "–"
        v = v + 0.0  # no "-0"
        return f"{v:.{digits}g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
    return str(v)


#: The per-load table (clamped grips): (column, heading).
LOAD_TABLE = (("lattice", "lattice"), ("neighbourhood", "neighbours"), ("k", "k"), ("rule", "rule"), ("K", "K"),
              ("model", "energy"), ("load", "load (clamped)"), ("nu_gauge_pbd", "ν_gauge"), ("nu_fit", "ν_fit"), ("nu_fit_sigma", "σ(ν_fit)"),
              ("fit_status", "fit"), ("error_rms_at_fit", "error at ν_fit"), ("error_rms_lattice", "lattice error"),
              ("error_rms_model", "model-form error"), ("energy_scale", "PE1 / W"), ("stopping", "PBD state and stopping"),
              ("status", "status"))
#: The per-configuration table: the rule's bulk operator, PE1's stiffness, roller-grip ν.
CONFIG_TABLE = (("lattice", "lattice"), ("neighbourhood", "neighbours"), ("rule", "rule"), ("K", "K"),
                ("model", "energy"), ("C11", "C11"), ("C22", "C22"), ("C12", "C12"), ("C66", "C66"), ("C16", "C16"), ("C26", "C26"),
                ("nu_bulk", "ν_bulk"), ("elastic_distance", "elastic distance"), ("bulk_flags", "flags"),
                ("pseudo_energy_C11", "PE1 C11"), ("pseudo_energy_C12", "PE1 C12"), ("pseudo_energy_C66", "PE1 C66"),
                ("nu_roller", "ν_roller 0°"), ("nu_roller_30", "ν_roller 30°"), ("nu_roller_45", "ν_roller 45°"),
                ("nu_roller_90", "ν_roller 90°"), ("nu_roller_half", "ν_roller a/2"),
                ("nu_roller_extrapolated", "ν_roller a→0"), ("nu_roller_30_half", "ν_roller 30° a/2"),
                ("nu_roller_45_half", "ν_roller 45° a/2"), ("nu_roller_90_half", "ν_roller 90° a/2"),
                ("nu_roller_2L", "ν_roller 2L"), ("nu_roller_half_K_a2", "ν_roller a/2, K/4"),
                ("nu_roller_column", "ν_roller column ends"), ("nu_roller_column_half", "ν_roller column ends a/2"),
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
        lines.append("| " + " | ".join(_fmt(r.get(c)) if c != "K" or _reads_K(r) else ""
                                       for c, _ in CONFIG_TABLE) + " |")
    return "\n".join(lines) + "\n"


def table_markdown(rows: list[dict]) -> str:
    """The per-load calibration table as Markdown."""
    cols = tuple(c for c, _ in LOAD_TABLE)
    head = tuple(h for _, h in LOAD_TABLE)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(c)) if c != "K" or _reads_K(r) else "" for c in cols) + " |")
    return "\n".join(lines) + "\n"


def calibration_markdown(rows: list[dict], specimen: Specimen, seconds: Optional[float] = None) -> str:
    head = (
        f"# Calibration: lattice x neighbourhood x rule x load\n\n"
        f"Specimen: {specimen.width:g} x {specimen.height:g} lattice units, leader bands {BAND:g} deep, "
        f"strain {STRAIN:g}; gauge section the central half in x and y; FEM linear P{specimen.order}, "
        f"h = {specimen.h:g}, plane stress, clamped on the outermost leader columns. Errors are RMS over "
        f"the followers divided by the imposed displacement; PE1 / W is total PE1 over the FEM strain energy "
        f"at E = 1 and ν_fit (a ratio of quadratic forms, not a modulus). ν_fit and ν_gauge are measured "
        f"under clamped grips, which prescribe u_y = 0; ν_roller under roller grips (the pulled component "
        f"only, one corner row pinned) at 0, 30, 45 and 90 degrees to the lattice (the lattice turned), at a and "
        f"a/2, and on single-column ends (the pulled component prescribed on the end column only: a band of "
        f"several columns is a strain-free block, under which even the elastic rule, a material, reads less "
        f"than its ν), with roller status naming each empty roller column and why; the rotation strains are the largest "
        f"strain a rigid rotation of four corner leaders leaves (PBD bonds, FEM strain components). C is the stencil's nearest elastic operator (max(C11, C22) = 1), "
        f"PE1 C the pseudo-energy stiffness of affine strains; σ(ν_fit) the least-squares standard error "
        f"from the curvature of the error at ν_fit (a lower bound); fit 'no isotropic continuum fits' "
        f"where the error left exceeds {FIT_FRACTION:g} of the pull. The elastic rule runs on two energies (column "
        f"energy: linear, and neo-Hookean, whose stencil columns are its small-strain tangent's); the stopping "
        f"column says how the compared PBD state was reached (the exact fixed point, or the relaxation and the "
        f"stopping measure it met or not).\n\n"
    )
    if seconds is not None:
        head += f"{len(rows)} rows, {seconds:.0f} s.\n\n"
    return (head + "## Patterns\n\n" + patterns_markdown(rows) + "\n## The rule as a material\n\n"
            + config_table_markdown(rows) + "\n## Per load (clamped grips)\n\n" + table_markdown(rows))
