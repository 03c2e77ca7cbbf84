"""The cost study (comparisons/cost.py): the tables it derives, and its
measurements on a case with a known fixed point."""

import math

import numpy as np
import pytest

from pbd_vs_fem.comparisons.studies.cost import (
    FEMCost,
    RelaxationCost,
    cost_table,
    fem_cost,
    relaxation_cost,
    relaxation_steps,
)


def _fem():
    return FEMCost(order=np.array([1, 1, 2, 2]), h=np.array([2.0, 1.0, 2.0, 1.0]), dofs=np.array([10, 40, 30, 120]),
                   seconds=np.array([0.1, 0.4, 0.2, 0.8]), error_rms=np.array([1e-2, 3e-3, 2e-3, 1e-4]), reference_h=0.5)


def _relax():
    return RelaxationCost(steps=np.array([0, 10, 20, 30]), distance_rms=np.array([1.0, 1e-1, 1e-2, 1e-3]),
                          seconds_per_step=0.5, equilibrium_seconds=0.05)


def test_fem_cost_picks_the_cheapest_run_within_the_tolerance():
    fem = _fem()
    assert fem.seconds_to(1e-2) == (0.1, "P1 h = 2")
    assert fem.seconds_to(5e-3) == (0.2, "P2 h = 2")  # P1 h = 1 also meets it, but costs more
    assert fem.seconds_to(1e-3) == (0.8, "P2 h = 1")
    s, which = fem.seconds_to(1e-5)
    assert math.isnan(s) and which == "none"


def test_relaxation_cost_first_step_within_the_tolerance():
    r = _relax()
    assert r.steps_to(1e-1) == 10 and r.seconds_to(1e-1) == 5.0
    assert r.steps_to(5e-3) == 30 and r.seconds_to(5e-3) == 15.0
    assert math.isnan(r.steps_to(1e-4)) and math.isnan(r.seconds_to(1e-4))


def test_cost_table_rows():
    rows = cost_table(_relax(), _fem(), (1e-2, 1e-5))
    assert rows[0] == {"tolerance": 1e-2, "pbd_relaxation_steps": 20.0, "pbd_relaxation_seconds": 10.0,
                       "pbd_equilibrium_seconds": 0.05, "fem_run": "P1 h = 2", "fem_seconds": 0.1}
    assert math.isnan(rows[1]["pbd_relaxation_steps"]) and rows[1]["fem_run"] == "none"


def test_relaxation_cost_measures_the_distance_to_the_fixed_point(strip_case):
    case = strip_case(width=12.0, height=4.0, d=0.12)
    r = relaxation_cost(case, max_steps=3000, every=100)
    assert r.steps[0] == 0 and r.steps[-1] == 3000
    # from the reference state the followers are u_x = eps x away: RMS over the followers
    xs = np.arange(1.0, 12.0)
    assert r.distance_rms[0] == pytest.approx(np.sqrt(np.mean((0.01 * xs) ** 2)) / 0.12, rel=1e-9)
    assert np.all(np.diff(r.distance_rms) <= 1e-15)  # the Jacobi relaxation of a Laplacian only gets closer
    assert r.distance_rms[-1] < 1e-6
    assert r.seconds_per_step > 0 and r.equilibrium_seconds > 0


def test_relaxation_cost_needs_an_exact_equilibrium(strip_case):
    with pytest.raises(ValueError, match="no exact equilibrium"):
        relaxation_cost(strip_case(rule="distance_weighted"), max_steps=10, every=5)


def test_fem_cost_errors_against_the_reference(strip_case):
    case = strip_case(width=12.0, height=4.0, d=0.12)
    pts = np.array([[3.0, 1.0], [6.0, 2.0], [9.0, 3.0]])
    fem = fem_cost(case, pts, nu=0.3, runs=((1, 2.0), (2, 1.0)), reference_h=1.0)
    assert list(fem.order) == [1, 2] and list(fem.h) == [2.0, 1.0]
    assert fem.error_rms[1] == pytest.approx(0.0, abs=1e-12)  # the reference run itself
    assert fem.error_rms[0] > 1e-4
    assert np.all(fem.seconds > 0) and fem.dofs[1] > fem.dofs[0]


def test_relaxation_steps_count_the_first_step_within_the_tolerance(strip_case):
    # the same count as the distance to the exact fixed point, taken at every step
    case = strip_case(width=12.0, height=4.0, d=0.12)
    tol = 1e-4
    walk = relaxation_cost(case, max_steps=3000, every=1)
    want = walk.steps_to(tol)
    assert 10 < want < 3000
    got = relaxation_steps(case, "jacobi", tol, max_steps=3000)
    assert got.measured and got.steps == want and got.distance < tol and "measured" in got.describe()
    fast = relaxation_steps(case, "chebyshev", tol, max_steps=3000)
    assert fast.measured and fast.steps < 0.5 * want


def test_a_run_that_does_not_arrive_is_extrapolated_on_the_slowest_mode(strip_case):
    # an upper estimate: the modes faster than the slowest one decay faster than rho
    case = strip_case(width=12.0, height=4.0, d=0.12)
    tol = 1e-4
    want = relaxation_cost(case, max_steps=3000, every=1).steps_to(tol)
    short = relaxation_steps(case, "jacobi", tol, max_steps=int(want) // 2)
    assert not short.measured and short.run_steps == int(want) // 2 and short.distance > tol
    assert want - 1 <= short.steps < 1.5 * want and 0 < short.rho < 1  # (the count is the next whole step)
    assert "extrapolated" in short.describe()
