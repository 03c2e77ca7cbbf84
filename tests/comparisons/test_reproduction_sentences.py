"""Claims aimed at the paper's sentences: the measures they read (islands,
PE1 symmetry, hesitation, interpenetration, the step before the first
break) on configurations with known answers, claims true by
construction, the classification of those no reading reproduces, and the
variants of the choices no reading varies."""

import numpy as np
import pytest

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program
from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.comparisons.outputs import reproduction_command, reproduction_page
from pbd_vs_fem.comparisons.studies import reproduction as rp
from pbd_vs_fem.comparisons.studies.reproduction import claims
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import build_model


@pytest.fixture(scope="module")
def strip():
    """10 x 6 square strip, left column held, right column pulled."""
    w, h = 10.0, 6.0
    return build_model(Case(
        name="t", description="", shape=Rectangle(w, h), lattice=Lattice("square"),
        leaders=(LeaderRegion("left", Box(xmax=1e-6)), LeaderRegion("right", Box(xmin=w - 0.5), Program((0.5, 0.0), 10))),
    ))


def _cut(m, xc):
    """Every bond crossing the vertical line x = xc, broken."""
    nbh = m.neighbours
    side = m.reference[:, 0] > xc
    return side[nbh.rows] != side[nbh.indices]


def test_follower_islands_are_the_pieces_of_the_followers_intact_bonds(strip):
    """Uncut, the strip's followers are one island; cut between x = 4 and 5,
    two; leaders do not join islands: a cut next to the pulled column
    leaves the followers one island. Read as gaps, a piece moved 3 units off
    opens a gap that intact bonds do not see."""
    m = strip
    none = np.zeros(m.neighbours.nnz, bool)
    assert rp.follower_islands(m, none) == 1
    assert rp.follower_islands(m, _cut(m, 4.5)) == 2
    assert rp.follower_islands(m, _cut(m, 4.5) | _cut(m, 6.5)) == 3
    assert rp.follower_islands(m, _cut(m, 9.5)) == 1
    x = m.reference.copy()
    x[m.reference[:, 0] > 4.5, 0] += 3.0
    assert rp.follower_islands(m, none, x) == 1
    assert rp.follower_islands(m, none, x, stretch=2.0) == 2
    x = m.reference * [1.5, 1.0]  # a uniform stretch opens no gap
    assert rp.follower_islands(m, none, x, stretch=2.0) == 1


def test_pe1_asymmetry_under_a_reflection_and_a_half_turn(strip):
    """u_x = 0.05 y^2 makes PE1 a function of y alone: symmetric about the
    vertical axis (0), not under a half-turn (which maps y to 6 - y). No
    strain: no PE1 to compare (nan)."""
    m = strip
    none = np.zeros(m.neighbours.nnz, bool)
    x = m.reference.copy()
    x[:, 0] += 0.05 * m.reference[:, 1] ** 2
    assert rp.pe1_asymmetry(m, x, none, "vertical axis") == pytest.approx(0.0, abs=1e-12)
    assert rp.pe1_asymmetry(m, x, none, "centre") > 0.3
    y = m.reference.copy()
    y[:, 0] += np.where(m.reference[:, 0] < 5, 0.05 * m.reference[:, 1] ** 2, 0.0)  # strained on the left only
    assert rp.pe1_asymmetry(m, y, none, "vertical axis") > 0.5
    assert np.isnan(rp.pe1_asymmetry(m, m.reference, none, "centre"))
    with pytest.raises(ValueError, match="accepted: vertical axis"):
        rp.pe1_asymmetry(m, x, none, "diagonal")


def test_hesitation_is_the_dwell_at_the_peak():
    assert rp.hesitation([0, 1, 2, 3, 4, 5, 4, 3, 2, 1], 0) == 1  # a sharp peak
    assert rp.hesitation([0, 1, 2, 3, 4, 5, 5, 5, 5, 5, 4, 3, 2], 0) == 5  # five steps at the peak
    assert rp.hesitation([10, 9, 8, 7.9, 7.95, 9], 10) == 3  # a dip dwells too: 8, 7.9, 7.95 within 0.35
    assert np.isnan(rp.hesitation([0, 1, 2, 3], 0))  # still rising at the end: no peak in the run
    assert np.isnan(rp.hesitation([1, 1, 1], 1))


def test_closest_pair_is_zero_where_two_particles_share_a_spot(strip):
    m = strip
    assert rp.closest_pair(m, m.reference) == pytest.approx(1.0)
    x = m.reference.copy()
    x[3] = x[4] + [0.05, 0.0]
    assert rp.closest_pair(m, x) == pytest.approx(0.05)


