"""What `reproduce` found, written: reproduction.csv (one row per
condition of each claim and reading), reproduction.md and
reproduction.html (counts, the verdict matrix, the conditions one by one,
the claims no reading reproduces, the ASTM pair)."""

from __future__ import annotations

import csv
import html
import math
from io import StringIO
from pathlib import Path
from typing import Optional

from ...io import write_text
from ..studies.reproduction import CLAIMS, NOT_ENCODED, SENSITIVITY, VARIANTS, WHY_NOT, Cond, Reproduction, Verdict

#: Columns of reproduction.csv, in order: one row per condition of a claim
#: under a reading, the claim's verdict beside it.
CSV_COLUMNS = ("case", "reading", "figure", "claim", "measure", "value", "verdict", "condition", "holds", "premise",
               "unstated")
SENSITIVITY_HEAD = ("case", "figure", "condition", "value", "verdict") + tuple(
    f"threshold {100 * (f - 1):+.0f} %" for f in SENSITIVITY) + ("robust",)


def _mark(cond: Cond, holds: bool) -> str:
    """✓ or ✗, with "premise" for a condition that only sets the claim up."""
    return ("✓" if holds else "✗") + (" (premise)" if cond.premise else "")


def _cells_of(v: Verdict) -> str:
    return "; ".join(f"{c.text()}: {_num(x)} {_mark(c, h)}" for c, x, h in zip(v.claim.conditions, v.values, v.holds))


def _num(x) -> str:
    """A value as the tables show it: n/a where not finite, integers plainly, else 3 significant figures."""
    if not math.isfinite(x):
        return "n/a"
    if x == int(x) and abs(x) < 1e6:
        return str(int(x))
    return f"{x:.3g}"



def csv_rows(res: Reproduction) -> list[tuple]:
    """Rows of reproduction.csv (`CSV_COLUMNS`), one per condition of each
    claim and reading."""
    rows = []
    by_reading = _verdicts_by_reading(res)
    varied = _variants_by_claim(res)
    for v in res.verdicts:
        alts = dict(v.sensitivity())
        claim_level = [words_text(v), readings_text(v, by_reading[(v.case, v.claim)])]
        if v.reading == "default":
            claim_level.append(variants_text(varied.get((v.case, v.claim), ())))
        if v.claim.left_open:
            claim_level.append("not varied yet: " + ", ".join(v.claim.left_open))
        for i, (c, x, h) in enumerate(zip(v.claim.conditions, v.values, v.holds)):
            rows.append((v.case, v.reading, v.claim.figure, v.claim.quote, c.measure.label(), _num(x), v.verdict,
                         c.text(), "true" if h else "false", "true" if c.premise else "false",
                         "; ".join(t for t in [unstated_text(c, alts.get(i, ()))] + claim_level if t)))
    return rows


def _left_open(res: Reproduction) -> list:
    return [(n, cl) for n in res.cases for cl in CLAIMS.get(n, ()) if cl.left_open]


def _verdicts_by_reading(res: Reproduction) -> dict:
    out: dict = {}
    for v in res.verdicts:
        out.setdefault((v.case, v.claim), {})[v.reading] = v.verdict
    return out


def _variants_by_claim(res: Reproduction) -> dict:
    out: dict = {}
    for name, v in res.variants:
        out.setdefault((v.case, v.claim), []).append((name, v))
    return out


def variants_text(varied) -> str:
    """The verdict of a claim under each variant that changes a case it
    reads (`varied`: (variant name, Verdict) pairs; "" where none)."""
    return "; ".join(f"varied, {VARIANTS[n].choice} at {VARIANTS[n].alternative}: {v.verdict}" for n, v in varied)


VARIANT_HEAD = ("choice left open", "tried", "case", "figure", "claim", "default verdict", "values", "verdict varied",
                "values varied")


def variant_rows(res: Reproduction) -> list[tuple[str, ...]]:
    """One row per claim and variant that changes a case the claim reads (`VARIANT_HEAD`)."""
    base = {(v.case, v.claim): v for v in res.verdicts if v.reading == "default"}
    rows = []
    for name, v in res.variants:
        b = base[(v.case, v.claim)]
        rows.append((VARIANTS[name].choice, VARIANTS[name].alternative, v.case, v.claim.figure, v.claim.quote,
                     b.verdict, " ".join(_num(x) for x in b.values), v.verdict, " ".join(_num(x) for x in v.values)))
    return rows


