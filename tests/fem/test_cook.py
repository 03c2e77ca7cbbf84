"""Cook's membrane: E = 1, nu = 1/3, plane stress, clamped at x = 0, total
vertical shear 1 on the right edge. The reference vertical displacement
23.96 is that of the middle of the loaded edge, (48, 52)."""

import numpy as np
import pytest

from pbd_vs_fem.fem.assembly import make_space, traction
from pbd_vs_fem.fem.interpolate import PointLocator, vector_matrix
from pbd_vs_fem.fem.linear import stiffness_parts
from pbd_vs_fem.fem.material import lame_parameters
from pbd_vs_fem.fem.mesh import mesh_shape
from pbd_vs_fem.fem.solvers import solve_dirichlet
from pbd_vs_fem.geometry import Polygon

COOK = Polygon(((0, 0), (48, 44), (48, 60), (0, 44)))
REFERENCE = 23.96


def cook_tip(order, h):
    m = mesh_shape(COOK, h).mesh
    space = make_space(m, order)
    lam, mu = lame_parameters(1.0, 1 / 3, "stress")
    K = stiffness_parts(space).combine(lam, mu)
    f = traction(space, m.facets_satisfying(lambda x: np.isclose(x[0], 48)), (0.0, 1 / 16))
    fixed = space.vector.get_dofs(lambda x: np.isclose(x[0], 0)).all()
    u = solve_dirichlet(K, f, fixed, np.zeros(len(fixed)))
    V = vector_matrix(space.scalar, PointLocator(m), [[48.0, 52.0]])
    return float((V @ u)[1]), float(f.sum())


@pytest.mark.parametrize("order, tol", [(1, 0.1), (2, 0.01)])
def test_cook_membrane_converges_to_reference(order, tol):
    hs = (8.0, 4.0, 2.0, 1.0)
    results = [cook_tip(order, h) for h in hs]
    tips = np.array([r[0] for r in results])
    assert all(r[1] == pytest.approx(1.0, rel=1e-12) for r in results)  # total shear 1
    # displacement FE is stiff: the tip value grows with refinement, by
    # shrinking increments (P2 ends a few thousandths above the 4-digit reference)
    steps = np.diff(tips)
    assert np.all(steps > 0)
    assert np.all(steps[1:] < 0.7 * steps[:-1])
    assert abs(tips[-1] - REFERENCE) < tol