def test_the_stress_pattern_before_fracture_is_read_at_the_step_before_the_runs_first_break():
    """tensile_square_fracture first breaks at step 28: a run keeps step 27
    unasked, and a measure read 'before break' reads it; a run that never
    breaks has no such step (nan)."""
    case = CASES["tensile_square_fracture"]
    run = rp.simulate(case, 60, ())
    first = int(rp.M("first_break_step").of(run))
    assert first == 28 and run.step(rp.BEFORE_BREAK) == first - 1 and first - 1 in run.positions
    asked = rp.simulate(case, 60, (first - 1,))
    np.testing.assert_array_equal(run.at(rp.BEFORE_BREAK), asked.at(first - 1))
    assert rp.M("pe1_peak_place", rp.BEFORE_BREAK).of(run) == rp.M("pe1_peak_place", first - 1).of(asked)
    assert rp.M("broken", rp.BEFORE_BREAK).of(run) == 0 < rp.M("broken", first).of(run)
    whole = rp.simulate(CASES["shear_square_fracture"], 20, ())
    assert np.isnan(rp.M("pe1_peak_place", rp.BEFORE_BREAK).of(whole))
    assert rp.M("pe1_peak_place", rp.BEFORE_BREAK).label() == "pe1_peak_place@before break"


def test_a_claim_true_by_construction_is_counted_apart_and_is_no_evidence():
    """Fig. 6's delay holds for any Jacobi step: where it holds its verdict
    is 'by construction', counted apart, not among the claims never
    reproduced, and it does not decide its case's cell."""
    from pbd_vs_fem.comparisons.studies.reproduction import Reproduction

    prop = rp.Claim("Fig. 0", "p", (claims._c("first_move", ">", 1.0),), by_construction="any Jacobi step")
    plain = rp.Claim("Fig. 0", "q", (claims._c("bulge", ">", 0.1),))
    vs = (rp.Verdict("c", "r", prop, (3.0,), (True,)), rp.Verdict("c", "r", plain, (0.0,), (False,)),
          rp.Verdict("d", "r", prop, (3.0,), (True,)))
    assert [v.verdict for v in vs] == ["by construction", "not", "by construction"]
    assert rp.Verdict("c", "r", prop, (1.0,), (False,)).verdict == "not"  # failing it would be news
    res = Reproduction(vs, (("r", {}),), ("c", "d"), {}, 0.0, 1)
    assert res.counts("r") == {"reproduced": 0, "partly": 0, "not": 1, "premise failed": 0, "by construction": 2}
    assert res.never_reproduced() == [("c", plain)]
    assert res.cell("c", "r") == "not" and res.cell("d", "r") == "by construction"
    fig6 = [cl for cl in rp.CLAIMS["shear_square_poisson"] if cl.figure == "Fig. 6"]
    assert fig6 and fig6[0].by_construction


def test_each_claim_says_why_it_may_not_be_reproduced_in_a_known_kind():
    with pytest.raises(ValueError, match="accepted: underspecified, does not hold, not tried"):
        rp.Claim("Fig. 0", "q", (), why_not=("odd", "x"))
    kinds = {cl.why_not[0] for cls in rp.CLAIMS.values() for cl in cls if cl.why_not}
    assert kinds <= set(rp.WHY_NOT) and len(kinds) == 3
    assert not any(cl.why_not and cl.by_construction for cls in rp.CLAIMS.values() for cl in cls)


def test_fig15_compares_its_attached_followers_with_the_square_and_second_gradient_cases(monkeypatch):
    """'a different number of detached followers': the hexagonal case's
    attached count against each earlier tensile case's; equal to one of
    them, the claim is only partly reproduced."""
    (fig15,) = rp.CLAIMS["tensile_hexagonal_fracture"]
    assert {c.versus for c in fig15.conditions} == {None, "tensile_square_fracture", "tensile_rect_centred_2g_fracture"}
    counts = {"hex": 7.0, "tensile_square_fracture": 0.0, "tensile_rect_centred_2g_fracture": 7.0}
    monkeypatch.setitem(rp.MEASURES, "attached", lambda run, step: counts[run.case])
    monkeypatch.setitem(rp.MEASURES, "broken", lambda run, step: 5.0)
    fake = lambda n: rp.Run(case=n, model=None, positions={}, break_step=np.zeros(0, int), tracked=np.zeros((1, 0, 2)),
                            last=80, seconds=0.0)
    runs = {"tensile_hexagonal_fracture": fake("hex")} | {n: fake(n) for n in counts if n != "hex"}
    (v,) = rp.verdicts_for("tensile_hexagonal_fracture", "r", runs)
    assert v.holds == (True, True, True, False) and v.verdict == "partly"
    counts["tensile_rect_centred_2g_fracture"] = 14.0
    (v,) = rp.verdicts_for("tensile_hexagonal_fracture", "r", runs)
    assert v.verdict == "reproduced"


