"""The elastic rule converges to linear elasticity under lattice refinement;
the paper's barycentre rule levels off. ν_fit recovers the chosen ν."""

import dataclasses

import numpy as np
import pytest

from pbd_vs_fem.case import FEMSettings, Lattice, Rule
from pbd_vs_fem.comparisons.measures import engines
from pbd_vs_fem.comparisons.measures.fit import fit_nu
from pbd_vs_fem.comparisons.studies import refinement as R

LATTICES = [Lattice("square"), Lattice("hexagonal"), Lattice("centred_rectangular", b=1.5)]


def test_fit_order_recovers_a_known_slope():
    a = np.array([1.0, 0.5, 0.25])
    assert R.fit_order(a, 3.0 * a**1.5) == pytest.approx(1.5, abs=1e-12)


def test_clamped_rectangle_elastic_converges_and_barycentre_levels_off():
    lv = R.study(R.clamped_rectangle(band=1.0), LATTICES, [Rule("elastic"), Rule("barycentre")], h=0.2)
    orders = R.orders(lv)
    err = {(v.lattice, v.rule, v.a): v.error_rms for v in lv}
    for lat in LATTICES:
        k = lat.kind
        # measured: 1.25 (square), 1.03 (hexagonal), 1.25 (centred); the
        # clamp band's corners are rigid-inclusion corners (r^1/2), which
        # bounds the L2 order near 1
        assert orders[(k, "elastic")] > 0.9
        assert orders[(k, "barycentre")] < 0.3
        assert err[(k, "barycentre", 0.25)] > 0.04
        assert err[(k, "barycentre", 0.25)] > 8 * err[(k, "elastic", 0.25)]


def test_astm_dogbone_elastic_error_falls_with_refinement():
    lv = R.study(R.small_astm(scale=6 / 19), LATTICES, [Rule("elastic")], h=0.5)
    orders = R.orders(lv)
    err = {(v.lattice, v.a): v.error_rms for v in lv}
    for lat in LATTICES:
        # the staircase of the fillets and of the narrow section's edges
        # aliases with the spacing, so the order is erratic (measured 1.35,
        # 0.92, 0.59) but positive and the error at a/4 below half that at a
        assert orders[(lat.kind, "elastic")] > 0.5
        assert err[(lat.kind, 0.25)] < 0.5 * err[(lat.kind, 1.0)]


@pytest.mark.parametrize("lattice", LATTICES[:2], ids=["square", "hexagonal"])
def test_nu_fit_recovers_the_chosen_nu_whatever_the_size_and_spacing(lattice):
    nu = 0.3
    dev = {}
    for W, H, f in ((8, 4, 1), (8, 4, 2), (16, 8, 2)):
        c = R.refined(R.clamped_rectangle(W, H, band=1.0, lattice=lattice, rule=Rule("elastic", nu=nu)), f)
        c = dataclasses.replace(c, fem=FEMSettings(nu=nu, h=0.5))
        model, sites = R.pbd_field(c)
        field = engines.FEMField(c, sites.points)
        res = fit_nu(field.error_function(sites.u, c.leader_displacements(c.steps), c.max_leader_displacement()))
        dev[(W, f)] = abs(res.nu - nu)
    # measured: 0.019, 0.007, 0.002 (square); 0.036, 0.009, 0.005 (hexagonal)
    assert max(dev.values()) < 0.04
    assert dev[(16, 2)] < dev[(8, 2)] < dev[(8, 1)]


def test_notched_strip_model_form_residual_shrinks_for_elastic_not_for_barycentre(tmp_path):
    from pbd_vs_fem.casefile import load_case

    case = load_case(R.NOTCHED_STRIP)
    res = R.model_form_residuals(case, [Rule("barycentre"), Rule("elastic")], levels=(1, 2), h=0.8, xatol=2e-2,
                                  scan=(-0.6, -0.3, 0.0, 0.3, 0.45))
    by = {(r.rule, r.a): r for r in res}
    # measured (h = 0.8): barycentre 0.169 -> 0.166 at nu_fit ~ -0.2; elastic 0.062 -> 0.023
    assert by[("barycentre", 0.5)].error_rms_at_fit > 0.9 * by[("barycentre", 1.0)].error_rms_at_fit > 0.1
    assert by[("elastic", 0.5)].error_rms_at_fit < 0.5 * by[("elastic", 1.0)].error_rms_at_fit
    assert abs(by[("elastic", 0.5)].nu_fit - 0.3) < abs(by[("elastic", 1.0)].nu_fit - 0.3)
    assert R.residual_figure(res, tmp_path / "r.png", "t").stat().st_size > 0
