"""The elastic rule in the calibration: the rule that is a material reads
its own ν under roller grips on single-column ends, beside the rules that
are not materials."""

import math

import pytest

from pbd_vs_fem.comparisons.studies import calibration as cal
from pbd_vs_fem.comparisons.studies import roller
from pbd_vs_fem.comparisons.studies.calibration_table import calibration_markdown
from pbd_vs_fem.comparisons.studies.sweep import LATTICE_PARAMS, Config, Specimen, sweep
from pbd_vs_fem.pbd.rules import ELASTIC_NU

SIDE = 12.0
SPECIMEN = Specimen(SIDE, SIDE)


@pytest.mark.parametrize("lattice", ["square", "rectangular"])
def test_on_straight_end_columns_the_elastic_rule_reads_its_nu_exactly(lattice):
    # the rule is P1 elasticity on the lattice's triangles: uniaxial stress
    # (u_x = eps x, u_y = -nu eps y) is affine, so every triangle holds it
    # exactly, the free edges are traction-free under it and the end columns
    # prescribe u_x of that field: it is the fixed point, at every spacing
    a = LATTICE_PARAMS[lattice].a
    for spacing in (a, a / 2):
        nu, why = roller.roller_result(Config(lattice, "cn", "elastic"), SPECIMEN, axis=0, a=spacing, column=True)
        assert why == "ok" and nu == pytest.approx(ELASTIC_NU, abs=1e-9), (spacing, nu, why)


@pytest.mark.parametrize("lattice", ["centred_rectangular", "hexagonal", "honeycomb"])
def test_on_staggered_end_columns_it_reads_its_nu_to_the_discretisation(lattice):
    # the end column holds every other row; the rows between begin up to a
    # spacing inside it: a boundary layer about a deep at each end of a
    # specimen of side L moves the gauge's strains by O(a / L), so
    # |nu_roller - nu| <= 0.25 a / L (measured: 0.08 to 0.12 a / L on the
    # 12- and 24-unit squares), and it shrinks with a
    a = LATTICE_PARAMS[lattice].a
    dev = []
    for spacing in (a, a / 2):
        nu, why = roller.roller_result(Config(lattice, "cn", "elastic"), SPECIMEN, axis=0, a=spacing, column=True)
        assert why == "ok", why
        dev.append(abs(nu - ELASTIC_NU))
        assert dev[-1] <= 0.25 * spacing / SIDE, (spacing, nu)
    assert dev[1] < 0.75 * dev[0], dev


def test_band_grips_hold_a_strain_free_block_that_lowers_even_a_materials_reading():
    # the sweep's roller bands are BAND deep: two columns at one u_x each end
    nu_band, _ = roller.roller_result(Config("square", "cn", "elastic"), SPECIMEN, axis=0)
    nu_col, _ = roller.roller_result(Config("square", "cn", "elastic"), SPECIMEN, axis=0, column=True)
    assert nu_band < ELASTIC_NU - 0.01 and nu_col == pytest.approx(ELASTIC_NU, abs=1e-9)


def test_a_staircase_end_has_no_column_and_says_so():
    # the oblique lattice's rows are offset by b cos(75 deg): on the
    # 24-unit square turned by 30 degrees one site lies within COLUMN a of an end
    nu, why = roller.roller_result(Config("oblique", "cn", "elastic"), Specimen(24.0, 24.0), axis=0, angle=30,
                                   column=True)
    assert math.isnan(nu) and why.startswith("no end column")


def test_the_sweep_holds_the_elastic_rule_beside_the_paper_rules():
    full = sweep()
    elastic = [c for c in full if c.rule == "elastic" and not c.finite_strain]
    assert sorted(c.lattice for c in elastic) == sorted(LATTICE_PARAMS) and {c.neighbourhood for c in elastic} == {"cn"}
    assert any(c.rule == "elastic" for c in sweep(quick=True))
    rows = cal.run_config(Config("square", "cn", "elastic"), SPECIMEN)
    assert all(r["status"] == "ok" for r in rows)
    r = rows[0]
    # a material: its bulk operator is the isotropic one of its ν, and the
    # roller reading on column ends is that ν; under the clamps it is not
    assert r["bulk_flags"] == "elastic" and r["nu_bulk"] == pytest.approx(ELASTIC_NU, abs=1e-9)
    assert r["nu_roller_column"] == pytest.approx(ELASTIC_NU, abs=1e-9)
    assert r["nu_roller_column_half"] == pytest.approx(ELASTIC_NU, abs=1e-9)
    assert r["nu_gauge_pbd"] < ELASTIC_NU - 0.02
    md = calibration_markdown(rows, SPECIMEN)
    assert "ν_roller column ends" in md and "| square | cn | elastic |" in md


def test_the_published_elastic_roller_numbers_are_recomputed():
    # docs/numbers.json's cal.elastic_* from the roller readings of the
    # sweep's elastic configurations on its 24-unit specimen
    import json
    from pathlib import Path

    from pbd_vs_fem.comparisons.outputs import numbers as nb
    from pbd_vs_fem.comparisons.studies.sweep import SPECIMEN_SIDE

    spec = Specimen(SPECIMEN_SIDE, SPECIMEN_SIDE)
    rows = []
    for c in (c for c in sweep() if c.rule == "elastic"):
        rows.append({"lattice": c.lattice, "neighbourhood": c.neighbourhood, "rule": c.rule, "K": c.K,
                     "model": c.model, "a": LATTICE_PARAMS[c.lattice].a, "specimen": spec.label,
                     "nu_roller_column": roller.roller_nu(c, spec, axis=0, column=True),
                     "nu_roller": roller.roller_nu(c, spec, axis=0)})
    got = nb._elastic_numbers(rows, "")
    published = json.loads((Path(__file__).resolve().parents[2] / "docs" / "numbers.json").read_text(encoding="utf-8"))
    for key, e in got.items():
        assert e["value"] == pytest.approx(published[key]["value"], rel=1e-6, abs=1e-9), key
    assert got["cal.elastic_roller_column_dev"]["value"] <= 0.25 * 1.0 / SPECIMEN_SIDE


@pytest.mark.parametrize("lattice", ["square", "hexagonal"])
def test_a_rigid_rotation_of_the_leaders_leaves_the_elastic_body_unstrained(lattice):
    # linear elasticity holds infinitesimal rotations in its kernel: the
    # body turns rigidly (its frame, a copy of translations, is no body)
    cols = roller.rotation_columns(Config(lattice, "cn", "elastic"), SPECIMEN)
    assert cols["rotation_strain_small"] < 1e-8, cols
    bary = roller.rotation_columns(Config(lattice, "cn", "barycentre"), SPECIMEN)
    assert bary["rotation_strain_small"] > 1.0
