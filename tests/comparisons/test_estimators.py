"""The estimators on synthetic fields with known answers."""

import math

import numpy as np
import pytest

from pbd_vs_fem.comparisons.measures.energy import energy_scale, total_pe1
from pbd_vs_fem.comparisons.measures.fields import follower_field, mirror_map
from pbd_vs_fem.comparisons.measures.fit import fit_nu
from pbd_vs_fem.comparisons.measures.history import lag_curve
from pbd_vs_fem.comparisons.measures.metrics import displacement_error, gauge_gradient, nu_gauge
from pbd_vs_fem.geometry import Box


def grid(nx=21, ny=11):
    x, y = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float), indexing="ij")
    return np.column_stack([x.ravel(), y.ravel()])


def uniaxial(p, eps, nu, axis=0, yc=5.0, xc=10.0):
    """u of uniaxial stress along `axis` with lateral ratio nu."""
    u = np.zeros_like(p)
    c = np.array([xc, yc])
    u[:, axis] = eps * (p[:, axis] - c[axis])
    u[:, 1 - axis] = -nu * eps * (p[:, 1 - axis] - c[1 - axis])
    return u


def test_a_field_against_itself_has_zero_error():
    p = grid()
    u = uniaxial(p, 0.01, 0.3) + 0.1 * np.sin(p)
    e = displacement_error(u, u, 2.0)
    assert (e.rms, e.max, e.rms_x, e.rms_y, e.max_x, e.max_y) == (0, 0, 0, 0, 0, 0)


def test_error_normalisation_and_components():
    u = np.zeros((4, 2))
    v = np.array([[3.0, 4.0], [0, 0], [0, 0], [0, 0]])
    e = displacement_error(v, u, 5.0)
    assert e.max == pytest.approx(1.0)
    assert e.rms == pytest.approx(math.sqrt(25 / 4) / 5)
    assert e.max_x == pytest.approx(0.6) and e.max_y == pytest.approx(0.8)
    assert e.rms_x == pytest.approx(math.sqrt(9 / 4) / 5)


def test_error_rejects_bad_input():
    with pytest.raises(ValueError, match="shape"):
        displacement_error(np.zeros((3, 2)), np.zeros((4, 2)), 1.0)
    with pytest.raises(ValueError, match="scale"):
        displacement_error(np.zeros((3, 2)), np.zeros((3, 2)), 0.0)


@pytest.mark.parametrize("nu", [-0.5, 0.0, 0.3, 0.49])
@pytest.mark.parametrize("axis", [0, 1])
def test_nu_gauge_reads_a_linear_field_exactly(nu, axis):
    p = grid()
    u = uniaxial(p, 0.02, nu, axis) + np.array([0.3, -0.1])  # plus a translation
    # and a small rigid rotation, which the symmetric part ignores to first order
    w = 1e-9
    u += w * np.column_stack([-p[:, 1], p[:, 0]])
    assert nu_gauge(p, u, Box(5, 15, 2, 8), axis) == pytest.approx(nu, abs=1e-6)


def test_nu_gauge_uses_only_the_gauge_section():
    p = grid()
    u = uniaxial(p, 0.01, 0.25)
    outside = ~Box(5, 15, 0, 10).contains(p)
    u[outside] += 5.0 * np.random.default_rng(0).normal(size=(outside.sum(), 2))
    assert nu_gauge(p, u, Box(5, 15, 0, 10)) == pytest.approx(0.25, abs=1e-12)


def test_nu_gauge_is_undefined_under_shear():
    p = grid()
    u = np.column_stack([0.01 * p[:, 1], np.zeros(len(p))])
    assert math.isnan(nu_gauge(p, u, Box(5, 15, 0, 10)))


def test_gauge_needs_sites():
    p = grid()
    with pytest.raises(ValueError, match="gauge section"):
        gauge_gradient(p, p * 0, Box(100, 200, 0, 1))


