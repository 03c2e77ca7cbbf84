"""The comparison of one case, on FEM fields and PBD states with known answers."""

import math

import numpy as np
import pytest

from pbd_vs_fem import pbd
from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.comparisons.measures import engines
from pbd_vs_fem.comparisons.measures.fields import follower_field
from pbd_vs_fem.comparisons.measures.fit import fit_nu
from pbd_vs_fem.comparisons.measures.metrics import displacement_error
from pbd_vs_fem.comparisons.studies.calibration import Config, Specimen, specimen_case
from pbd_vs_fem.comparisons.studies.compare import compare_case


def _lattice_sites(case):
    m = pbd.build_model(case)
    return follower_field(m.reference, m.reference, m.kind).points


def test_an_fem_field_against_itself_has_error_zero():
    case = specimen_case(Config("hexagonal", "cn", "barycentre"), "tension_x", Specimen(12.0, 12.0))
    pts = _lattice_sites(case)
    d = case.leader_displacements(case.steps)
    scale = case.max_leader_displacement()
    field = engines.FEMField(case, pts)
    u = field.at(d)
    e = displacement_error(u, u, scale)
    assert e.rms == 0 and e.max == 0
    assert field.error_function(u, d, scale)(case.fem.nu) == 0.0


@pytest.mark.parametrize("nu", [-0.4, 0.0, 0.25, 0.45])
def test_nu_fit_recovers_the_nu_of_an_fem_field_sampled_on_lattice_sites(nu):
    case = specimen_case(Config("square", "cn", "barycentre"), "tension_x", Specimen(12.0, 12.0))
    pts = _lattice_sites(case)
    d = case.leader_displacements(case.steps)
    scale = case.max_leader_displacement()
    field = engines.FEMField(case, pts)
    target = field.at(d, nu)
    f = fit_nu(field.error_function(target, d, scale))
    # Brent's xatol is 1e-4; the curve is V-shaped (zero at nu), so the
    # located minimum lies within a few xatol.
    assert f.nu == pytest.approx(nu, abs=3e-4)
    assert f.error_rms < 1e-3


def test_nu_fit_recovers_nu_from_a_finer_mesh_field():
    """No inverse crime: the "PBD" field comes from a finer FEM mesh."""
    case = specimen_case(Config("hexagonal", "cn", "barycentre"), "tension_x", Specimen(12.0, 12.0))
    pts = _lattice_sites(case)
    d = case.leader_displacements(case.steps)
    scale = case.max_leader_displacement()
    fine = engines.fem_solve_case(case, nu=0.3, order=2, h=0.5).displacement_at(pts)
    field = engines.FEMField(case, pts)
    f = fit_nu(field.error_function(fine, d, scale))
    assert f.nu == pytest.approx(0.3, abs=5e-3)
    assert f.error_rms < 1e-3


def test_barycentre_clamped_strip_is_the_nu_zero_continuum(strip_case):
    """The barycentre fixed point of a clamped strip is u_x linear, u_y = 0:
    exactly the nu = 0 elastic solution (no lateral contraction, so the
    clamps restrain nothing), which P2 represents exactly."""
    m = compare_case(strip_case(), lag=False).metrics
    assert m["pbd_state"] == "exact equilibrium"
    assert abs(m["nu_gauge_pbd"]) < 1e-9
    assert abs(m["nu_fit"]) < 1e-3
    assert m["error_rms_at_fit"] < 1e-9
    # and the nu = 0.3 continuum is visibly different
    assert m["error_rms"] > 100 * m["error_rms_at_fit"]
    assert m["nu_gauge_fem"] > 0.2


def test_compare_metrics_contract_and_history():
    comp = compare_case(get_case("shear_square"))
    m = comp.metrics
    for k in ("n_sites", "fem_dofs", "error_rms", "error_max", "nu_fit", "error_rms_at_fit", "pbd_seconds", "fem_seconds"):
        assert isinstance(m[k], (int, float)) and not isinstance(m[k], bool), k
        assert math.isfinite(m[k])
    assert m["case"] == "shear_square" and m["fem_model"] == "linear"
    assert m["n_sites"] == int(np.sum(comp.kind == 1))
    # shear: the gauge ratio means nothing, and says so
    assert m["nu_gauge_pbd"] is None and m["nu_gauge_fem"] is None
    lc = comp.lag
    assert lc.steps[-1] == 100 and 45 in lc.steps  # figure steps included
    # while the leaders move, the relaxation falls further behind its own
    # fixed point at the same load (the leaders run ahead one step at a time)
    assert lc.lag_rms[0] == 0 and np.all(np.diff(lc.lag_rms) > 0)
    assert m["lag_end_error_rms"] == m["error_rms"]
    # energy ratios at every load level of the history
    assert len(m["energy_ratio"]) == len(m["energy_ratio_steps"]) > 5


