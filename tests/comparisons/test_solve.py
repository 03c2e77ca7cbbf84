"""The shared "solve both engines on a case" step."""

import numpy as np
import pytest

from pbd_vs_fem.case import LeaderRegion
from pbd_vs_fem.comparisons.studies.solve import solve_both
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


def test_the_pbd_half_alone_runs_the_paper_figures_steps(strip_case):
    """`solve_pbd(fixed_point=False)` (the report's paper-like figures) is
    the plain run of the case: the same saved steps and positions, no
    fixed point solved, and a case without followers is not refused."""
    from dataclasses import replace

    from pbd_vs_fem.comparisons.studies.solve import solve_pbd
    from pbd_vs_fem.pbd import build_model, run

    case = replace(strip_case(width=12.0, height=4.0, d=0.12), steps=12, saved_steps=(5, 7))
    s = solve_pbd(case, run=True, every=4, save_steps=True, fixed_point=False)
    direct = run(build_model(case), every=4, save_steps=True, progress=False)
    assert not s.exact and s.x_eq is None and np.isnan(s.equilibrium_seconds)
    assert s.trajectory.steps.tolist() == direct.steps.tolist() == [0, 4, 5, 7, 8, 12]
    np.testing.assert_array_equal(s.trajectory.positions, direct.positions)
    np.testing.assert_array_equal(s.positions, direct.positions[-1])
    everything = replace(case, leaders=(LeaderRegion("all", Box(), case.leaders[1].program),))
    assert solve_pbd(everything, fixed_point=False).trajectory is not None
