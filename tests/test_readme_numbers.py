"""The README's numbers are the published file's, and the file's are what
the code computes (recomputed here at reduced cost where that is cheap: the
main comparison and the first 10 000 relaxation steps of astm_square, and
a subset of the calibration sweep: the stencil distances, the Poisson rule's
gauge ratio and the row of the largest k = CN - 1 error; the rest of the
sweep, the 100 000-step relaxation and the timings are checked against the
file's own values and formats only)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.comparisons.outputs import marked_numbers as mn, numbers as nb
from pbd_vs_fem.comparisons.measures import engines
from pbd_vs_fem.comparisons.studies import roller, sweep
from pbd_vs_fem.comparisons.studies.compare import compare_case
from pbd_vs_fem.comparisons.studies.cost import STEP_CASES, STEP_TOL, FEMCost, RelaxationCost, relaxation_steps
from pbd_vs_fem.comparisons.studies.relaxation import relaxation_run

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
DOCUMENTS = {p.name: p.read_text(encoding="utf-8") for p in mn.DOCUMENTS}
NUMBERS = json.loads((ROOT / "docs" / "numbers.json").read_text(encoding="utf-8"))


def test_readme_numbers_are_the_files():
    assert len(mn.marked(README)) >= 5 and len(mn.marked(DOCUMENTS["results.md"])) >= 40
    assert len(mn.marked(DOCUMENTS["model.md"])) >= 5
    assert mn.mismatches(DOCUMENTS, NUMBERS) == []


def test_every_document_with_markers_is_synced_and_checked():
    """`--sync` and the check above cover every page that marks a number:
    the README and each page of docs/ that holds a marker is a document."""
    marking = {p.name for p in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]
               if mn.marked(p.read_text(encoding="utf-8"))}
    assert {"README.md", "results.md", "model.md"} <= marking <= set(DOCUMENTS)


def test_sync_rewrites_every_document(tmp_path):
    """`--sync` over documents given on the command line rewrites each
    marked text from the numbers file and leaves the rest of the text."""
    path = tmp_path / "numbers.json"
    path.write_text(json.dumps({"a.b": {"text": "1.5"}}), encoding="utf-8")
    docs = [tmp_path / "README.md", tmp_path / "results.md"]
    docs[0].write_text("x <!--#a.b-->1.6<!--/--> y", encoding="utf-8")
    docs[1].write_text("z <!--#a.b-->0<!--/-->", encoding="utf-8")
    assert nb.main(["--sync", "--path", str(path), "--documents", *map(str, docs)]) == 0
    assert [p.read_text(encoding="utf-8") for p in docs] == ["x <!--#a.b-->1.5<!--/--> y", "z <!--#a.b-->1.5<!--/-->"]
    assert nb.main(["--path", str(path), "--documents", *map(str, docs)]) == 0


def test_the_readmes_quoted_table_is_what_compare_prints(astm):
    """The lines of `compare astm_square`'s table that the README quotes
    are the table's lines for the case (labels and values)."""
    from pbd_vs_fem.comparisons.outputs.comparison import table_rows

    block = README.split("## What the main job prints", 1)[1].split("```", 2)[1]
    quoted = [" ".join(line.split()) for line in block.strip().splitlines()]
    printed = {" ".join(f"{label} {value}".split()) for label, value in table_rows(astm.metrics)}
    assert len(quoted) >= 6
    assert [q for q in quoted if q not in printed] == []


def test_each_text_is_its_value_formatted_and_has_a_condition():
    for key, e in NUMBERS.items():
        assert e["value"] is not None, key
        assert e["text"] == mn.fmt(e["value"], e["format"]), key
        assert len(e["condition"]) > 20, key


def test_the_check_can_fail():
    num = {"a.b": {"text": "1.5"}}
    assert mn.mismatches("x <!--#a.b-->1.5<!--/--> y", num) == []
    assert mn.mismatches("x <!--#a.b-->1.6<!--/--> y", num) == ["README a.b: '1.6', numbers file '1.5'"]
    assert mn.mismatches("x", num) == ["numbers file entry 'a.b' is not used in the README"]
    assert mn.mismatches("<!--#c-->2<!--/-->", {}) == ["README marks 'c', which the numbers file does not hold"]
    assert mn.sync("x <!--#a.b-->1.6<!--/--> y", num) == "x <!--#a.b-->1.5<!--/--> y"


