"""The files of one comparison: metrics.json, the short table (text,
Markdown, CSV) and the figures, and `pbd-vs-fem compare` itself."""

from __future__ import annotations

import csv
import io
import math
import time
from pathlib import Path

import numpy as np

from ...case import Case
from ...figures import saved_files
from ...io import check_output_target, output_directory, write_json, write_text
from ..measures import engines
from ..studies.compare import Comparison, compare_case
from . import figure_data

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
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["quantity", "key", "value"])
    for label, key in TABLE_ROWS:
        v = metrics.get(key)
        w.writerow([label, key, "" if v is None else v])
    return buf.getvalue()


def write_comparison(comp: Comparison, out, figures: bool = True, painters=None, sent=()) -> list[Path]:
    """Write metrics.json, comparison.csv, comparison.md and the figures to
    `out`. With `painters` (`pbd_vs_fem.fast.painters.Painters`) the figures are
    theirs: those in `sent` were submitted already, the rest are submitted
    here, and all are waited for before this returns."""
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
        for name, *_ in figure_data.FIGURES:
            if figure_data.has_figure(comp, name):
                files += saved_files(out / name)
    return files


def compare_case_cli(case: Case, out, say=None, allow_inversion: bool = False, painters=None) -> str:
    """`pbd-vs-fem compare`: compare, write the files (a whole directory,
    `io.output_directory`), return the short table. A Poisson K at or beyond
    the case's inversion bound is refused unless `allow_inversion` (then the
    text ends with a note saying so).

    With `painters` (`pbd_vs_fem.fast.painters.start()`, which the command line
    calls before it loads the case) the figures are drawn by the painter's
    processes, each as soon as `compare_case` has what it shows (its
    ``ready``): the same files (tested). Without, they are drawn here
    after the comparison."""
    try:
        check_output_target(out)  # before minutes of work, not after
        folds = engines.pbd_poisson_k_beyond_bound(case, allow=allow_inversion)
        t0 = time.perf_counter()
        with output_directory(out) as tmp:
            sent: list[str] = []
            latest = []  # the last partial state handed out: an interrupt keeps its metrics

            def ready(state, names):
                latest[:] = [state]
                if painters is not None:
                    sent.extend(figure_data.submit(painters, state, tmp, names))

            try:
                comp = compare_case(case, say=say, ready=ready)
            except KeyboardInterrupt:
                if latest:  # the numbers measured so far, marked partial by `io.output_directory`
                    write_json(tmp / "metrics.json", latest[0].metrics)
                raise
            files = write_comparison(comp, tmp, painters=painters, sent=sent)
    except BaseException:
        if painters is not None:
            painters.cancel()
        raise
    text = table_text(comp.metrics)
    text += f"\nwall time {time.perf_counter() - t0:.1f} s; wrote {len(files)} files to {out}"
    return text + (f"\nnote: {folds}" if folds is not None else "")