def test_the_lag_shrinks_once_the_leaders_stop(strip_case):
    """A strip pulled over 20 steps, then left to relax: the distance to the
    fixed point grows during loading and then only shrinks, towards 0."""
    from dataclasses import replace

    from pbd_vs_fem.case import LeaderRegion, Program

    base = strip_case(width=12.0, height=4.0, d=0.12)
    held, pulled = base.leaders
    case = replace(base, steps=600, leaders=(held, LeaderRegion("pulled", pulled.region,
                                                                 Program(velocity=(0.006, 0.0), ramp_steps=20))))
    lc = compare_case(case, lag_every=10).lag
    load, rest = lc.steps <= 20, lc.steps >= 20
    assert np.all(np.diff(lc.lag_rms[load]) > 0)
    assert np.all(np.diff(lc.lag_rms[rest]) < 0)
    assert lc.lag_rms[-1] < 1e-3 * lc.lag_rms[rest][0]


def test_changing_nu_changes_the_error_not_the_fit(strip_case):
    a = compare_case(strip_case().with_fem(nu=0.1), lag=False).metrics
    b = compare_case(strip_case().with_fem(nu=0.4), lag=False).metrics
    assert a["error_rms"] < b["error_rms"]
    assert a["nu_fit"] == pytest.approx(b["nu_fit"], abs=2e-4)


def test_fractured_case_is_reported_not_hidden():
    m = compare_case(get_case("tensile_square_fracture"), lag=False).metrics
    assert m["fractured"] is True and m["broken_bonds"] > 0
    assert "not a continuum" in m["note"]
    assert m["pbd_state"].startswith("final step")
    # nothing holds the sample: FEM moves it rigidly, nu plays no part
    assert m["nu_fit"] is None and m["nu_fit_identifiable"] is False
    assert m["fem_rigid_motion"] is True and "moves rigidly" in m["note"]


def test_neo_hookean_names_its_model(strip_case):
    m = compare_case(strip_case(width=12.0, height=4.0, d=0.6).with_fem(model="neo-hookean"), lag=False,
                     fit_scan=(-0.3, 0.3)).metrics
    assert m["fem_model"] == "neo-hookean"
    # the strip at 5 % stretch: PBD barycentre is still closest to nu ~ 0
    assert abs(m["nu_fit"]) < 0.05


def test_bad_fem_settings_are_refused(strip_case):
    with pytest.raises(ValueError, match="plane strain"):
        strip_case().with_fem(plane="strain", nu=0.7)
    with pytest.raises(ValueError, match="model"):
        strip_case().with_fem(model="hyperelastic")


def test_the_comparison_uses_the_cases_fem_settings(strip_case):
    case = strip_case(width=12.0, height=4.0, d=0.12).with_fem(nu=0.2, order=1, h=2.0)
    comp = compare_case(case, lag=False)
    m = comp.metrics
    assert (m["nu"], m["fem_order"], m["fem_h"], m["fem_plane"], m["fem_model"]) == (0.2, 1, 2.0, "stress", "linear")
    assert comp.fem.nu == 0.2 and comp.fem.order == 1 and comp.fem.plane == "stress" and comp.fem.h == 2.0
    assert m["fem_dofs"] == comp.fem.n_dofs
    # None keeps the case's value; no change is the case itself
    assert case.with_fem(nu=None) is case and case.with_fem(order=2).fem.nu == 0.2


def test_a_case_compared_at_its_last_step_names_that_step(strip_case):
    from dataclasses import replace

    case = replace(strip_case(width=12.0, height=4.0, d=0.12, rule="distance_weighted"), steps=7)
    m = compare_case(case, lag=False).metrics
    assert m["pbd_state"] == "final step 7 of the relaxation"


def test_neo_hookean_nu_fit_warm_started_is_the_cold_one():
    # each Newton solve of the fit starts from the nearest solved (ν, load):
    # the same fields to the Newton tolerance, so the same ν_fit and curve
    case = specimen_case(Config("square", "cn", "barycentre"), "tension_x", Specimen(12.0, 12.0))
    case = case.with_fem(model="neo-hookean")
    m = pbd.build_model(case)
    sites = follower_field(m.reference, pbd.equilibrium(m), m.kind)
    d = case.leader_displacements(case.steps)
    scale = case.max_leader_displacement()
    warm = engines.FEMField(case, sites.points)
    cold = engines.FEMField(case, sites.points)
    cold._nearest = lambda nu, d: None
    fits = [fit_nu(f.error_function(sites.u, d, scale), scan=np.linspace(-0.6, 0.6, 5)) for f in (warm, cold)]
    assert fits[0].nu == pytest.approx(fits[1].nu, abs=1e-6)
    assert fits[0].error_rms == pytest.approx(fits[1].error_rms, abs=1e-8 * fits[1].curve_error.max())
    np.testing.assert_allclose(fits[0].curve_error, fits[1].curve_error, rtol=0, atol=1e-8 * fits[1].curve_error.max())
    assert warm._nearest(0.1, d) is not None  # it had solutions to start from
    # a load history's zero load starts at the reference state, its solution
    assert np.abs(warm.solution(np.zeros_like(d)).u).max() == 0.0
    np.testing.assert_allclose(warm.at(0.5 * d), cold.at(0.5 * d), rtol=0, atol=1e-8 * scale)
