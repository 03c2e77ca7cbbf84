"""The lateral measures: axial and lateral error on their own scales, the
neck at mid-span, the nominal strain and the FEM's regime."""

import numpy as np
import pytest

from pbd_vs_fem import pbd
from pbd_vs_fem.catalogue import CASES, get_case
from pbd_vs_fem.comparisons.measures import engines
from pbd_vs_fem.comparisons.measures import lateral as lt
from pbd_vs_fem.comparisons.studies.compare import compare_case
from pbd_vs_fem.comparisons.outputs.comparison import table_text
from pbd_vs_fem.comparisons.measures.fields import follower_field, follower_mask


def _uniform(e, nu):
    """u = (e x, -nu e y): a uniform strain."""
    return lambda p: np.column_stack([e * p[:, 0], -nu * e * p[:, 1]])


def _metrics(case, u_pbd_of, u_fem_of):
    """`lateral_metrics` of `case` with the PBD sites displaced by
    `u_pbd_of` and the FEM field `u_fem_of` (functions of points)."""
    m = pbd.build_model(case)
    ref, kind = np.asarray(m.reference, dtype=float), np.asarray(m.kind)
    pos = ref + u_pbd_of(ref)
    f = follower_field(ref, pos, kind)
    return lt.lateral_metrics(case, ref, pos, kind, m.leader_region, f.u, u_fem_of(f.points), u_fem_of,
                              case.leader_displacements(case.steps), 0)


def test_a_uniform_strain_necks_by_one_minus_nu_e_and_has_no_error_against_itself(strip_case):
    case = strip_case(width=40.0, height=8.0, d=0.4)
    e, nu = 0.01, 0.3
    got = _metrics(case, _uniform(e, nu), _uniform(e, nu))
    assert got["neck_ratio_pbd"] == pytest.approx(1 - nu * e, abs=1e-14)
    assert got["neck_ratio_fem"] == pytest.approx(1 - nu * e, abs=1e-14)
    assert got["error_rms_axial"] == pytest.approx(0.0, abs=1e-12)
    assert got["error_rms_lateral"] == pytest.approx(0.0, abs=1e-12)
    # the neck is read at the column x = 20 (sites y = 0..8) and the outline there
    assert got["neck_section"] == 20.0


def test_a_known_lateral_offset_gives_its_lateral_error_and_no_axial_one(strip_case):
    case = strip_case(width=40.0, height=8.0, d=0.4)
    e, nu, delta = 0.01, 0.3, 0.002
    fem = _uniform(e, nu)
    got = _metrics(case, lambda p: fem(p) + [0.0, delta], fem)
    m = pbd.build_model(case)
    y = np.asarray(m.reference)[follower_mask(m.kind), 1]
    assert got["error_rms_lateral"] == pytest.approx(delta / np.sqrt(np.mean((nu * e * y) ** 2)), rel=1e-12)
    assert got["error_rms_axial"] == pytest.approx(0.0, abs=1e-12)
    # a translation keeps the width: the neck is the same as without it
    assert got["neck_ratio_pbd"] == pytest.approx(1 - nu * e, abs=1e-14)


def test_a_rigid_translation_leaves_the_neck_ratio_one(strip_case):
    case = strip_case()
    shift = lambda p: np.tile([3.0, -7.0], (len(p), 1))  # noqa: E731
    got = _metrics(case, shift, shift)
    assert got["neck_ratio_pbd"] == pytest.approx(1.0, abs=1e-14)
    assert got["neck_ratio_fem"] == pytest.approx(1.0, abs=1e-14)


def test_a_fem_without_lateral_field_gives_no_lateral_error_and_says_why():
    u_fem = np.column_stack([np.linspace(0.0, 1.0, 9), np.zeros(9)])
    u_pbd = u_fem + [0.0, 0.01]
    got = lt.component_errors(u_pbd, u_fem, axis=0)
    assert got["error_rms_lateral"] is None and "zero" in got["error_rms_lateral_note"]
    assert got["error_rms_axial"] == pytest.approx(0.0, abs=1e-12)
    # loaded along y, the components swap roles
    swapped = lt.component_errors(u_pbd[:, ::-1], u_fem[:, ::-1], axis=1)
    assert swapped["error_rms_lateral"] is None and swapped["error_rms_axial"] == 0.0


