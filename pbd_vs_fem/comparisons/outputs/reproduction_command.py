"""`pbd-vs-fem reproduce` and the reproduction's place in the report and
the published numbers: the study run, its files written, its summary said."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Optional

from ..studies.reproduction import CLAIMS, QUICK_REPORT_CASES, Reproduction, parse_reading, reproduce
from .reproduction_figures import thumbnail
from .reproduction_page import clock, summary_lines, write_reproduction

__all__ = ["parse_reading", "readme_number_specs", "report_section", "reproduce_cli", "reproduce_to"]


def reproduce_to(out, *, thumbnails: bool = True, **kw) -> Reproduction:
    """`reproduce` (keywords as it takes them) with its files written to
    `out`: reproduction.csv, .md, .html and, with `thumbnails`, the
    matrix's images under out/thumbs."""
    try:
        res = reproduce(figure=thumbnail if thumbnails else None,
                        figure_dir=Path(out) / "thumbs" if thumbnails else None, **kw)
    except KeyboardInterrupt as err:  # the readings that finished are written (the directory is marked partial)
        if getattr(err, "partial", None) is not None:
            write_reproduction(err.partial, out)
        raise
    write_reproduction(res, out)
    return res


def reproduce_cli(out, *, quick: bool = False, readings=None, jobs: Optional[int] = None,
                  scheduler: Optional[str] = None, progress: bool = True) -> str:
    """`pbd-vs-fem reproduce`: run, write (progress bars where `progress`), and return a summary."""
    res = reproduce_to(out, quick=quick, readings=readings, jobs=jobs, scheduler=scheduler, progress=progress)
    lines = [f"reproduce: {len(res.cases)} cases × {len(res.readings)} readings, {res.n_runs} runs, "
             f"{clock(res)}; best reading: {res.best_reading()}"]
    lines += ["  " + s for s in summary_lines(res)]
    for r in res.pair:
        lines.append(f"  ASTM pair, {r.variant}: dog-bone r@2500 {r.r_dog:.3g} (change to 10150 {100 * r.change:.3g} %), "
                     f"rectangle r@2500 {r.r_rect:.3g}")
    lines.append(f"  wrote {Path(out) / 'reproduction.csv'}, .md and .html")
    return "\n".join(lines)


def report_section(doc, out: Path, *, quick: bool = False, progress: bool = True) -> Reproduction:
    """The report's reproduction section: counts per reading, the verdict
    matrix and the claims no reading reproduces (files under out/reproduction)."""
    if quick:  # the quick report: one fracture case, two readings
        res = reproduce_to(Path(out) / "reproduction", cases=QUICK_REPORT_CASES, readings=("default", "frame static"),
                           progress=progress, pair_study=False)
    else:
        res = reproduce_to(Path(out) / "reproduction", progress=progress)
    doc.heading("Reproducing the paper's figures")
    doc.para(f"Each claim of the paper as a measure and a condition, under {len(res.readings)} readings of the "
             f"paper's tool ({res.n_runs} runs, {res.seconds:.0f} s); best reading: {res.best_reading()}. "
             "Full matrix with thumbnails: reproduction/reproduction.html.")
    doc.bullets(summary_lines(res))
    rnames = [r for r, _ in res.readings]
    doc.table(["case"] + rnames, [[n] + [res.cell(n, r) for r in rnames] for n in res.cases if n in CLAIMS])
    nev = res.never_reproduced()
    doc.para("Claims no reading reproduces, each with why (underspecified, does not hold, not tried): "
             + ("; ".join(f"{n} ({cl.figure}) “{cl.quote}” ({cl.why_not[0] if cl.why_not else 'unclassified'})"
                          for n, cl in nev) or "none") + ".")
    return res


def readme_number_specs(res: Optional[Reproduction] = None, progress: bool = True) -> dict:
    """The README's reproduction numbers as {key: (value, format, condition)}
    (the numbers file makes each an entry): claim counts of the default and
    the best reading, the claims no reading reproduces, the ASTM pair's r
    values, and the wall and CPU time of the whole command (run here, into
    a temporary directory, unless `res` is given)."""
    if res is None:
        with tempfile.TemporaryDirectory() as tmp:
            res = reproduce_to(tmp, progress=progress)
    n = len({(v.case, v.claim) for v in res.verdicts})
    c = f"`pbd-vs-fem reproduce`, {len(res.cases)} catalogue cases, {n} claims"
    d, best = res.counts("default"), res.best_reading()
    b = res.counts(best)
    out = {
        "repro.claims": (n, "int", c + ": claims the paper makes about its figures, as measures and conditions"),
        "repro.readings": (len(res.readings), "int", c + ": reading sets tried (the default included)"),
        "repro.default_reproduced": (d["reproduced"], "int", c + ": claims reproduced under the default reading"),
        "repro.default_partly": (d["partly"], "int", c + ": claims partly reproduced under the default reading "
                                 "(a condition about the figure holds, not all)"),
        "repro.default_not": (d["not"], "int", c + ": claims not reproduced under the default reading"),
        "repro.default_premise_failed": (d["premise failed"], "int", c + ": claims whose premise (a crack) never "
                                         "happened under the default reading"),
        "repro.default_by_construction": (d["by construction"], "int", c + ": claims true by construction of the "
                                          "model (not evidence), counted apart, under the default reading"),
        "repro.best_reproduced": (b["reproduced"], "int", c + f": claims reproduced under the best reading ({best})"),
        "repro.never": (len(res.never_reproduced()), "int", c + ": claims no reading tried reproduces"),
    }
    when = (f"with the ASTM pair search and thumbnails, on all cores of a {os.cpu_count()}-core machine "
            f"(load average {os.getloadavg()[0]:.1f} at the end, its own workers included)")
    out["repro.wall_seconds"] = (res.seconds, "int", c + ": wall time of the whole command " + when)
    out["repro.cpu_seconds"] = (res.cpu_seconds, "int", c + ": CPU time of the whole command, its worker processes "
                                "included, " + when)
    rows = {r.variant: r for r in res.pair}
    p = "ASTM pair, Jacobi from the reference, r = u_x(centre) / (pull / 2)"
    if "paper (default reading)" in rows and "frame static" in rows:
        r0, rs = rows["paper (default reading)"], rows["frame static"]
        out.update({
            "pair.r_dog": (r0.r_dog, "sig:3", p + ": astm_square at step 2500, default reading"),
            "pair.r_rect": (r0.r_rect, "sig:3", p + ": astm_square_rectangle at step 2500, default reading"),
            "pair.r_dog_late": (r0.r_dog_late, "sig:3", p + ": astm_square at step 10 150 (10 000 relaxation steps)"),
            "pair.static_r_dog": (rs.r_dog, "sci:1", p + ": astm_square at step 2500, frame static"),
            "pair.static_change_pct": (rs.change, "pct:2", p + ": astm_square, frame static: |r(10 150) - r(2500)| / r(2500)"),
            "pair.static_r_rect": (rs.r_rect, "sci:1", p + ": astm_square_rectangle at step 2500, frame static"),
        })
    return out