def test_fit_recovers_the_nu_of_a_synthetic_family():
    p = grid()
    target = uniaxial(p, 0.01, 0.271)
    scale = 0.1

    def err(nu):
        d = target - uniaxial(p, 0.01, nu)
        return float(np.sqrt(np.mean(np.sum(d * d, axis=1))) / scale)

    f = fit_nu(err)
    assert f.nu == pytest.approx(0.271, abs=2e-4)
    assert f.error_rms < 1e-5
    assert np.all(np.diff(f.curve_nu) > 0) and len(f.curve_nu) == f.evaluations
    assert f.curve_error.min() == f.error_rms


def test_fit_finds_a_minimum_at_the_edge_of_the_scan():
    f = fit_nu(lambda nu: (nu - 0.97) ** 2)
    assert f.nu == pytest.approx(0.97, abs=2e-4)


def test_fit_rejects_bounds_outside_the_2d_range():
    with pytest.raises(ValueError, match="bounds"):
        fit_nu(lambda nu: nu * nu, bounds=(-1.0, 1.0))


def test_energy_ratio_constant_and_drifting():
    s = np.arange(5)
    w = np.array([0.0, 1, 4, 9, 16])
    e = energy_scale(s, 3 * w, w)
    assert e.mean == pytest.approx(3) and e.spread == pytest.approx(0, abs=1e-15)
    assert list(e.steps) == [1, 2, 3, 4]  # the unloaded level is left out
    e2 = energy_scale(s, w * (1 + 0.1 * s), w)
    assert e2.spread > 0.2


def test_total_pe1_sums_the_body_only():
    kind = np.array([0, 1, 1, 2])
    assert total_pe1(np.array([1.0, 2, 3, 100]), kind) == 6
    assert list(total_pe1(np.array([[1.0, 2, 3, 100], [0, 0, 1, 5]]), kind)) == [6, 1]


def test_follower_field_excludes_leaders_and_frame():
    ref = np.arange(8.0).reshape(4, 2)
    pos = ref + np.array([[1, 0], [2, 0], [3, 0], [4, 0]])
    f = follower_field(ref, pos, np.array([0, 1, 2, 1]))
    assert f.points.tolist() == [[2, 3], [6, 7]] and f.u[:, 0].tolist() == [2, 4]


def test_mirror_defect_of_the_held_pulled_strip():
    p = grid()  # x in [0, 20], mid-line x = 10
    d = 0.4
    u = np.column_stack([d * p[:, 0] / 20, 0.01 * np.cos(np.pi * (p[:, 0] - 10) / 20) * (p[:, 1] - 5)])
    lr = mirror_map(p, axis=0, centre=10.0)
    assert np.nanmax(np.abs(lr.defect(u, (d, 0.0)))) < 1e-12
    ud = mirror_map(p, axis=1, centre=5.0).defect(u)
    assert np.nanmax(np.abs(ud)) < 1e-12
    u2 = u + np.column_stack([0.05 * p[:, 0] * (20 - p[:, 0]) / 100 * (p[:, 0] > 10), 0 * p[:, 0]])
    assert np.nanmax(np.abs(lr.defect(u2, (d, 0.0)))) > 1e-3


def test_lag_curve_distances():
    S, M = 3, 5
    a = np.zeros((S, M, 2))
    b = np.ones((S, M, 2))
    lc = lag_curve(np.arange(S), np.ones(S), a, b, 2.0, u_equilibrium=a, end_error_rms=0.5)
    assert np.allclose(lc.error_rms, math.sqrt(2) / 2) and np.allclose(lc.lag_rms, 0)
    summ = lc.summary()
    assert summ["lag_final_step"] == 2 and summ["lag_end_error_rms"] == 0.5


def test_nu_gauge_ignores_an_infinitesimal_rotation_larger_than_the_strain():
    p = grid()
    u = uniaxial(p, 0.001, 0.2) + 0.05 * np.column_stack([-p[:, 1], p[:, 0]])
    assert nu_gauge(p, u, Box(5, 15, 2, 8)) == pytest.approx(0.2, abs=1e-9)