def _variant_summary(res: Reproduction) -> str:
    changed = [r for r in variant_rows(res) if r[5] != r[7]]
    return (f"Under the default reading, each choice tried at one alternative: {len(variant_rows(res))} verdicts "
            f"recomputed, {len(changed)} of them change.")


def readings_text(v: Verdict, verdicts: dict) -> str:
    """The readings of the paper's tool (frame rule, fictitious points,
    fracture distance, tie-break, leader bonds) under which the claim's
    verdict differs from `v`'s, each with its verdict ("" where none does)."""
    other = [f"{r} {w}" for r, w in verdicts.items() if r != v.reading and w != v.verdict]
    return "other readings: " + ", ".join(other) if other else ""


def words_text(v: Verdict) -> str:
    """The claim's other readings of its words, each with its verdict ("" where none)."""
    return "; ".join(f"reading {meaning}: {verdict}" for meaning, verdict, _ in v.alternatives)


WORDS_HEAD = ("case", "figure", "claim", "verdict", "other reading of the words", "its conditions", "values",
              "its verdict")


def words_rows(res: Reproduction, reading: str) -> list[tuple[str, ...]]:
    """One row per other reading of a claim's words under `reading` (`WORDS_HEAD`)."""
    return [(v.case, v.claim.figure, v.claim.quote, v.verdict, meaning, "; ".join(c.text() for c in conds),
             " ".join(_num(x) for x in vals), verdict)
            for v in res.verdicts if v.reading == reading
            for (meaning, conds), (_, verdict, vals) in zip(v.claim.alternatives, v.alternatives)]


def unstated_text(cond: Cond, alternatives) -> str:
    """What the paper left open in `cond`: its threshold, chosen here, and
    the verdict at each alternative threshold ("" where the sentence states it)."""
    if not cond.chosen:
        return ""
    return f"threshold {cond.value:g} (chosen here): " + ", ".join(f"at {t:.3g} {v}" for t, v in alternatives)


def sensitivity_rows(res: Reproduction, reading: str) -> list[tuple[str, ...]]:
    """One row per chosen threshold of each claim under `reading` (`SENSITIVITY_HEAD`)."""
    rows = []
    for v in res.verdicts:
        if v.reading != reading:
            continue
        for i, alts in v.sensitivity():
            c = v.claim.conditions[i]
            rows.append((v.case, v.claim.figure, c.text(), _num(v.values[i]), v.verdict)
                        + tuple(f"{t:.3g}: {w}" for t, w in alts)
                        + ("yes" if all(w == v.verdict for _, w in alts) else "no",))
    return rows


#: What the thresholds' section says of the other choices the paper leaves open.
_OPEN_NOTE = ("Each threshold below is this project's reading of the sentence's words. The other choices the paper "
              "leaves open are readings where they are one (the frame rule, the fictitious points, the fracture "
              "distance, the k = 5 tie-break, the leader bonds: the unstated column names those that change a "
              "verdict), other meanings of a word (below), or listed as not varied yet.")


def _sensitivity_summary(res: Reproduction, reading: str) -> str:
    vs = [v for v in res.verdicts if v.reading == reading and v.sensitivity()]
    fragile = [v for v in vs if not v.robust]
    return (f"{len(vs)} claims under *{reading}* rest on a threshold chosen here; moved by ±50 % "
            f"(its departure from the undeformed value), {len(fragile)} of them change verdict.")


def clock(res: Reproduction) -> str:
    """The wall and CPU time of the reproduction (CPU: this process and its
    worker processes; not a Dask cluster's)."""
    return f"{res.seconds:.1f} s wall, {res.cpu_seconds:.1f} s CPU" + (f" on {res.where}" if res.where else "")


def summary_lines(res: Reproduction) -> list[str]:
    """One line per reading: its verdict counts."""
    n = len({(v.case, v.claim) for v in res.verdicts})
    lines = []
    for r, _ in res.readings:
        c = res.counts(r)
        lines.append(f"{r}: {c['reproduced']} reproduced, {c['partly']} partly, {c['not']} not, "
                     f"{c['premise failed']} premise failed, {c['by construction']} true by construction "
                     f"(of {n} claims)")
    return lines


