"""Shape measures on constructed configurations with known answers, the
claim machinery, and the reproduce command on a reduced catalogue."""

import csv
import dataclasses
import html

import numpy as np
import pytest

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program
from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.comparisons.outputs import reproduction_command, reproduction_page
from pbd_vs_fem.comparisons.studies import reproduction as rp
from pbd_vs_fem.comparisons.studies.reproduction import claims, pair
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import build_model


def tensile(lattice, w, h):
    return Case(
        name="t", description="", shape=Rectangle(w, h), lattice=lattice,
        leaders=(LeaderRegion("left", Box(xmax=1e-6)), LeaderRegion("right", Box(xmin=w - 0.5), Program((0.5, 0.0), 10))),
    )


@pytest.fixture(scope="module")
def strip():
    """10 x 6 square strip, left column held, right column pulled."""
    return build_model(tensile(Lattice("square"), w=10.0, h=6.0))


def _cut(m, xc):
    """Every bond crossing the vertical line x = xc, broken."""
    nbh = m.neighbours
    side = m.reference[:, 0] > xc
    return side[nbh.rows] != side[nbh.indices]


def test_attached_followers_counts_the_pieces_holding_a_moving_leader(strip):
    m = strip
    fol = m.kind == 1
    assert rp.attached_followers(m, np.zeros(m.neighbours.nnz, bool)) == int(fol.sum())
    # cut between columns x = 7 and 8: followers x = 8 and 9 stay with the pulled column x = 10
    assert rp.attached_followers(m, _cut(m, 7.5)) == 2 * 7
    # cut next to the leaders: none attached
    assert rp.attached_followers(m, _cut(m, 9.5)) == 0


def test_crack_front_bulge_and_spread_of_a_constructed_edge(strip):
    m = strip
    broken = _cut(m, 6.5)
    x = m.reference.copy()
    edge = np.flatnonzero((np.abs(m.reference[:, 0] - 6.0) < 1e-9) & (np.arange(m.n_sites) < m.n_body))
    y = m.reference[edge, 1]
    beta = 0.7
    x[edge, 0] += beta * (1 - ((y - 3.0) / 3.0) ** 2)  # convex towards the pull, by beta at mid-height
    spread, bulge = rp.crack_front(m, x, broken)
    assert bulge == pytest.approx(beta, abs=1e-9) and spread == 0.0
    x[edge, 0] = m.reference[edge, 0] - beta * (1 - ((y - 3.0) / 3.0) ** 2)
    assert rp.crack_front(m, x, broken)[1] == pytest.approx(-beta, abs=1e-9)  # concave
    # a crack that steps one column over half-way up: spread one spacing
    nbh = m.neighbours
    xc = np.where(m.reference[:, 1] > 3.5, 5.5, 6.5)
    side = m.reference[:, 0] > xc
    ragged = side[nbh.rows] != side[nbh.indices]
    assert rp.crack_front(m, m.reference, ragged)[0] == pytest.approx(1.0)
    assert all(np.isnan(rp.crack_front(m, m.reference, np.zeros(nbh.nnz, bool))))


def test_peak_return_and_reversals():
    assert rp.peak_and_return([5, 6, 7, 8, 7, 6, 5.3], 5) == (3.0, 3, pytest.approx(0.9))
    assert rp.peak_and_return([0, 1, 2], 0)[2] == 0.0  # never came back
    assert rp.reversals([0, 1, 2, 1, 2, 1]) == 3
    assert rp.reversals([0, 1, 2, 2, 1, 0], start=2) == 0


def test_astm_asymmetry_and_thirds_of_constructed_fields(strip):
    m = strip
    fol = m.kind == 1
    pull = 2.0
    xl, xr = m.reference[fol, 0].min(), m.reference[fol, 0].max()
    s = (m.reference[:, 0] - xl) / (xr - xl)
    lin = m.reference.copy()
    lin[:, 0] += pull * s
    assert rp.astm_asymmetry(m, lin, pull) == pytest.approx(1.0, abs=1e-12)
    e = rp.thirds_strain(m, lin)
    assert e == pytest.approx((pull / (xr - xl),) * 3, rel=1e-12)
    quad = m.reference.copy()
    quad[:, 0] += pull * s ** 2
    # the centre moves a quarter of the pull (plus the window's mean of s^2: 2 (1/8)^2 / 3)
    assert rp.astm_asymmetry(m, quad, pull) == pytest.approx(2 * (0.25 + 2 / 3 * (1 / 8) ** 2), rel=1e-12)
    e = rp.thirds_strain(m, quad)
    assert e[0] < e[1] < e[2]