def test_nu_gauge_of_a_rigid_translation_is_undefined():
    p = grid()
    u = np.tile([3.0, 0.0], (len(p), 1)) + 1e-15 * np.random.default_rng(1).normal(size=p.shape)
    assert math.isnan(nu_gauge(p, u, Box(5, 15, 0, 10)))


def test_fit_of_a_flat_curve_is_not_identifiable():
    f = fit_nu(lambda nu: 0.5)
    assert not f.identifiable and math.isnan(f.nu) and f.error_rms == 0.5


def test_mirror_map_interpolates_linear_fields_exactly_off_the_sites():
    p = grid()
    mm = mirror_map(p, axis=0, centre=10.25)  # mirror points fall between sites
    u = np.column_stack([2 * p[:, 0] + p[:, 1], -p[:, 1]])
    got = mm.mirrored(u)
    want = np.column_stack([2 * (20.5 - p[:, 0]) + p[:, 1], -p[:, 1]])
    ok = mm.inside
    assert ok.sum() == len(p) - 11  # the column x = 0 mirrors to 20.5, outside
    assert np.allclose(got[ok], want[ok], atol=1e-12) and np.isnan(got[~ok]).all()


def test_lag_curve_divides_rms_and_max_by_the_scale():
    from pbd_vs_fem.comparisons.measures.history import lag_curve

    u_fem = np.zeros((2, 2, 2))
    u_pbd = np.array([[[3.0, 4.0], [0.0, 0.0]], [[0.0, 1.0], [0.0, 1.0]]])  # |d| = (5, 0), (1, 1)
    u_eq = u_pbd - np.array([[[0.0, 0.0], [6.0, 8.0]], [[0.0, 0.0], [0.0, 0.0]]])
    lc = lag_curve([1, 2], [0.5, 1.0], u_pbd, u_fem, 2.0, u_equilibrium=u_eq)
    np.testing.assert_allclose(lc.error_rms, [math.sqrt(12.5) / 2.0, 0.5], rtol=1e-12)
    np.testing.assert_allclose(lc.error_max, [2.5, 0.5], rtol=1e-12)
    np.testing.assert_allclose(lc.lag_rms, [math.sqrt(50.0) / 2.0, 0.0], rtol=1e-12)
    np.testing.assert_allclose(lc.lag_max, [5.0, 0.0], rtol=1e-12)


def test_fit_refines_within_xatol_inside_the_scans_bracket():
    """SciPy's bounded Brent search inside the bracket of the scan's best
    point: within xatol of the minimiser (0.271 here), on an exact parabola
    and on a smooth curve."""
    f = fit_nu(lambda nu: (nu - 0.271) ** 2 + 1e-3)
    assert abs(f.nu - 0.271) < 1e-4 and f.converged
    g = fit_nu(lambda nu: math.sqrt((nu - 0.271) ** 2 * (1 + nu) + 1e-4), xatol=1e-4)
    assert abs(g.nu - 0.271) <= 1e-4 and g.converged


def test_fit_with_a_minimum_just_inside_the_bound_searches_between_the_scan_and_the_bound():
    """The scan's end is its best and the bound lower still, but the error
    rises again at the bound: the minimum (0.9895, inside the last probe)
    is searched between the scan's end and the bound."""
    f = fit_nu(lambda nu: (nu - 0.9895) ** 2)
    assert abs(f.nu - 0.9895) <= 1e-4 and f.converged


@pytest.mark.parametrize("target, bound", [(1.2, 0.99), (-1.5, -0.99)])
def test_fit_at_a_bound_takes_two_evaluations_past_the_scan(target, bound):
    """An error still falling at the bound: the bound and one point
    2 (sqrt(eps) + xatol / 3) inside it prove the minimiser lies within
    xatol of the bound (Brent's golden steps took about 15 more here)."""
    from pbd_vs_fem.comparisons.measures.fit import NU_SCAN

    f = fit_nu(lambda nu: (nu - target) ** 2)
    assert f.nu == bound and f.converged
    assert f.evaluations == len(NU_SCAN) + 2
    assert abs(f.curve_nu[0 if bound < 0 else -1] - bound) == 0