def test_formats():
    assert mn.fmt(0.010822, "pct:2") == "1.1"
    assert mn.fmt(0.000932, "fixed:3") == "0.001"
    assert mn.fmt(-0.0, "fixed:3") == "0.000"
    assert mn.fmt(71_234.0, "thousands") == "71 000"
    assert mn.fmt(1.6e-4, "sci:1") == "2·10⁻⁴" and mn.fmt(1e-3, "sci:1") == "1·10⁻³"
    assert mn.fmt(4.0331, "sig:3") == "4.03" and mn.fmt(4.6, "int") == "5"
    with pytest.raises(ValueError, match="accepted"):
        mn.fmt(1.0, "percent")


def _close(key, got, want):
    if key == "astm.nu_fit":
        return math.isclose(got, want, abs_tol=2e-4)
    return math.isclose(got, want, rel_tol=1e-4, abs_tol=1e-9)


@pytest.fixture(scope="module")
def astm():
    return compare_case(get_case(nb.ASTM_CASE))


def test_the_main_comparisons_numbers_are_recomputed(astm):
    got = nb.astm_numbers(astm)
    assert set(got) == {k for k in NUMBERS if k.startswith("astm.")} - {"astm.wall_seconds"}
    for k, e in got.items():
        assert _close(k, e["value"], NUMBERS[k]["value"]), (k, e["value"], NUMBERS[k]["value"])


def test_the_relaxation_numbers_are_recomputed(astm):
    case = astm.case
    model, x_eq, _, tr = relaxation_run(case, steps=max(nb.PAPER_STEPS), every=nb.RELAX_EVERY, extra=nb.PAPER_STEPS)
    got = nb.relaxation_numbers(case, model, tr, x_eq, astm.u_fem)
    assert set(got) == {k for k in NUMBERS if k.startswith("dogbone.")}
    for k, e in got.items():
        assert _close(k, e["value"], NUMBERS[k]["value"]), (k, e["value"], NUMBERS[k]["value"])


def _row(lattice, nbh, rule, K, load, nu_fit, err, nu_gauge=math.nan):
    return {"lattice": lattice, "neighbourhood": nbh, "rule": rule, "K": K, "load": load, "status": "ok",
            "nu_fit": nu_fit, "error_rms_at_fit": err, "nu_gauge_pbd": nu_gauge}


def test_calibration_numbers_from_rows():
    rows = [
        _row("square", "cn", "poisson", 0.01, "tension_x", 0.5, 0.1, 1.0),
        _row("hexagonal", "cn", "poisson", 0.01, "tension_x", 0.5, 0.1, 1.4),
        _row("square", "cn", "poisson", 0.02, "tension_x", 0.5, 0.1, 2.4),
        _row("square", "cn", "poisson", 0.02, "tension_y", 0.0, 0.1, 9.0),  # along y: not counted
        _row("square", "cn-1", "barycentre", 0.0, "tension_x", 0.0, 0.58),
        _row("square", "cn-1", "barycentre", 0.0, "shear", 0.99, 0.9),  # shear: not counted
        _row("square", "cn-1", "barycentre", 0.0, "tension_y", 0.0, 0.3),
        _row("square", "cn-1", "poisson", 0.03, "tension_x", 0.9, 1.8),  # another rule: not counted
    ]
    got = nb.calibration_numbers(rows, 24.0)
    # median nu_gauge / K: (1.2 / 0.01 + 2.4 / 0.02) / 2
    assert got["cal.poisson_gauge_per_K"]["value"] == pytest.approx(120.0)
    assert got["cal.cut_error_max_pct"]["value"] == 0.58 and got["cal.cut_error_max_pct"]["text"] == "58"
    assert got["cal.side"]["text"] == "24"


