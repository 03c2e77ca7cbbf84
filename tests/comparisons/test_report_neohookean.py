"""The report's section on the neo-Hookean elastic rule and its table of
relaxation step counts, Jacobi against Chebyshev."""

import math
from types import SimpleNamespace

import pytest

from pbd_vs_fem.comparisons.outputs.page import Page
from pbd_vs_fem.comparisons.outputs.report import NEO_READINGS, _neo_rule_section, neo_rule_rows
from pbd_vs_fem.comparisons.studies.sweep import STRAIN


def _row(lattice, model, **v):
    return {"lattice": lattice, "neighbourhood": "cn", "rule": "elastic", "K": 0.0, "model": model, "a": 1.0,
            "specimen": "s", "load": "tension_x", **v}


def test_the_neo_hookean_rows_stand_beside_the_linear_rules_lattice_by_lattice():
    lin = dict.fromkeys((k for k, _ in NEO_READINGS), 0.3)
    neo = dict.fromkeys((k for k, _ in NEO_READINGS), 0.298)
    rows = [_row("square", "linear", **lin), _row("square", "neo-hookean", **neo),
            _row("hexagonal", "linear", **lin),  # no neo-Hookean row: left out
            {**_row("square", "", **lin), "rule": "barycentre"}]
    got = neo_rule_rows(rows)
    assert [r["lattice"] for r in got] == ["square"]
    a, b, d = got[0]["nu_roller"]
    assert (a, b) == (0.3, 0.298) and d == pytest.approx(-0.002 / STRAIN)
    assert neo_rule_rows([_row("square", "linear", **lin)]) == []


@pytest.mark.xdist_group("quick_report")
def test_the_quick_report_shows_the_rule_and_the_step_counts(quick_report):
    md = (quick_report / "report.md").read_text()
    sec = md[md.index("## The elastic rule on the neo-Hookean energy"):]
    sec = sec[:sec.index("\n## ", 1)]
    assert "hexagonal" in sec and "→" in sec  # the quick sweep's pair of elastic rows
    assert "neck ratio" not in sec  # the quick report does not compare astm_square_neo_hookean
    steps = md[md.index("### Steps to the fixed point: Jacobi against Chebyshev"):]
    for case in ("astm_square", "astm_square_elastic"):
        for method in ("jacobi", "chebyshev"):
            assert f"| {case} | {method} |" in steps, (case, method)
    # Chebyshev arrives within the paper's steps; the quick Jacobi run does not, and says so
    assert steps.count("| measured |") >= 2 and "| extrapolated |" in steps
    assert not math.isnan(float(steps.split("| astm_square | chebyshev | ")[1].split(" |")[0]))


def test_the_section_quotes_the_rules_neck_against_its_fem(tmp_path):
    case = SimpleNamespace(name="astm_square_neo_hookean")
    metrics = {"nominal_strain": 2.05, "fem_model": "neo-hookean", "fem_order": 2, "fem_h": 2.0,
               "neck_ratio_pbd": 0.664, "neck_ratio_fem": 0.663, "error_rms_lateral": 0.0112, "error_rms_axial": 0.0023}
    lin = dict.fromkeys((k for k, _ in NEO_READINGS), 0.3)
    neo = {**dict.fromkeys((k for k, _ in NEO_READINGS), 0.298), "rotation_strain_30": 1e-14}
    doc = Page(tmp_path)
    _neo_rule_section(doc, [_row("square", "linear", **lin), _row("square", "neo-hookean", **neo)],
                      SimpleNamespace(case=case, metrics=metrics))
    md = " ".join(doc.markdown().split())
    assert "neck ratio (gauge width at mid-span, deformed over reference) 0.664 for the rule against 0.663" in md
    assert "neo-hookean FEM (P2, h = 2)" in md and "0.20 to 0.20 times the strain" in md
    assert "| square | 0.3 → 0.298 (-0.2) |" in md and "| 0.3 → 1.00e-14 |" in md
