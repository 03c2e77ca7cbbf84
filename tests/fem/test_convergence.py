"""Convergence rates on a manufactured solution.

u = (sin(pi x) sin(pi y), sin(2 pi x) sin(pi y)) on the unit square,
u = 0 on the boundary, body force f = -div sigma(u). Theory: L2 error
O(h^{p+1}), energy error O(h^p) for P_p elements.
"""

import numpy as np
import pytest
import skfem

from pbd_vs_fem.fem.assembly import body_force, make_space
from pbd_vs_fem.fem.linear import stiffness_parts
from pbd_vs_fem.fem.material import lame_parameters
from pbd_vs_fem.fem.solvers import solve_dirichlet

LAM, MU = lame_parameters(1.0, 0.3, "stress")
PI = np.pi


def exact(x):
    X, Y = x[0], x[1]
    return np.stack([np.sin(PI * X) * np.sin(PI * Y), np.sin(2 * PI * X) * np.sin(PI * Y)])


def exact_grad(x):
    X, Y = x[0], x[1]
    return np.stack([
        np.stack([PI * np.cos(PI * X) * np.sin(PI * Y), PI * np.sin(PI * X) * np.cos(PI * Y)]),
        np.stack([2 * PI * np.cos(2 * PI * X) * np.sin(PI * Y), PI * np.sin(2 * PI * X) * np.cos(PI * Y)]),
    ])


def force(x):
    """-div sigma = -[(lam + mu) grad div u + mu lap u]."""
    X, Y = x[0], x[1]
    s, c = np.sin, np.cos
    ddiv_x = -PI**2 * s(PI * X) * s(PI * Y) + 2 * PI**2 * c(2 * PI * X) * c(PI * Y)
    ddiv_y = PI**2 * c(PI * X) * c(PI * Y) - PI**2 * s(2 * PI * X) * s(PI * Y)
    lap_x = -2 * PI**2 * s(PI * X) * s(PI * Y)
    lap_y = -5 * PI**2 * s(2 * PI * X) * s(PI * Y)
    return -np.stack([(LAM + MU) * ddiv_x + MU * lap_x, (LAM + MU) * ddiv_y + MU * lap_y])


def errors(n, order):
    m = skfem.MeshTri.init_symmetric().refined(n)
    space = make_space(m, order)
    K = stiffness_parts(space).combine(LAM, MU)
    f = body_force(make_space(m, order, intorder=2 * order + 4), force)
    fixed = space.vector.get_dofs().all()
    u = solve_dirichlet(K, f, fixed, np.zeros(len(fixed)))
    fine = make_space(m, order, intorder=2 * order + 4)
    x = fine.scalar.mapping.F(fine.scalar.X)
    phi = np.stack([np.asarray(b[0]) for b in fine.scalar.basis])
    ue = u[fine.element_dofs].reshape(phi.shape[0], 2, -1)
    uh = np.einsum("sce,seq->ceq", ue, phi)
    e = exact(x) - uh
    ge = exact_grad(x) - fine.gradient(u)
    eps = 0.5 * (ge + ge.transpose(1, 0, 2, 3))
    tr = eps[0, 0] + eps[1, 1]
    energy = LAM * tr**2 + 2 * MU * np.einsum("ij...,ij...->...", eps, eps)
    h = 1.0 / 2**n
    return h, np.sqrt(np.sum(np.sum(e**2, axis=0) * fine.dx)), np.sqrt(np.sum(energy * fine.dx))


@pytest.mark.parametrize("order, levels", [(1, (3, 4, 5, 6)), (2, (2, 3, 4, 5))])
def test_convergence_rates(order, levels):
    h, eL2, eE = np.array([errors(n, order) for n in levels]).T
    slope_L2 = np.polyfit(np.log(h), np.log(eL2), 1)[0]
    slope_E = np.polyfit(np.log(h), np.log(eE), 1)[0]
    assert slope_L2 == pytest.approx(order + 1, abs=0.1)
    assert slope_E == pytest.approx(order, abs=0.1)
