"""The shared "solve both engines on a case" step."""

import numpy as np
import pytest

from pbd_vs_fem.case import LeaderRegion
from pbd_vs_fem.comparisons.solve import solve_both
from pbd_vs_fem.geometry import Box


def test_a_linear_rule_is_compared_at_its_exact_fixed_point(strip_case):
    case = strip_case(width=12.0, height=4.0, d=0.12)
    s = solve_both(case)
    assert s.exact and s.trajectory is None and s.fem_case is case
    np.testing.assert_array_equal(s.positions, s.x_eq)
    f = s.kind == 1
    np.testing.assert_allclose(s.sites.u[:, 0], 0.01 * s.reference[f, 0], atol=1e-12)  # u_x = eps x
    np.testing.assert_allclose(s.sites.points, s.reference[f])
    assert s.pbd_seconds == s.equilibrium_seconds >= s.build_seconds > 0
    # the FEM field is set up at the followers, on the case's settings
    u = s.field.at(case.leader_displacements(case.steps), 0.0)
    np.testing.assert_allclose(u, s.sites.u, atol=1e-9)  # the nu = 0 continuum is that same field
    r = solve_both(case, run=True, steps=30, every=10)
    assert list(r.trajectory.steps) == [0, 10, 20, 30]
    np.testing.assert_array_equal(r.positions, s.x_eq)  # the run does not replace the fixed point


def test_a_rule_without_fixed_point_is_compared_at_its_last_step(strip_case):
    case = strip_case(width=12.0, height=4.0, d=0.12, rule="distance_weighted")
    s = solve_both(case, every=None)
    assert not s.exact and s.x_eq is None and np.isnan(s.equilibrium_seconds)
    np.testing.assert_array_equal(s.positions, s.trajectory.positions[-1])
    assert s.pbd_seconds == pytest.approx(s.build_seconds + s.trajectory.seconds)
    with pytest.raises(ValueError, match="no exact equilibrium"):
        solve_both(case, require_exact=True)


def test_a_case_without_followers_is_refused(strip_case):
    from dataclasses import replace

    case = strip_case(width=4.0, height=2.0)
    everything = replace(case, leaders=(LeaderRegion("all", Box(), case.leaders[1].program),))
    with pytest.raises(ValueError, match="no follower sites"):
        solve_both(everything)
