"""Every catalogue case solves by FEM at a coarse size, leaders exactly imposed."""

import numpy as np
import pytest

from pbd_vs_fem import catalogue
from pbd_vs_fem.fem import solve_case


@pytest.mark.parametrize("name", sorted(catalogue.CASES))
def test_catalogue_case_solves(name):
    case = catalogue.get_case(name)
    sol = solve_case(case.with_fem(order=1, h=max(case.fem.h, 3.0)))
    d = case.leader_displacements(case.steps)
    loc = sol.basis.doflocs.T
    owner = np.full(sol.n_dofs, -1)
    for k, r in enumerate(case.leaders):
        owner[(owner < 0) & r.region.contains(loc)] = k
    fixed = sol.fixed_dofs
    assert np.array_equal(np.flatnonzero(owner >= 0), fixed)
    assert np.array_equal(sol.u[fixed], d[owner[fixed], fixed % 2])
    assert np.all(np.isfinite(sol.u))
    assert sol.strain_energy >= -1e-9 * (1 + np.abs(sol.u).max() ** 2)  # rigid motions: zero up to round-off
    # no external load: the leader reactions balance
    total = sum(sol.reactions.values())
    assert np.allclose(total, 0, atol=1e-8 * (1 + max(np.abs(r).max() for r in sol.reactions.values())))