def test_cost_numbers_pick_the_cheapest_fem_run_within_the_tolerance():
    relax = RelaxationCost(np.array([0, 1000, 2000]), np.array([1.0, 2e-3, 5e-4]), 1e-4, 0.02)
    fem = FEMCost(np.array([1, 2, 2]), np.array([1.0, 8.0, 1.0]), np.array([100, 50, 400]),
                  np.array([0.5, 0.02, 0.3]), np.array([9e-4, 2e-4, 1e-6]), 0.5)
    got = nb.cost_numbers(relax, fem)
    assert got["cost.pbd_steps"]["value"] == 2000 and got["cost.pbd_seconds"]["value"] == pytest.approx(0.2)
    assert got["cost.fem_seconds"]["value"] == 0.02 and got["cost.fem_error"]["value"] == 2e-4
    assert "P2 h = 8" in got["cost.fem_error"]["condition"]
    assert got["cost.pbd_equilibrium_seconds"]["value"] == 0.02


def test_a_subset_of_the_calibration_numbers_is_recomputed():
    """Recomputed by the sweep's own code on its specimen (the 24-unit
    square, P2 h = 1, nu = 0.3), in well under a second: the bulk stencils'
    distance from elasticity (barycentre, k = CN); the Poisson rule's
    ν_gauge / K (k = CN, tension x: the median over the lattices, mean over
    the sweep's K, each PBD fixed point alone since ν_gauge needs no FEM);
    and the largest error at ν_fit of the barycentre rule's k = CN - 1
    tension rows, which is the square lattice's tension_y row (measured over
    all twelve: 0.571, next the rectangular lattice's 0.568)."""
    from pbd_vs_fem.case import LATTICES, Neighbours, Rule
    from pbd_vs_fem.comparisons.measures import engines
    from pbd_vs_fem.comparisons.measures import stencil as st
    from pbd_vs_fem.comparisons.measures.fields import follower_field
    from pbd_vs_fem.comparisons.measures.metrics import nu_gauge
    from pbd_vs_fem.comparisons.studies import calibration as cal
    from pbd_vs_fem.comparisons.studies.solve import solve_pbd

    spec = cal.Specimen()
    assert NUMBERS["cal.side"]["value"] == spec.width == spec.height
    for lat in ("rectangular", "centred_rectangular", "oblique"):
        probe = engines.pbd().build_model(st.probe_case(cal.LATTICE_PARAMS[lat], Neighbours(), Rule("barycentre"),
                                                        side=max(spec.width, 12.0)))
        got = st.bulk_tensor(probe).elastic_distance
        assert got == pytest.approx(NUMBERS[f"cal.elastic_distance_{lat}"]["value"], rel=1e-9, abs=1e-12), lat

    per_k = []
    for K in sweep.POISSON_K:
        gauges = []
        for lat in LATTICES:
            case = cal.specimen_case(cal.Config(lat, "cn", "poisson", K), "tension_x", spec)
            s = solve_pbd(case)
            assert s.exact
            f = follower_field(s.reference, s.positions, s.kind)
            gauges.append(nu_gauge(f.points, f.u, case.gauge, 0))
        per_k.append(np.median(gauges) / K)
    assert float(np.mean(per_k)) == pytest.approx(NUMBERS["cal.poisson_gauge_per_K"]["value"], rel=1e-9)

    row = cal._one_load(cal.Config("square", "cn-1", "barycentre"), "tension_y", spec)
    assert row["error_rms_at_fit"] == pytest.approx(NUMBERS["cal.cut_error_max_pct"]["value"], rel=1e-6)


def test_the_shear_rows_numbers_count_each_fit_status():
    """README's shear sentence: how many shear rows end at the ν bound and how
    many fit no isotropic continuum, counted from `fit_status`; rows of other
    loads and failed rows are not counted."""
    rows = ([{"load": "shear", "status": "ok", "fit_status": "at bound"}] * 3
            + [{"load": "shear", "status": "ok", "fit_status": "no isotropic continuum fits"}]
            + [{"load": "shear", "status": "ok", "fit_status": "ok"}]
            + [{"load": "shear", "status": "failed", "fit_status": "at bound"}]
            + [{"load": "tension_x", "status": "ok", "fit_status": "at bound"}] * 2)
    got = nb._shear_numbers(rows, "c")
    assert (got["cal.shear_rows"]["value"], got["cal.shear_at_bound"]["value"], got["cal.shear_no_fit"]["value"]) == (5, 3, 1)