def test_section_ends_of_the_dog_bone_at_its_gauge_centre():
    case = get_case("astm_square")
    g = case.gauge
    x = 0.5 * (g.xmin + g.xmax)
    ends = lt.section_ends(case.shape.polygon(), x, 0)
    half = float(case.shape.half_width(x))
    assert ends[:, 0] == pytest.approx([x, x])
    assert ends[:, 1] == pytest.approx([15.0 - half, 15.0 + half], abs=1e-9)


def test_nominal_strain_of_astm_square_is_the_pull_over_the_grips_sites_gap():
    case = get_case("astm_square")
    m = pbd.build_model(case)
    ref, kind, region = np.asarray(m.reference), np.asarray(m.kind), np.asarray(m.leader_region)
    sites = [ref[(kind == 0) & (region == r)] for r in range(2)]
    strain, gap, why = lt.nominal_strain(sites, case.leader_displacements(case.steps))
    # left grip's sites end at x = 39, right grip's begin at x = 222; the pull is 375
    assert why is None and gap == 183.0
    assert strain == pytest.approx(375.0 / 183.0, rel=1e-12)
    assert strain == pytest.approx(375.0 / 182.0, rel=0.01)  # the paper's "182 between the grips"


def test_nominal_strain_names_why_one_region_has_none():
    strain, gap, why = lt.nominal_strain([np.zeros((3, 2))], np.array([[1.0, 0.0]]))
    assert strain is None and gap is None and "one leader region" in why
    # a shear: the rows 16 apart, the top moved by 10 along them
    rows = [np.column_stack([np.arange(5.0), np.zeros(5)]), np.column_stack([np.arange(5.0), np.full(5, 16.0)])]
    assert lt.nominal_strain(rows, np.array([[0.0, 0.0], [10.0, 0.0]]))[:2] == (10.0 / 16.0, 16.0)


def test_the_regime_is_a_linearisation_beyond_the_small_strain_limit():
    assert lt.fem_regime("linear", 0.01, "c")[0] == "small strain"
    assert lt.fem_regime("linear", lt.SMALL_STRAIN_LIMIT, "c")[0] == "small strain"
    regime, said = lt.fem_regime("linear", 2.05, "astm_square")
    assert regime == "linearisation" and "pbd-vs-fem compare astm_square --model neo-hookean" in said
    assert lt.fem_regime("neo-hookean", 2.05, "c")[0] == "finite strain"
    assert lt.fem_regime("linear", None, "c")[0] == "unknown"


def test_linear_and_neo_hookean_contractions_differ_in_proportion_to_the_strain(strip_case):
    """The reason for `SMALL_STRAIN_LIMIT`: on a clamped strip the relative
    difference of the mid-span contraction, linear against neo-Hookean FEM,
    is c·ε with one c (0.54 at ν = 0.3, plane stress) over a decade of ε."""
    width, height = 20.0, 5.0
    ends = np.array([[width / 2, 0.0], [width / 2, height]])
    rel = {}
    for e in (0.01, 0.02, 0.08):
        case = strip_case(width=width, height=height, d=e * width, h=1.0)
        w = {}
        for model in ("linear", "neo-hookean"):
            u = engines.fem_solve_case(case, model=model).displacement_at(ends)
            w[model] = u[1, 1] - u[0, 1]
        rel[e] = (w["linear"] / w["neo-hookean"] - 1.0) / e
    assert rel[0.02] == pytest.approx(rel[0.01], rel=0.02)
    assert rel[0.08] == pytest.approx(rel[0.01], rel=0.05)
    assert 0.2 < rel[0.01] < 2.0  # of the order of the strain itself
    # at the limit the linear contraction is already off by a few percent
    assert 0.01 < rel[0.01] * lt.SMALL_STRAIN_LIMIT < 0.1