def _reading_text(rdict: dict) -> str:
    return ", ".join(f"{k} = {v}" for k, v in rdict.items()) or "the defaults"


def _md_table(head, rows) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]


def _html_table(head, rows) -> str:
    e = html.escape
    return ("<table><thead><tr>" + "".join(f"<th>{e(c)}</th>" for c in head) + "</tr></thead><tbody>"
            + "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows) + "</tbody></table>")


def _md_matrix(res: Reproduction, base: Optional[Path]) -> list[str]:
    """The cases × readings table: each cell's verdict, its conditions' values (✓ where one holds; a claim
    true by construction marked so), its thumbnail."""
    rnames = [r for r, _ in res.readings]
    rows = []
    for n in (n for n in res.cases if n in CLAIMS):
        cells = [n]
        for r in rnames:
            vs = [v for v in res.verdicts if v.case == n and v.reading == r]
            nums = " / ".join(("by construction: " if v.verdict == "by construction" else "")
                              + " ".join(f"{_num(x)}{'✓' if h else '✗'}" for x, h in zip(v.values, v.holds)) for v in vs)
            img = res.thumbnails.get((r, n))
            pic = f" ![]({Path(img).relative_to(base).as_posix()})" if (img and base) else ""
            cells.append(f"{res.cell(n, r)} ({nums}){pic}")
        rows.append(cells)
    return _md_table(["case"] + rnames, rows)


def _html_matrix(res: Reproduction, base: Optional[Path]) -> str:
    """The cases × readings table, coloured by verdict."""
    e = html.escape
    rnames = [r for r, _ in res.readings]
    h = ["<table><thead><tr><th>case</th>" + "".join(f"<th>{e(r)}</th>" for r in rnames) + "</tr></thead><tbody>"]
    for n in (n for n in res.cases if n in CLAIMS):
        row = [f"<th>{e(n)}</th>"]
        for r in rnames:
            cell = res.cell(n, r)
            vs = [v for v in res.verdicts if v.case == n and v.reading == r]
            txt = "<br>".join(f"{e(v.claim.figure)} {e(v.verdict)}: {e(_cells_of(v))}" for v in vs)
            img = res.thumbnails.get((r, n))
            pic = f"<img src='{e(Path(img).relative_to(base).as_posix())}' alt='{e(n)}'>" if (img and base) else ""
            row.append(f"<td style='background:{_COLOUR[cell]}'><b>{cell}</b><br>{pic}{txt}</td>")
        h.append("<tr>" + "".join(row) + "</tr>")
    return "\n".join(h) + "\n</tbody></table>"


def markdown(res: Reproduction, base: Optional[Path] = None) -> str:
    """reproduction.md: counts, the matrix, and the claims no reading reproduces."""
    rnames = [r for r, _ in res.readings]
    n_claims = len({(v.case, v.claim) for v in res.verdicts})
    m = ["# Reproducing the paper's figures\n",
         f"{n_claims} claims of the paper over {len(res.cases)} cases, under {len(rnames)} readings "
         f"({res.n_runs} distinct runs, {clock(res)}).\n", "## Verdicts per reading\n"]
    m += [f"- {line}" for line in summary_lines(res)]
    m.append(f"\nThe reading that reproduces most: **{res.best_reading()}**.\n")
    m.append("Readings: " + "; ".join(f"*{r}*: {_reading_text(d)}" for r, d in res.readings) + ".\n")
    m.append("## Cases × readings\n")
    m += _md_matrix(res, base)
    first = rnames[0]
    m.append(f"\nEach number is a condition's value, ✓ where it holds. Under *{first}*, condition by condition "
             "(a premise only sets the claim up: \"premise failed\" where it fails; \"partly\" needs a condition "
             "about the figure to hold):\n")
    m += _md_table(CONDITION_HEAD, condition_rows(res, first))
    m.append("\n## Claims\n")
    for n in res.cases:
        for cl in CLAIMS.get(n, ()):
            m.append(f"- **{n}** ({cl.figure}) “{cl.quote}”: " + "; ".join(c.text() for c in cl.conditions))
    m.append("\n## What the paper left open: thresholds\n")
    m.append(_sensitivity_summary(res, first) + " " + _OPEN_NOTE + "\n")
    m += _md_table(SENSITIVITY_HEAD, sensitivity_rows(res, first))
    words = words_rows(res, first)
    if words:
        m.append("\n## What the paper left open: the meaning of its words\n")
        m.append(f"Under *{first}*, each claim read another way the sentence allows (shown, not counted):\n")
        m += _md_table(WORDS_HEAD, words)
    if res.variants:
        m.append("\n## What the paper left open: choices varied\n")
        m.append(_variant_summary(res) + "\n")
        m += _md_table(VARIANT_HEAD, variant_rows(res))
    m.append("\n## What the paper left open and no reading varies yet\n")
    m += [f"- {n} ({cl.figure}) “{cl.quote}”: {', '.join(cl.left_open)}" for n, cl in _left_open(res)] or ["- none"]
    m.append("\n## Claims true by construction\n")
    m.append("A property of the model, not evidence: shown in the matrix as *by construction* and counted apart.\n")
    m += [f"- {line}" for line in _by_construction_lines(res)] or ["- none"]
    m.append("\n## Claims no reading reproduces\n")
    m.append(f"Tried under every reading: {', '.join(rnames)}. " + _why_not_note() + "\n")
    m += _md_table(WHY_NOT_HEAD, why_not_rows(res)) if res.never_reproduced() else ["- none"]
    m.append("\n## Claims of the text not encoded as measures\n")
    m += [f"- {s}" for s in NOT_ENCODED]
    if res.pair:
        head, body = pair_table(res.pair)
        m.append("\n## The ASTM pair (Figs. 20-21)\n")
        m.append("A stationary asymmetric dog-bone (r < 0.5 at step 2500, change < 5 % to step 10 150) together "
                 "with a symmetric, equally spaced rectangle (|r - 1| < 0.05, thirds within 10 %), searched over:\n")
        m += _md_table(head, body)
        both = [r.variant for r in res.pair if r.dog_reproduced and r.rect_reproduced]
        m.append("\nBoth figures at once: " + (", ".join(both) if both else "no variant tried") + ".")
    return "\n".join(m) + "\n"


_COLOUR = {"reproduced": "#c8f0c8", "partly": "#fff2b0", "not": "#f6c8c8", "premise failed": "#e0d0f0",
           "by construction": "#d8e4f0", "–": "#eee"}
WHY_NOT_HEAD = ("case", "figure", "claim", "why not reproduced", "what is missing, or the evidence")


def why_not_rows(res: Reproduction) -> list[tuple[str, ...]]:
    """One row per claim no reading reproduces (`WHY_NOT_HEAD`): the kind of
    reason (`WHY_NOT`; "unclassified" where the claim names none) and what
    it rests on."""
    return [(n, cl.figure, cl.quote, cl.why_not[0] if cl.why_not else "unclassified",
             cl.why_not[1] if cl.why_not else "") for n, cl in res.never_reproduced()]


def _why_not_note() -> str:
    return "Kinds: " + "; ".join(f"*{k}*: {v}" for k, v in WHY_NOT.items()) + "."


def _by_construction_lines(res: Reproduction) -> list[str]:
    return [f"{n} ({cl.figure}) “{cl.quote}”: {cl.by_construction}" for n, cl in res.by_construction()]
CONDITION_HEAD = ("case", "figure", "condition", "value", "holds", "premise", "verdict")


def condition_rows(res: Reproduction, reading: str) -> list[tuple[str, ...]]:
    """One row per condition of each claim under `reading` (`CONDITION_HEAD`)."""
    return [(v.case, v.claim.figure, c.text(), _num(x), "yes" if h else "no", "yes" if c.premise else "", v.verdict)
            for v in res.verdicts if v.reading == reading
            for c, x, h in zip(v.claim.conditions, v.values, v.holds)]


def html_page(res: Reproduction, base: Optional[Path] = None, standalone: bool = True) -> str:
    """reproduction.html (or, `standalone` False, the section the report embeds)."""
    rnames = [r for r, _ in res.readings]
    e = html.escape
    h = []
    if standalone:
        h.append("<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>Reproducing the paper's figures</title>"
                 "<style>body{font-family:sans-serif;margin:1em;color:#222}table{border-collapse:collapse;font-size:11px}"
                 "td,th{border:1px solid #bbb;padding:2px 4px;vertical-align:top}th{background:#eee}"
                 "td img{display:block;max-width:160px}</style></head><body>")
        h.append("<h1>Reproducing the paper's figures</h1>")
    n_claims = len({(v.case, v.claim) for v in res.verdicts})
    h.append(f"<p>{n_claims} claims of the paper over {len(res.cases)} cases, under {len(rnames)} readings "
             f"({res.n_runs} distinct runs, {e(clock(res))}). The reading that reproduces most: "
             f"<b>{e(res.best_reading())}</b>.</p>")
    h.append("<ul>" + "".join(f"<li>{e(s)}</li>" for s in summary_lines(res)) + "</ul>")
    h.append("<p>Readings: " + "; ".join(f"<i>{e(r)}</i>: {e(_reading_text(d))}" for r, d in res.readings) + ".</p>")
    h.append(_html_matrix(res, base))
    h.append(f"<h3>Conditions under <i>{e(rnames[0])}</i></h3><p>A premise only sets the claim up: "
             "“premise failed” where it fails; “partly” needs a condition about the figure to hold.</p>")
    h.append(_html_table(CONDITION_HEAD, condition_rows(res, rnames[0])))
    h.append("<h3>What the paper left open: thresholds</h3><p>"
             + e(_sensitivity_summary(res, rnames[0]).replace("*", "") + " " + _OPEN_NOTE) + "</p>"
             + _html_table(SENSITIVITY_HEAD, sensitivity_rows(res, rnames[0])))
    words = words_rows(res, rnames[0])
    if words:
        h.append(f"<h3>What the paper left open: the meaning of its words</h3><p>Under <i>{e(rnames[0])}</i>, each "
                 "claim read another way the sentence allows (shown, not counted):</p>" + _html_table(WORDS_HEAD, words))
    if res.variants:
        h.append("<h3>What the paper left open: choices varied</h3><p>" + e(_variant_summary(res)) + "</p>"
                 + _html_table(VARIANT_HEAD, variant_rows(res)))
    h.append("<h3>What the paper left open and no reading varies yet</h3><ul>")
    h += [f"<li>{e(n)} ({e(cl.figure)}) “{e(cl.quote)}”: {e(', '.join(cl.left_open))}</li>" for n, cl in _left_open(res)] \
        or ["<li>none</li>"]
    h.append("</ul>")
    h.append("<h3>Claims true by construction</h3><p>A property of the model, not evidence: shown in the matrix "
             "as <i>by construction</i> and counted apart.</p><ul>")
    h += [f"<li>{e(line)}</li>" for line in _by_construction_lines(res)] or ["<li>none</li>"]
    h.append("</ul><h3>Claims no reading reproduces</h3>")
    h.append("<p>" + e(_why_not_note().replace("*", "")) + "</p>" + _html_table(WHY_NOT_HEAD, why_not_rows(res)))
    h.append("<h3>Claims of the text not encoded as measures</h3><ul>")
    h += [f"<li>{e(s)}</li>" for s in NOT_ENCODED]
    h.append("</ul>")
    if res.pair:
        head, body = pair_table(res.pair)
        h.append("<h3>The ASTM pair (Figs. 20-21)</h3>" + _html_table(head, body))
    if standalone:
        h.append("</body></html>")
    return "\n".join(h) + "\n"


def write_reproduction(res: Reproduction, out) -> list[Path]:
    """Write reproduction.csv, reproduction.md and reproduction.html (atomically)."""
    out = Path(out)
    buf = StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    w.writerows(csv_rows(res))
    return [
        write_text(out / "reproduction.csv", buf.getvalue()),
        write_text(out / "reproduction.md", markdown(res, out)),
        write_text(out / "reproduction.html", html_page(res, out)),
    ]



def pair_table(rows) -> tuple[list[str], list[list[str]]]:
    """Head and body of the ASTM pair's table, one row per `PairRow`."""
    head = ["variant", "dog-bone r@2500", "r@10150", "change", "rectangle r@2500", "rectangle thirds spread",
            "Fig. 20", "Fig. 21"]
    body = [[r.variant, f"{r.r_dog:.3g}", f"{r.r_dog_late:.3g}", f"{100 * r.change:.3g} %", f"{r.r_rect:.3g}",
             f"{r.thirds_rect:.3g}", "yes" if r.dog_reproduced else "no", "yes" if r.rect_reproduced else "no"]
            for r in rows]
    return head, body