def test_the_published_wall_time_is_the_least_run_after_the_one_that_fills_the_cache(monkeypatch):
    import subprocess

    from pbd_vs_fem.comparisons.outputs import numbers

    # a clock of its own: each run advances it by its wait, whatever the machine's load
    waits = iter([0.30, 0.12, 0.05, 0.09])
    calls, now = [], [0.0]

    def run(cmd, **kw):
        calls.append(cmd)
        now[0] += next(waits)

    monkeypatch.setattr(subprocess, "run", run)
    monkeypatch.setattr(numbers.time, "perf_counter", lambda: now[0])
    got = numbers.command_wall("astm_square", rounds=3)
    assert got == pytest.approx(0.05)  # the 0.05 s run, not the first (0.30 s, it meshes)
    assert len(calls) == 4 and all(c[1:5] == ["-m", "pbd_vs_fem.cli", "compare", "astm_square"] for c in calls)


def _gauge_width_at_mid_span(solved, u):
    """Width of the deformed gauge at mid-span: between the top and the
    bottom follower of the column nearest the middle, displaced by `u`."""
    p = solved.sites.points
    column = np.isclose(p[:, 0], p[np.argmin(np.abs(p[:, 0] - 0.5 * (p[:, 0].min() + p[:, 0].max()))), 0])
    y = np.where(column, p[:, 1], np.nan)
    lo, hi = np.nanargmin(y), np.nanargmax(y)
    return (p[hi, 1] + u[hi, 1]) - (p[lo, 1] + u[lo, 1])


def test_the_quoted_gauge_widths_at_the_papers_pull_are_the_fems():
    """README, results.md and model.md: at astm_square's pull, at mid-span,
    linear FEM narrows the 20-unit gauge to about 6.5, neo-Hookean FEM to
    about 13.3, and the barycentre lattice keeps 20 (the case's FEM
    settings, clamped on the leader columns as `compare` clamps it)."""
    from pbd_vs_fem.comparisons.measures.continuum import CLAMP
    from pbd_vs_fem.comparisons.studies.solve import solve_both

    case = get_case(nb.ASTM_CASE)
    d = case.leader_displacements(case.steps)
    widths = {}
    for model in ("linear", "neo-hookean"):
        solved = solve_both(case.with_fem(model=model), clamp=CLAMP)
        widths[model] = _gauge_width_at_mid_span(solved, solved.field.at(d))
        widths["pbd"] = _gauge_width_at_mid_span(solved, solved.sites.u)
    widths["reference"] = _gauge_width_at_mid_span(solved, 0 * solved.sites.u)
    assert widths["reference"] == pytest.approx(20.0) and widths["pbd"] == pytest.approx(20.0, abs=1e-9)
    assert round(widths["linear"], 1) == 6.5 and round(widths["neo-hookean"], 1) == 13.3, widths
    for name, text in DOCUMENTS.items():
        if name in ("README.md", "results.md", "model.md"):
            flat = " ".join(text.split())
            assert "to about 6.5" in flat and "to about 13.3" in flat and "all 20" in flat, name


def test_the_relaxation_step_counts_are_recomputed():
    """relax.*: the Chebyshev counts recomputed exactly (a few seconds); the
    Jacobi counts (70 000 and more steps) checked at reduced cost: a run of
    10 000 steps has not arrived, and the published count lies below the
    slowest-mode extrapolation from where that run stopped (an upper
    estimate, the faster modes decaying faster)."""
    assert NUMBERS["relax.tol"]["value"] == STEP_TOL
    for name in STEP_CASES:
        case = get_case(name)
        fast = relaxation_steps(case, "chebyshev", STEP_TOL, case.steps)
        assert fast.measured and fast.steps == NUMBERS[f"relax.chebyshev.{name}"]["value"], name
        assert fast.steps <= 2650  # within the paper's step budget
        short = relaxation_steps(case, "jacobi", STEP_TOL, 10_000)
        published = NUMBERS[f"relax.jacobi.{name}"]["value"]
        assert not short.measured and 10_000 < published <= short.steps, (name, published, short)
        assert "measured" in NUMBERS[f"relax.jacobi.{name}"]["condition"]