def test_neck_ratio_and_crossed_columns(strip):
    m = strip
    x = m.reference.copy()
    x[:, 1] = 3.0 + 0.8 * (x[:, 1] - 3.0)
    assert rp.neck_ratio(m, x) == pytest.approx(0.8)
    assert rp.crossed_columns(m, x) == 0
    col = np.flatnonzero((np.abs(m.reference[:, 0] - 4.0) < 1e-9) & (np.arange(m.n_sites) < m.n_body))
    a, b = col[np.argsort(m.reference[col, 1])][[2, 3]]
    x[[a, b], 1] = x[[b, a], 1]  # two sites of one column pass each other
    assert rp.crossed_columns(m, x) == 1


def test_edge_departure_of_a_bent_edge(strip):
    m = strip
    x = m.reference.copy()
    left = np.flatnonzero((np.abs(m.reference[:, 0]) < 1e-9) & (np.arange(m.n_sites) < m.n_body))
    assert rp.edge_departure(m, x) == 0.0
    x[left, 0] += 0.3 * np.sin(np.pi * m.reference[left, 1] / 6.0)
    assert rp.edge_departure(m, x) == pytest.approx(0.3)
    x[left, 0] = m.reference[left, 0] + 0.1 * m.reference[left, 1]  # sheared but straight
    assert rp.edge_departure(m, x) == pytest.approx(0.0, abs=1e-12)


def test_first_break_step_and_height(strip):
    m = strip
    nbh = m.neighbours
    bs = np.full(nbh.nnz, -1)
    assert all(np.isnan(rp.first_break(m, bs)))
    mid = 0.5 * (m.reference[nbh.rows] + m.reference[nbh.indices])
    low = np.flatnonzero((mid[:, 1] == 0.0) & (np.abs(mid[:, 0] - 5.5) < 1e-9))  # a bottom-edge bond, both ways
    bs[low] = 7
    top = np.flatnonzero((mid[:, 1] == 6.0) & (np.abs(mid[:, 0] - 2.5) < 1e-9))
    bs[top] = 12
    assert rp.first_break(m, bs) == (7.0, -1.0)
    assert rp.crack_duration(bs, m) == 5.0


def test_claims_name_real_measures_cases_and_tracked_sites():
    for name, claims in rp.CLAIMS.items():
        assert name in CASES
        for cl in claims:
            assert cl.quote and cl.figure.startswith("Fig")
            for c in cl.every_condition():
                assert c.measure.name in rp.MEASURES and c.op in rp.OPS
                assert c.versus is None or c.versus in CASES
                for k, v in c.measure.args:
                    if k in ("label", "a", "b"):
                        assert v in [t.label for t in CASES[name].tracked]
    # every catalogue case that stands for a paper figure states its claims
    paper = {n for n, c in CASES.items() if "beyond the paper" not in c.description}
    assert set(rp.CLAIMS) == paper


def test_verdicts_from_conditions():
    """reproduced: every condition holds; partly: the premise holds and some
    condition about the figure does; not: none about the figure holds;
    premise failed: the setup (a crack) never happened."""
    cl = rp.Claim("Fig. 0", "q", (claims._c("broken", ">", 0), claims._c("attached", "==", 0), claims._c("bulge", ">", 0.1)))
    assert [c.premise for c in cl.conditions] == [True, False, False]
    v = lambda holds: rp.Verdict("c", "r", cl, (0.0,) * 3, holds).verdict
    assert v((True, True, True)) == "reproduced"
    assert v((True, True, False)) == v((True, False, True)) == "partly"
    assert v((True, False, False)) == "not"  # the premise alone is no part of the figure
    assert v((False, True, True)) == v((False, False, False)) == "premise failed"
    cl2 = rp.Claim("Fig. 0", "q", (claims._c("r", "<", 0.5), claims._c("r", "<", 0.05, change_from=10)))
    v2 = lambda holds: rp.Verdict("c", "r", cl2, (0, 0), holds).verdict
    assert v2((False, True)) == "partly" and v2((False, False)) == "not" and v2((True, True)) == "reproduced"
    assert set(rp.VERDICTS) == {"reproduced", "partly", "not", "premise failed", "by construction"}


