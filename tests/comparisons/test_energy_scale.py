"""The energy scale PE1 / W against what theory fixes.

On a square lattice (spacing a) clamped at two opposite edges and pulled
apart, the barycentre fixed point is the uniform strain u_x = eps x, u_y = 0
between the clamps: each of the n_rows = H / a + 1 rows has L / a bonds
stretched by a eps, every bond counted from both ends, so

    PE1 = 2 (H / a + 1) (L / a) (a eps)^2 = 2 (H + a) L eps^2 / a,

and the nu = 0 continuum (which is that same uniform strain, the clamps
restraining nothing) stores W = E eps^2 L H / 2 at E = 1. Hence

    PE1 / W = 4 (1 + a / H)

exactly, at nu = 0 = nu_fit. At nu = 0.3 the clamped continuum stores more,
so an energy computed at the case's nu instead of nu_fit is visibly off.
"""

import numpy as np
import pytest

from pbd_vs_fem.comparisons.measures.energy import energy_scale
from pbd_vs_fem.comparisons.studies.compare import compare_case


def test_spread_is_range_over_mean():
    w = np.array([1.0, 1.0, 1.0])
    e = energy_scale(np.arange(3), np.array([1.0, 2.0, 3.0]), w)
    assert e.mean == pytest.approx(2.0)
    assert e.spread == pytest.approx((3.0 - 1.0) / 2.0)
    assert list(e.ratio) == [1.0, 2.0, 3.0]


def test_levels_below_the_floor_are_left_out():
    e = energy_scale(np.arange(3), np.array([5.0, 2.0, 6.0]), np.array([1e-3, 1.0, 2.0]), floor=1e-2)
    assert list(e.steps) == [1, 2] and e.mean == pytest.approx(2.5)
    e0 = energy_scale(np.arange(2), np.ones(2), np.zeros(2))
    assert len(e0.steps) == 0 and np.isnan(e0.mean) and np.isnan(e0.spread)


@pytest.mark.parametrize("height", [8.0, 4.0])
def test_clamped_strip_pe1_over_w_is_four_times_one_plus_a_over_h(strip_case, height):
    comp = compare_case(strip_case(height=height).with_fem(nu=0.3))
    m = comp.metrics
    assert abs(m["nu_fit"]) < 1e-3 and m["error_rms_at_fit"] < 1e-9
    assert m["energy_nu"] == m["nu_fit"]  # the energy is taken at nu_fit, not at the case's nu
    assert m["energy_ratio_mean"] == pytest.approx(4.0 * (1.0 + 1.0 / height), rel=1e-5)
    assert m["energy_ratio_final"] == pytest.approx(4.0 * (1.0 + 1.0 / height), rel=1e-5)
    assert m["energy_ratio_spread"] == pytest.approx(0.0, abs=1e-9)
    # and the same without the lag run (one load level, the equilibrium)
    m1 = compare_case(strip_case(height=height).with_fem(nu=0.3), lag=False).metrics
    assert m1["energy_ratio_mean"] == pytest.approx(4.0 * (1.0 + 1.0 / height), rel=1e-5)


def test_levels_at_round_off_of_the_largest_are_left_out():
    """A level whose FEM energy is below 1e-14 of the largest is round-off
    (a rigid step), whatever the energies' scale."""
    e = energy_scale(np.arange(3), np.ones(3), np.array([5e-9, 1.0e6, 2.0e6]))
    assert list(e.steps) == [1, 2]
    tiny = energy_scale(np.arange(2), np.ones(2), np.array([1e-16, 1e-3]))  # relative, not absolute
    assert list(tiny.steps) == [0, 1]
