"""The rebuilt calibration table: bulk tensor, pseudo-energy stiffness,
roller-grip ν, identifiability flags, resume keys."""

import math

import numpy as np
import pytest

from pbd_vs_fem.comparisons.measures.fit import NU_BOUNDS, NuFit, fit_nu
from pbd_vs_fem.comparisons.studies import calibration as cal
from pbd_vs_fem.comparisons.studies import roller
from pbd_vs_fem.comparisons.studies import sweep
from pbd_vs_fem.comparisons.studies import calibration_table

SMALL = cal.Specimen(12.0, 12.0)


@pytest.fixture(scope="module")
def square_rows():
    return cal.run_config(cal.Config("square", "cn", "barycentre"), SMALL)


def test_square_rows_carry_the_bulk_tensor_and_pe1_stiffness_separately(square_rows):
    for r in square_rows:
        assert (r["C11"], r["C22"], r["C12"], r["C66"]) == pytest.approx((1, 1, -1, 1), abs=1e-12)
        assert r["nu_bulk"] == pytest.approx(-1.0) and r["elastic_distance"] < 1e-12
        assert r["pseudo_energy_C11"] == pytest.approx(4.0) and r["pseudo_energy_C12"] == pytest.approx(0.0)
        assert r["a"] == 1.0 and r["specimen"] == SMALL.label
    by = {r["load"]: r for r in square_rows}
    # clamped tension: the clamps decide u_y = 0, the fit is exact at nu = 0
    assert by["tension_x"]["fit_status"] == "ok" and abs(by["tension_x"]["nu_fit"]) < 1e-3
    # shear runs to the search bound: flagged, no uncertainty
    assert by["shear"]["fit_status"] == "at bound" and math.isnan(by["shear"]["nu_fit_sigma"])


def test_componentwise_rule_gives_zero_roller_nu_at_both_angles(square_rows):
    # u_y has no source and one pinned row: it is 0 everywhere, rollers or not
    r = square_rows[0]
    for c in ("nu_roller", "nu_roller_90", "nu_roller_half", "nu_roller_2L"):
        assert abs(r[c]) < 1e-9, c


def test_poisson_roller_nu_grows_as_one_over_a_squared_and_K_a2_removes_it():
    cfg = cal.Config("square", "cn", "poisson", 0.01)
    n1 = roller.roller_nu(cfg, SMALL, axis=0)
    nh = roller.roller_nu(cfg, SMALL, axis=0, a=0.5)
    nk = roller.roller_nu(cfg, SMALL, axis=0, a=0.5, K=0.01 / 4)
    assert nh / n1 == pytest.approx(4.0, rel=0.15)
    assert nk / n1 == pytest.approx(1.0, rel=0.1)
    # and with the specimen: twice the side, about four times the ratio (da is relative to the half-height)
    assert roller.roller_nu(cfg, SMALL, axis=0, scale=2.0) / n1 == pytest.approx(4.0, rel=0.15)


def _fit_of(f):
    return fit_nu(f)


def test_nu_sigma_is_the_least_squares_standard_error_of_a_parabola():
    e0, c, nu0, M = 0.02, 3.0, 0.2, 101

    def err(nu):
        return math.sqrt(e0**2 + c * (nu - nu0) ** 2)

    fit = _fit_of(err)
    assert cal.nu_sigma(err, fit, M) == pytest.approx(e0 / math.sqrt((M - 1) * c), rel=1e-3)


def test_fit_status_flags():
    flat = _fit_of(lambda nu: 0.3)
    assert cal.fit_status(flat, 0.3) == "flat" and cal.nu_sigma(lambda nu: 0.3, flat, 10) == math.inf
    bound = _fit_of(lambda nu: 1.0 - nu)
    assert cal.fit_status(bound, 0.01) == "at bound"
    good = _fit_of(lambda nu: 0.2 + (nu - 0.1) ** 2)
    assert cal.fit_status(good, 0.2) == "no isotropic continuum fits"
    assert cal.fit_status(good, cal.FIT_FRACTION / 2) == "ok"


def test_resume_key_holds_the_specimen_and_refuses_another(tmp_path, square_rows):
    cfg = cal.Config("square", "cn", "barycentre")
    assert cal.row_key(square_rows[0]) == cfg.key(SMALL)
    assert cfg.key(SMALL) != cfg.key(cal.Specimen(24.0, 24.0))
    from pbd_vs_fem.io import write_text

    write_text(tmp_path / "calibration.csv", cal.rows_to_csv(square_rows))
    back = cal.read_rows(tmp_path / "calibration.csv")
    assert cal.row_key(back[0]) == cfg.key(SMALL)
    with pytest.raises(ValueError, match="another specimen"):
        cal.calibrate(tmp_path, configs=[cfg], progress=False, jobs=1)  # the default specimen is 24 x 24