def test_a_square_specimen_resized_keeps_its_top_edge_leading():
    """The shear specimens at 25 x 25: the top band of leaders moves up with
    the edge (one row, on both lattices), the bottom band stays."""
    for name, n_top in (("shear_square", 26), ("shear_honeycomb", 15)):
        m = build_model(rp.resized_square(CASES[name], 25.0))
        ref, reg = m.reference[: m.n_body], np.asarray(m.leader_region[: m.n_body])
        assert ref[:, 1].max() == pytest.approx(25.0)
        assert np.allclose(ref[reg == 1, 1], 25.0) and (reg == 1).sum() == n_top
        assert np.allclose(ref[reg == 0, 1], 0.0)
    with pytest.raises(ValueError, match="accepted: a square Rectangle"):
        rp.resized_square(CASES["astm_square"], 25.0)


def test_a_variant_recomputes_the_claims_that_read_a_case_it_changes(tmp_path):
    """The Poisson K doubled changes shear_square_poisson and its
    second-gradient twin: Fig. 8's claim (which reads both) and Figs. 4-6's
    are recomputed; j=133's dy is linear in K (twice the default's); the
    CSV names the variant's verdict and the markdown tabulates it."""
    res = reproduction_command.reproduce_to(tmp_path, cases=["shear_square_poisson_2g"], readings=["default"],
                                           progress=False, thumbnails=False, variants=["Poisson K x 2"])
    got = {(v.case, v.claim.figure): v for name, v in res.variants}
    assert set(got) == {("shear_square_poisson", "Figs. 4-6"), ("shear_square_poisson", "Fig. 6"),
                        ("shear_square_poisson_2g", "Fig. 8")}
    base = {(v.case, v.claim.figure): v for v in res.verdicts}
    assert got[("shear_square_poisson", "Figs. 4-6")].values[0] == pytest.approx(
        2 * base[("shear_square_poisson", "Figs. 4-6")].values[0], rel=1e-6)
    rows = [dict(zip(reproduction_page.CSV_COLUMNS, r)) for r in reproduction_page.csv_rows(res)]
    fig8 = [r for r in rows if r["figure"] == "Fig. 8"]
    assert fig8 and all("varied, the Poisson K" in r["unstated"] for r in fig8)
    assert "What the paper left open: choices varied" in (tmp_path / "reproduction.md").read_text()
    with pytest.raises(ValueError, match="unknown variants"):
        rp.reproduce(cases=["shear_square"], readings=["default"], variants=["odd"], progress=False, jobs=1)


def test_the_matrix_marks_a_claim_true_by_construction():
    from pbd_vs_fem.comparisons.studies.reproduction import Reproduction

    prop = rp.Claim("Fig. 0", "p", (claims._c("first_move", ">", 1.0),), by_construction="any Jacobi step")
    plain = rp.Claim("Fig. 0", "q", (claims._c("bulge", ">", 0.1),))
    res = Reproduction((rp.Verdict("shear_square", "default", prop, (3.0,), (True,)),
                        rp.Verdict("shear_square", "default", plain, (0.5,), (True,))),
                       (("default", {}),), ("shear_square",), {}, 0.0, 1)
    md = reproduction_page.markdown(res)
    assert "| shear_square | reproduced (by construction: 3✓ / 0.5✓) |" in md
    assert "## Claims true by construction" in md and "any Jacobi step" in md
    assert "by construction" in reproduction_page.html_page(res)


def test_which_row_of_the_poisson_shear_moves_is_varied_and_mirrors_the_tracked_pair():
    """The bottom row moving instead of the top: the layout mirrored about
    the mid-line (where da changes sign), so the tracked pair's dy swap with
    their signs flipped (j=133 reads what j=4 read, negated) and the
    verdict of Figs. 4-6 stays "partly" either way."""
    case = CASES["shear_square_poisson"]
    alt = rp.swapped_shear_rows(case)
    assert [r.program for r in alt.leaders] == [r.program for r in reversed(case.leaders)]
    assert [r.region for r in alt.leaders] == [r.region for r in case.leaders]
    with pytest.raises(ValueError, match="accepted: \\('bottom', 'top'\\)"):
        rp.swapped_shear_rows(CASES["astm_square"])
    res = rp.reproduce(cases=["shear_square_poisson"], readings=["default"], progress=False, jobs=1,
                       variants=["bottom row moves"])
    base = {(v.case, v.claim.figure): v for v in res.verdicts}
    got = {(v.case, v.claim.figure): v for name, v in res.variants}
    b, v = base[("shear_square_poisson", "Figs. 4-6")], got[("shear_square_poisson", "Figs. 4-6")]
    assert v.values == pytest.approx((-b.values[1], -b.values[0]), rel=1e-9)
    assert b.verdict == v.verdict == "partly"