def test_compare_reports_the_lateral_measures_of_a_strip(strip_case):
    """Barycentre on a clamped strip: u_y = 0 exactly (a Tutte embedding),
    so its lateral error is the whole FEM lateral field (1) and it does
    not neck, while FEM at ν = 0.3 does, by about ν ε (0.3015 ε here)."""
    case = strip_case(width=40.0, height=8.0, d=0.4, h=1.0)
    m = compare_case(case, lag=False).metrics
    eps = 0.4 / 40.0  # the leader columns x = 0 and x = 40
    assert m["nominal_strain"] == pytest.approx(eps, rel=1e-12) and m["nominal_gap"] == 40.0
    assert m["fem_regime"] == "small strain"
    assert m["error_rms_lateral"] == pytest.approx(1.0, abs=1e-9)
    assert 0.0 < m["error_rms_axial"] < 0.1
    assert m["neck_ratio_pbd"] == pytest.approx(1.0, abs=1e-12)
    assert 1 - 0.4 * eps < m["neck_ratio_fem"] < 1 - 0.2 * eps
    assert "FEM regime" in table_text(m)


def test_compare_says_linear_fem_is_a_linearisation_of_the_shear_case():
    case = get_case("shear_square_poisson")
    m = compare_case(case, lag=False).metrics
    assert m["nominal_strain"] == pytest.approx(10.0 / 16.0)
    assert m["fem_regime"] == "linearisation"
    assert "--model neo-hookean" in table_text(m)
    # the Poisson rule moves the sites across: a lateral error that is neither 0 nor the whole field
    assert 0.0 < m["error_rms_lateral"] < 10.0 and m["error_rms_lateral"] != pytest.approx(1.0, abs=1e-6)
    assert 0.0 < m["neck_ratio_fem"] < 2.0 and 0.0 < m["neck_ratio_pbd"] < 2.0


def test_the_published_neo_hookean_lateral_numbers_are_recomputed():
    import json
    from pathlib import Path

    from pbd_vs_fem.comparisons.outputs import numbers as nb

    published = json.loads((Path(__file__).resolve().parents[2] / "docs" / "numbers.json").read_text(encoding="utf-8"))
    got = nb.astm_finite_strain_numbers(get_case(nb.ASTM_CASE))
    assert set(got) == {k for k in published if k.startswith("astm_neo_hookean.")}
    for k, e in got.items():
        assert e["value"] == pytest.approx(published[k]["value"], rel=1e-4, abs=1e-9), k
    # neo-Hookean FEM narrows the gauge, but by less than linear FEM does at the same pull
    assert published["astm.neck_ratio_fem"]["value"] < got["astm_neo_hookean.neck_ratio_fem"]["value"] < 1.0


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_catalogue_case_has_a_neck_section_and_says_its_nominal_strain(name):
    """Every lattice of the catalogue (staggered columns included) finds two
    ends of its mid-span section, and the reference state necks by nothing;
    a nominal strain is given, or why there is none (one leader region)."""
    case = get_case(name)
    zero = lambda p: np.zeros((len(p), 2))  # noqa: E731
    got = _metrics(case, zero, zero)
    assert got["neck_ratio_pbd"] == 1.0 and got["neck_ratio_fem"] == 1.0
    if len(case.leaders) == 1:
        assert got["nominal_strain"] is None and "one leader region" in got["nominal_strain_note"]
        assert got["fem_regime"] == "unknown"
    else:
        assert got["nominal_strain"] == pytest.approx(case.max_leader_displacement() / got["nominal_gap"])
        small = got["nominal_strain"] <= lt.SMALL_STRAIN_LIMIT
        expected = "finite strain" if case.fem.model != "linear" else "small strain" if small else "linearisation"
        assert got["fem_regime"] == expected