def test_the_neo_hookean_rules_numbers_are_recomputed():
    got = nb.neo_rule_numbers(get_case(nb.NEO_RULE_CASE))
    assert set(got) == {k for k in NUMBERS if k.startswith("neo_rule.")}
    for k, e in got.items():
        assert _close(k, e["value"], NUMBERS[k]["value"]), (k, e["value"], NUMBERS[k]["value"])
    # it necks as neo-Hookean FEM does, not as linear FEM
    assert abs(got["neo_rule.neck_ratio_pbd"]["value"] - got["neo_rule.neck_ratio_fem"]["value"]) < 0.01
    assert got["neo_rule.neck_ratio_pbd"]["value"] > NUMBERS["astm.neck_ratio_fem"]["value"] + 0.2


def test_the_neo_hookean_calibration_numbers_are_recomputed():
    """cal.neo_* and cal.linear_rotation_strain_30 from the readings they
    are taken over (roller grips on bands and on single-column ends, a 30°
    rotation of the corner leaders; PBD equilibria only) of the sweep's
    elastic configurations on its 24-unit specimen."""
    spec = sweep.Specimen(sweep.SPECIMEN_SIDE, sweep.SPECIMEN_SIDE)
    rows = []
    for c in (c for c in sweep.sweep() if c.rule == "elastic"):
        model = engines.pbd().build_model(roller.rotation_case(c, spec))
        ref = np.asarray(model.reference)[: model.n_body]
        reg = np.asarray(model.leader_region)[: model.n_body]
        corners = np.array([ref[reg == k][0] for k in range(4)])
        x, _ = roller.solved_equilibrium(model, roller.corner_rotation(corners, roller.ROTATION_FINITE, True))
        rows.append({"lattice": c.lattice, "neighbourhood": c.neighbourhood, "rule": c.rule, "K": c.K,
                     "model": c.model, "a": sweep.LATTICE_PARAMS[c.lattice].a, "specimen": spec.label,
                     "nu_roller": roller.roller_nu(c, spec, axis=0),
                     "nu_roller_column": roller.roller_nu(c, spec, axis=0, column=True),
                     "rotation_strain_30": roller.bond_strain(model, x, False)})
    got = nb.neo_calibration_numbers(rows, "c")
    assert set(got) == {k for k in NUMBERS if k.startswith("cal.neo_")} | {"cal.linear_rotation_strain_30"}
    for k, e in got.items():
        if k == "cal.neo_rotation_strain_30":  # rounding: zero to 1e-13
            assert e["value"] < 1e-12 and NUMBERS[k]["value"] < 1e-12
        else:
            assert _close(k, e["value"], NUMBERS[k]["value"]), (k, e["value"], NUMBERS[k]["value"])


def test_write_only_recomputes_its_groups_and_keeps_the_rest(tmp_path):
    """`--write --only poisson` recomputes the poisson.* entries (here: one
    spoiled, restored) and keeps every other entry as the file has it (here:
    one spoiled, kept); an unknown group is refused by name."""
    spoiled = dict(NUMBERS)
    key = next(k for k in NUMBERS if k.startswith("poisson.bound."))
    spoiled[key] = {**NUMBERS[key], "value": 0.0, "text": "0"}
    spoiled["cal.side"] = {**NUMBERS["cal.side"], "text": "25"}
    path = tmp_path / "numbers.json"
    path.write_text(json.dumps(spoiled), encoding="utf-8")
    nb.main(["--write", "--only", "poisson", "--path", str(path), "--documents"])
    got = json.loads(path.read_text(encoding="utf-8"))
    assert got[key]["text"] == NUMBERS[key]["text"] and got["cal.side"]["text"] == "25"
    assert set(got) == set(NUMBERS)
    with pytest.raises(ValueError, match="accepted: astm, cal"):
        nb.compute(only=("costs",))