def test_material_patterns_follow_the_numbers():
    from pbd_vs_fem.comparisons.measures.patterns import material_patterns

    def r(lattice, rule, load, **kw):
        base = {"lattice": lattice, "neighbourhood": "cn", "rule": rule, "K": kw.pop("K", 0.0), "load": load,
                "status": "ok", "fit_status": "ok", "elastic_distance": 0.0, "nu_bulk": -1.0, "C11": 1.0,
                "nu_roller": 0.0, "nu_roller_90": 0.0, "pseudo_energy_C11": 4.0, "pseudo_energy_C12": 0.0,
                "error_rms_lattice": 1e-3, "error_rms_model": 2e-3, "bulk_flags": "elastic"}
        base.update(kw)
        return base

    rows = [r("square", "barycentre", "tension_x"), r("square", "barycentre", "shear", fit_status="at bound"),
            r("rectangular", "barycentre", "tension_x", elastic_distance=0.2538),
            r("square", "poisson", "tension_x", K=0.01, nu_roller=2.0, nu_roller_half=8.0, nu_roller_2L=8.2,
              nu_roller_half_K_a2=1.95, bulk_flags="not reciprocal: D_xy != D_yx")]
    text = "\n".join(material_patterns(rows))
    assert "exactly a Navier operator (elastic distance < 1e-9) on square/cn" in text
    assert "reaches 0.254 (rectangular/cn)" in text
    assert "ν_roller = 0 (|ν| < 1e-9) in 2 of 2 barycentre configurations along x and 2 of 2 along y; 2 of" in text
    assert "4.00 times larger" in text and "K ∝ a² removes the resolution dependence" in text
    assert "1 of 1 shear rows at the search bound" in text and "1 of 1 configurations flagged not reciprocal" in text
    rows[3]["nu_roller_half_K_a2"] = 3.0
    assert "removes" not in "\n".join(material_patterns(rows))


def test_roller_case_scales_the_whole_specimen_and_its_gauge():
    """nu_roller_2L's specimen: both sides doubled, the gauge the middle half of each."""
    from pbd_vs_fem.geometry import Box, Rectangle

    cfg = cal.Config("square", "cn", "poisson", 0.01)
    for axis in (0, 1):
        case = roller.roller_case(cfg, cal.Specimen(12.0, 8.0), axis=axis, scale=2.0)
        assert case.shape == Rectangle(24.0, 16.0)
        assert case.gauge == Box(6.0, 18.0, 4.0, 12.0)
        pulled = case.leaders[2].program.displacement(1)
        assert pulled.tolist() == ([sweep.STRAIN * 24.0, 0.0] if axis == 0 else [0.0, sweep.STRAIN * 16.0])


def test_nu_sigma_takes_a_central_difference():
    """With e^2 = e0^2 + c x^2 + d x^3 + q x^4 (x = nu - nu0, positive for
    d^2 < 4 c q) the central difference of +-SIGMA_STEP at the minimum gives
    the curvature 2 c + 2 q step^2, the cubic term cancelling; a one-sided
    difference would add 2 d step (here 13 %)."""
    e0, c, d, q, nu0, M = 0.02, 3.0, 40.0, 400.0, 0.2, 101

    def err(nu):
        x = nu - nu0
        return math.sqrt(e0**2 + c * x**2 + d * x**3 + q * x**4)

    fit = _fit_of(err)
    assert fit.nu == pytest.approx(nu0, abs=1e-5)
    curv = 2 * c + 2 * q * cal.SIGMA_STEP**2
    assert cal.nu_sigma(err, fit, M) == pytest.approx(e0 * math.sqrt(2.0 / ((M - 1) * curv)), rel=2e-3)


def test_the_configuration_table_shows_each_rows_values_and_K_only_for_poisson(square_rows):
    rows = [dict(square_rows[0]), dict(square_rows[0], rule="poisson", K=0.01)]
    lines = calibration_table.config_table_markdown(rows).splitlines()
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    assert head == [h for _, h in calibration_table.CONFIG_TABLE] and len(lines) == 4
    bary, pois = ([c.strip() for c in line.strip("|").split("|")] for line in lines[2:])
    col = dict(zip(head, bary))
    assert (col["lattice"], col["rule"], col["K"], col["C11"], col["C12"], col["ν_bulk"]) == (
        "square", "barycentre", "", "1", "-1", "-1")
    assert dict(zip(head, pois))["K"] == "0.01" and dict(zip(head, pois))["C11"] == "1"