def test_readings_parse_apply_and_drop_where_they_change_nothing():
    name, d = rp.parse_reading("frame.rule=static,fracture.leader_bonds=false")
    assert d == {"frame.rule": "static", "fracture.leader_bonds": False}
    with pytest.raises(ValueError, match="unknown reading 'frame=x'.*accepted"):
        rp.parse_reading("frame=x")
    with pytest.raises(ValueError, match="'mirror'"):
        rp.parse_reading("frame.rule=mirror")
    shear = CASES["shear_square"]
    assert rp.apply_reading(shear, {"fracture.distance": "squared"}) == shear  # no fracture: no change
    assert rp.effective_reading(shear, {"fracture.distance": "squared", "neighbours.tie": "-x"}) == ()
    cn5 = CASES["tensile_rect_centred_cn5_fracture"]
    assert rp.effective_reading(cn5, {"neighbours.tie": "-x"}) == (("neighbours.tie", "-x"),)
    assert rp.apply_reading(cn5, {"neighbours.tie": "-x"}).neighbours.tie == "-x"


def test_reproduce_on_a_reduced_catalogue(tmp_path):
    res = reproduction_command.reproduce_to(tmp_path, cases=["shear_square_poisson_2g", "tensile_square_fracture", "shear_square_fracture"],
                                           readings=["default", "frame static"], progress=False)
    # the case a claim compares with is run too
    assert set(res.cases) == {"shear_square_poisson", "shear_square_poisson_2g", "shear_square_fracture",
                              "tensile_square_fracture"}
    with open(tmp_path / "reproduction.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == reproduction_page.CSV_COLUMNS
    n_conds = sum(len(cl.conditions) for n in res.cases for cl in rp.CLAIMS[n])
    assert len(rows) == 2 * n_conds
    assert {r["verdict"] for r in rows} <= set(rp.VERDICTS)
    assert {r["holds"] for r in rows} | {r["premise"] for r in rows} == {"true", "false"}
    # the threshold chosen here is named with the verdict at ±50 %; a stated one is not
    chosen = [r for r in rows if r["condition"] == "bulge@100 > 0.1"]
    assert chosen and all(r["unstated"].startswith("threshold 0.1 (chosen here): at 0.05 ") for r in chosen)
    assert not any(r["unstated"].startswith("threshold") for r in rows if r["premise"] == "true")
    for r in ("default", "frame static"):
        c = res.counts(r)
        assert sum(c.values()) == sum(len(rp.CLAIMS[n]) for n in res.cases)
    # square-lattice crack convexity: a crack with a flat edge under the default (the premise alone: not),
    # a bulge of 1.72 with the frame at rest (reproduced); the shear crack never opens by default
    conv = {r["reading"]: r for r in rows if "convexity" in r["claim"] and r["premise"] == "false"}
    assert conv["default"]["holds"] == "false" and conv["default"]["verdict"] == "not"
    assert conv["frame static"]["holds"] == "true" and conv["frame static"]["verdict"] == "reproduced"
    shear = {(r["reading"], r["condition"]): r for r in rows if r["case"] == "shear_square_fracture"}
    assert {r["verdict"] for (rd, _), r in shear.items() if rd == "default" and "Pseudoenergy" not in r["claim"]} == \
        {"premise failed"}
    assert shear[("default", "broken@114 > 0")]["value"] == "0"
    md = (tmp_path / "reproduction.md").read_text()
    page = html.unescape((tmp_path / "reproduction.html").read_text())
    assert "Claims no reading reproduces" in md and res.best_reading() in page
    for text in (md, page):  # both show the conditions one by one, the premise marked
        assert "premise failed" in text and "broken@114 > 0" in text and "✓" in text and "✗" in text
        assert "What the paper left open: thresholds" in text and "threshold +50 %" in text
    thumbs = sorted((tmp_path / "thumbs").glob("*.png"))
    assert thumbs and all(p.stat().st_size < 40_000 for p in thumbs)
    # the matrix's thumbnails are at least THUMBNAIL_WIDTH (400) pixels wide
    from matplotlib.image import imread

    from pbd_vs_fem.figures import THUMBNAIL_WIDTH

    assert all(imread(p).shape[1] >= THUMBNAIL_WIDTH >= 400 for p in thumbs)
    # a frame held at rest bends the crack edge: the measured bulge differs
    b = {v.reading: v.values for v in res.verdicts
         if v.case == "tensile_square_fracture" and "convexity" in v.claim.quote}
    assert abs(b["default"][1]) < 1e-9 < abs(b["frame static"][1])


def test_reproduce_command_refuses_an_unknown_reading_before_writing(tmp_path, capsys):
    from pbd_vs_fem.cli import main

    out = tmp_path / "r"
    assert main(["reproduce", "--out", str(out), "--readings", "frame.rule=mirror"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'mirror'" in err[0] and "accepted" in err[0]
    assert not out.exists()


def test_astm_pair_rows_and_the_gauss_seidel_step(monkeypatch):
    """The pair search on a small specimen (grip width 6): each variant gives
    the dog-bone's r and the rectangle's; Gauss-Seidel relaxes faster than
    Jacobi (nearer the fixed point, r = 1 for the symmetric rectangle)."""
    monkeypatch.setattr(pair, "PAIR_STEPS", (300, 600))
    monkeypatch.setattr(pair, "PAIR_VARIANTS", {
        "jacobi": ({}, "jacobi", lambda: pair._scaled_pair(0.2)),
        "gs": ({}, "gs+", lambda: pair._scaled_pair(0.2)),
    })
    rows = {r.variant: r for r in rp.astm_pair(jobs=1, progress=False)}
    assert set(rows) == {"jacobi", "gs"}
    j, g = rows["jacobi"], rows["gs"]
    assert 0 < j.r_rect < g.r_rect <= 1.0 + 1e-9
    assert j.r_dog < g.r_dog and j.r_dog < j.r_dog_late and g.r_dog < g.r_dog_late
    head, body = reproduction_page.pair_table(rows.values())
    assert len(body) == 2 and len(body[0]) == len(head)


def test_axial_profile_bins_are_lengths_not_spacings():
    """A step field u_x = 1 for x >= 5 gives the same profile on the square
    and the centred rectangular lattice (spacing 0.90): bins are lengths."""
    profiles = []
    for lat in (Lattice("square"), Lattice("centred_rectangular", a=1.0, b=1.5)):
        m = build_model(tensile(lat, 20.0, 6.0))
        x = m.reference.copy()
        x[:, 0] += np.where(m.reference[:, 0] >= 5.0 - 1e-9, 1.0, 0.0)
        profiles.append(rp.axial_profile(m, x))
    assert np.array_equal(profiles[0][:4], [0.0, 1.0, 1.0, 1.0])
    assert np.array_equal(profiles[1][:4], [0.0, 1.0, 1.0, 1.0])


def test_the_readings_that_change_verdicts_as_the_model_notes_say():
    """docs/model.md, 'Readings that do change verdicts': bonds broken at the
    figure's step (body-body pairs) and the bulge of the crack edge."""
    def measure(name, reading, m, step):
        case = rp.apply_reading(CASES[name], reading)
        run = rp.simulate(case, rp.run_length(CASES[name]), {step})
        return rp.M(m, step).of(run)

    shear = {r: measure("shear_square_fracture", d, "broken", 114) for r, d in (
        ("euclidean", {}), ("squared", {"fracture.distance": "squared"}),
        ("manhattan", {"fracture.distance": "manhattan"}), ("static", {"frame.rule": "static"}))}
    assert shear == {"euclidean": 0, "squared": 17, "manhattan": 17, "static": 17}
    cn5 = {r: measure("tensile_rect_centred_cn5_fracture", d, "broken", 63) for r, d in (
        ("default", {}), ("static", {"frame.rule": "static"}), ("-x", {"neighbours.tie": "-x"}))}
    assert cn5 == {"default": 0, "static": 30, "-x": 53}
    assert abs(measure("tensile_square_fracture", {}, "bulge", 100)) < 1e-9
    assert measure("tensile_square_fracture", {"frame.rule": "static"}, "bulge", 100) == pytest.approx(1.72, abs=5e-3)
    assert measure("tensile_honeycomb_fracture", {}, "bulge", 54) == pytest.approx(1.41, abs=5e-3)
    assert abs(measure("tensile_honeycomb_fracture", {"fracture.fictitious": "reference"}, "bulge", 54)) < 0.01


def test_the_astm_pair_at_the_papers_step_as_the_model_notes_say():
    """docs/model.md, 'The ASTM pair': r at step 2500 of the dog-bone and the
    rectangle, Jacobi with the copying frame and with the frame at rest."""
    r = {}
    for name in ("astm_square", "astm_square_rectangle"):
        for label, d in (("copy", {}), ("static", {"frame.rule": "static"})):
            run = rp.simulate(rp.apply_reading(CASES[name], d), 2500, {2500})
            r[name, label] = rp.M("r", 2500).of(run)
    assert r["astm_square", "copy"] == pytest.approx(0.0204, abs=5e-5)
    assert r["astm_square_rectangle", "copy"] == pytest.approx(0.0172, abs=5e-5)
    assert r["astm_square", "static"] == pytest.approx(9.93e-6, rel=1e-2)
    assert r["astm_square_rectangle", "static"] == pytest.approx(1.76e-4, rel=1e-2)


def test_a_frame_at_rest_brings_the_detached_central_site_back():
    """docs/model.md: j=214 of tensile_rect_centred_2g_fracture comes 99 %
    of the way back under the frame at rest, not at all under the default."""
    back = {}
    for label, d in (("copy", {}), ("static", {"frame.rule": "static"})):
        run = rp.simulate(rp.apply_reading(CASES["tensile_rect_centred_2g_fracture"], d), 150, {63})
        back[label] = rp.M("return", -1, (("label", "j=214"),)).of(run)
    assert back["copy"] == pytest.approx(0.0, abs=1e-9) and back["static"] == pytest.approx(0.992, abs=5e-3)


@pytest.mark.parametrize("pull", [1.0, -1.0])
def test_pe1_peak_place_is_the_most_strained_followers_place_along_the_pull(pull):
    """One follower moved off the reference: its four bonds change, each
    neighbour's one, so the PE1 peak is that site; its place is counted from
    the end away from the moving leaders."""
    case = Case(name="peak", description="t", shape=Rectangle(10.0, 4.0), steps=1,
                leaders=(LeaderRegion("held", Box(xmax=0.0) if pull > 0 else Box(xmin=10.0)),
                         LeaderRegion("pulled", Box(xmin=10.0) if pull > 0 else Box(xmax=0.0),
                                      Program(velocity=(0.1 * pull, 0.0), ramp_steps=1))))
    m = build_model(case)
    x = np.array(m.reference, dtype=float)
    j = int(np.argmin(np.hypot(x[: m.n_body, 0] - 7.0, x[: m.n_body, 1] - 2.0)))
    x[j] += [0.05, 0.02]
    place = rp.pe1_peak_place(m, x, np.zeros(m.neighbours.indices.size, bool))
    assert place == pytest.approx(0.7 if pull > 0 else 0.3, abs=1e-12)


def test_a_condition_against_another_case_compares_as_it_says(monkeypatch):
    """ratio: v op value * o; relative: |v - o| / |o| op value; difference:
    |v - o| op value; change_from: |v - v(step)| / |v(step)|."""
    monkeypatch.setitem(rp.MEASURES, "last_step", lambda run, step: run.last if step == -1 else step)

    def run(last):
        return rp.Run(case=None, model=None, positions={}, break_step=np.zeros(0, int),
                      tracked=np.zeros((1, 0, 2)), last=last, seconds=0.0)

    this, runs = run(6), {"other": run(4)}
    m = rp.M("last_step")
    assert rp.evaluate(rp.Cond(m, ">", 2.0, versus="other"), this, runs) == (6.0, False, 8.0)  # 6 > 2 * 4
    assert rp.evaluate(rp.Cond(m, "<", 2.0, versus="other"), this, runs) == (6.0, True, 8.0)
    assert rp.evaluate(rp.Cond(m, "<", 0.6, versus="other", compare="relative"), this, runs) == (0.5, True, 0.6)
    assert rp.evaluate(rp.Cond(m, ">=", 2.0, versus="other", compare="difference"), this, runs) == (2.0, True, 2.0)
    assert rp.evaluate(rp.Cond(m, ">", 1.9, change_from=2), this, runs) == (2.0, True, 1.9)  # |6 - 2| / 2


def test_tracked_cross_is_whether_the_lower_site_rises_above_the_other_by_the_step():
    """Figs 28-29's measure: 1 if tracked site a (below at rest) is above b
    at any step up to the given one, 0 otherwise; unknown labels refused."""
    from types import SimpleNamespace

    y_a = np.array([0.0, 0.5, 1.5, 0.8])  # rises above b (y = 1) at step 2 only, then falls back
    tracked = np.zeros((4, 2, 2))
    tracked[:, 0, 1], tracked[:, 1, 1] = y_a, 1.0
    case = SimpleNamespace(name="crossing", tracked=(SimpleNamespace(label="low"), SimpleNamespace(label="high")))
    run = rp.Run(case=case, model=None, positions={}, break_step=np.zeros(0, int), tracked=tracked, last=3, seconds=0.0)
    cross = rp.MEASURES["tracked_cross"]
    assert [cross(run, s, a="low", b="high") for s in (1, 2, 3, -1)] == [0.0, 1.0, 1.0, 1.0]
    assert cross(run, -1, a="high", b="low") == 1.0  # high is above low at steps 0, 1 and 3
    tracked[:, 0, 1] = 0.2
    assert cross(run, -1, a="low", b="high") == 0.0
    with pytest.raises(ValueError, match="tracks no site 'mid'; accepted: low, high"):
        cross(run, -1, a="mid", b="high")


def test_a_negative_step_counts_from_the_end_for_breaks_as_for_positions():
    """broken_at(-1) is the last step's set, as at(-1) is its positions: a
    condition read 'at the end' of a run that broke sees its broken bonds."""
    x = np.zeros((1, 2))
    run = rp.Run(case=None, model=None, positions={6: x, 10: x + 1}, break_step=np.array([-1, 3, 7]),
                 tracked=np.zeros((11, 0, 2)), last=10, seconds=0.0)
    assert run.broken_at(-1).tolist() == run.broken_at(10).tolist() == [False, True, True]
    assert run.broken_at(-4).tolist() == [False, True, True]  # step 7
    assert run.broken_at(-5).tolist() == [False, True, False]  # step 6
    assert run.step(None) == run.step(-1) == 10 and run.at(-1)[0, 0] == 1.0 and run.at(-5)[0, 0] == 0.0


@pytest.mark.parametrize("name, until, first", [("tensile_oblique_fracture", 200, 54), ("astm_rect_centred_cn5_fracture", 900, 880)])
def test_bonds_broken_at_the_end_of_a_run_that_breaks(name, until, first):
    """The catalogue's oblique tensile case breaks at step 54 and the centred
    ASTM case with k = 5 at step 880: read at the end (-1), both runs count
    the bonds broken by their last step, not none."""
    run = rp.simulate(CASES[name], until, ())
    assert rp.M("first_break_step").of(run) == first
    end = rp.M("broken", -1).of(run)
    assert end == rp.M("broken", until).of(run) > 0
    assert rp.M("broken", first - 1).of(run) == 0


def test_reproduce_on_a_dask_cluster_gives_the_local_verdicts():
    """--scheduler: the runs travel to a Dask worker and come back with the
    values a local run gives."""
    import distributed  # a test dependency: the matrix must run on Dask

    kw = dict(cases=["tensile_square_fracture"], readings=["default", "frame static"], progress=False)
    local = rp.reproduce(jobs=1, **kw)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cl:
        remote = rp.reproduce(scheduler=cl.scheduler_address, **kw)
    same = lambda vs: [(v.case, v.reading, tuple(np.nan_to_num(v.values, nan=-999.0)), v.verdict) for v in vs]
    assert same(remote.verdicts) == same(local.verdicts)


def test_the_command_says_its_wall_and_cpu_time(tmp_path):
    text = reproduction_command.reproduce_cli(tmp_path, readings=["default"], jobs=1, quick=True)
    first = text.splitlines()[0]
    wall, cpu = (float(first.split(" s wall")[0].rsplit(" ", 1)[1]), float(first.split(" s CPU")[0].rsplit(" ", 1)[1]))
    assert wall > 0 and cpu > 0
    assert "s wall" in (tmp_path / "reproduction.md").read_text()


def test_a_chosen_threshold_moved_by_half_its_departure_shows_whether_the_verdict_rests_on_it():
    """A threshold the sentence does not state (a bulge over 0.1, a neck
    under 0.98) is marked chosen; the verdict is recomputed with it moved by
    ±50 % of its departure from the undeformed value (0 for a bulge, 1 for a
    width ratio); stated ones (some bond broke, at least one attached) are not."""
    cl = rp.Claim("Fig. 0", "q", (claims._c("broken", ">", 0), claims._c("attached", ">=", 1),
                                  claims._c("bulge", ">", 0.1), claims._c("neck", "<", 0.98)))
    assert [c.chosen for c in cl.conditions] == [False, False, True, True]
    assert [rp.threshold_at(cl.conditions[2], f) for f in rp.SENSITIVITY] == pytest.approx([0.05, 0.15])
    assert [rp.threshold_at(cl.conditions[3], f) for f in rp.SENSITIVITY] == pytest.approx([0.99, 0.97])
    v = rp.Verdict("c", "r", cl, (3.0, 2.0, 0.12, 0.975), (True, True, True, True), (0.0, 1.0, 0.1, 0.98))
    assert v.verdict == "reproduced"
    sens = dict(v.sensitivity())
    assert [w for _, w in sens[2]] == ["reproduced", "partly"]  # a bulge of 0.12 is not over 0.15
    assert [w for _, w in sens[3]] == ["reproduced", "partly"]  # a neck of 0.975 is not under 0.97
    assert not v.robust
    firm = rp.Verdict("c", "r", cl, (3.0, 2.0, 0.5, 0.5), (True,) * 4, (0.0, 1.0, 0.1, 0.98))
    assert firm.robust and reproduction_page.unstated_text(cl.conditions[2], dict(firm.sensitivity())[2]) == \
        "threshold 0.1 (chosen here): at 0.05 reproduced, at 0.15 reproduced"
    assert reproduction_page.unstated_text(cl.conditions[0], ()) == ""


def test_every_measure_reads_the_same_at_minus_one_as_at_the_last_step_of_a_run_that_breaks():
    """tensile_square_fracture breaks: each measure, those of its tracked
    site included, gives at step -1 what it gives at the run's last step,
    and at -2 what it gives at the step before."""
    case = CASES["tensile_square_fracture"]
    last = rp.run_length(case)
    run = rp.simulate(case, last, {last - 1})
    site = (("label", case.tracked[0].label),)
    tracked = {"return", "reversals", "dy", "excursion", "first_move", "hesitation"}
    read = 0
    for name in set(rp.MEASURES) - {"tracked_cross"}:  # two tracked sites: its own test
        a = site if name in tracked else (("about", "centre"),) if name == "pe1_asymmetry" else ()
        for neg, pos in ((-1, last), (-2, last - 1)):
            if name == "pe2_near_leaders" and neg == -2:
                continue  # reads the step before too, which was not kept
            x, y = rp.M(name, neg, a).of(run), rp.M(name, pos, a).of(run)
            assert x == y or (np.isnan(x) and np.isnan(y)), (name, neg, x, y)
            read += bool(np.isfinite(x))
    assert read >= 20 and rp.M("broken", -1).of(run) > 0 and rp.M("attached", -1).of(run) == 0


def test_first_break_in_gauge_is_the_share_of_the_first_bonds_in_the_central_area(strip):
    """The strip's gauge section is its middle (x in [2.5, 7.5]): a first
    break at x = 1.5 lies outside it (0), one at x = 5.5 inside (1); later
    breaks do not count."""
    m = dataclasses.replace(strip, case=dataclasses.replace(strip.case, gauge=Box(xmin=2.5, xmax=7.5)))
    nbh = m.neighbours
    mid = 0.5 * (m.reference[nbh.rows] + m.reference[nbh.indices])
    bs = np.full(nbh.nnz, -1)
    assert np.isnan(rp.first_break_in_gauge(m, bs))
    bs[np.flatnonzero((np.abs(mid[:, 0] - 1.5) < 1e-9) & (mid[:, 1] == 3.0))] = 4
    bs[np.flatnonzero((np.abs(mid[:, 0] - 5.5) < 1e-9) & (mid[:, 1] == 3.0))] = 9
    assert rp.first_break_in_gauge(m, bs) == 0.0
    bs[bs == 9] = 2
    assert rp.first_break_in_gauge(m, bs) == 1.0


def test_another_reading_of_a_claims_words_is_shown_beside_its_verdict_and_not_counted(monkeypatch):
    """Fig. 30's 'top' read as the upper edge (the claim) and as the grip
    end (an alternative): each gets its verdict; the counts are the claim's."""
    monkeypatch.setitem(rp.MEASURES, "const", lambda run, step, c: float(c))
    cl = rp.Claim("Fig. 0", "q", (rp.Cond(rp.M("const", -1, (("c", 1),)), ">", 0, premise=True),
                                  rp.Cond(rp.M("const", -1, (("c", 0),)), ">", 0.5)),
                  (("another meaning", (rp.Cond(rp.M("const", -1, (("c", 0),)), "==", 0),)),))
    monkeypatch.setitem(rp.CLAIMS, "c", (cl,))
    run = rp.Run(case=None, model=None, positions={}, break_step=np.zeros(0, int), tracked=np.zeros((1, 0, 2)),
                 last=1, seconds=0.0)
    (v,) = rp.verdicts_for("c", "r", {"c": run})
    assert v.verdict == "not" and v.alternatives == (("another meaning", "reproduced", (0.0,)),)
    assert reproduction_page.words_text(v) == "reading another meaning: reproduced"
    fig30 = rp.CLAIMS["astm_rect_centred_cn5_fracture"][0]
    assert [c.measure.name for _, conds in fig30.alternatives for c in conds] == ["broken", "first_break_in_gauge"]


def test_the_unstated_column_names_the_readings_that_change_a_verdict_and_the_choices_not_varied():
    """Under the default, tensile_rect_centred_cn5_fracture never breaks
    (premise failed); the frame at rest reproduces it and the -x tie-break
    breaks it without reproducing it: both are named. Figs. 4-6 rest on
    choices no reading varies; da's form and the leader rows are variants,
    each named with its verdict."""
    from pbd_vs_fem.comparisons.studies.reproduction import Reproduction

    res = rp.reproduce(cases=["tensile_rect_centred_cn5_fracture", "shear_square_poisson"],
                       readings=["default", "frame static", "tie -x"], progress=False, jobs=1)
    rows = [dict(zip(reproduction_page.CSV_COLUMNS, r)) for r in reproduction_page.csv_rows(res)]
    fig14 = [r for r in rows if r["figure"] == "Fig. 14" and r["reading"] == "default"]
    assert fig14 and all(r["verdict"] == "premise failed" for r in fig14)
    assert all("other readings: frame static reproduced, tie -x not" in r["unstated"] for r in fig14)
    fig4 = [r for r in rows if r["figure"] == "Figs. 4-6"]
    assert fig4 and not any("not varied yet" in r["unstated"] for r in fig4)
    assert all("varied, da's form in the Poisson rule" in r["unstated"] for r in fig4 if r["reading"] == "default")
    # the leader rows are a variant now, tried under the default reading
    assert all("varied, which rows lead" in r["unstated"] for r in fig4 if r["reading"] == "default")
    assert isinstance(res, Reproduction) and "da's form" in reproduction_page.markdown(res)



def test_an_interrupted_reproduce_hands_on_the_readings_whose_runs_all_finished(monkeypatch, tmp_path):
    """Ctrl-C during the matrix: the readings whose runs had all finished
    come with the interrupt, their verdicts those of an uninterrupted run;
    the reading left unfinished is not among them."""
    from pbd_vs_fem.comparisons.studies.reproduction import runner

    readings = [rp.parse_reading("default"), rp.parse_reading("frame static")]
    kw = dict(cases=["shear_square"], readings=readings, jobs=1, progress=False, pair_study=False, variants=())
    whole = rp.reproduce(**kw)
    real = runner.run_jobs

    def last_job_interrupted(jobs_in, *a, **k):
        jobs_in = list(jobs_in)

        def interrupted(arg):
            raise KeyboardInterrupt

        return real(jobs_in[:-1] + [(interrupted, None)] if jobs_in else jobs_in, *a, **k)

    monkeypatch.setattr(runner, "run_jobs", last_job_interrupted)
    with pytest.raises(KeyboardInterrupt) as info:
        rp.reproduce(**kw)
    part = info.value.partial
    assert part is not None and 0 < len(part.readings) < len(readings)
    kept = {r for r, _ in part.readings}
    assert part.verdicts == tuple(v for v in whole.verdicts if v.reading in kept)
    # and the command's writer writes them (the CLI then marks the directory partial)
    def interrupted_study(**kw):
        err = KeyboardInterrupt()
        err.partial = part
        raise err

    monkeypatch.setattr(reproduction_command, "reproduce", interrupted_study)
    with pytest.raises(KeyboardInterrupt):
        reproduction_command.reproduce_to(tmp_path, thumbnails=False)
    rows = list(csv.DictReader((tmp_path / "reproduction.csv").open()))
    assert rows and {r["reading"] for r in rows} == kept
