"""Patch tests: a uniform strain state is reproduced exactly on a distorted mesh."""

import numpy as np
import pytest

from pbd_vs_fem.fem.assembly import make_space, traction
from pbd_vs_fem.fem.linear import energy_density, stiffness_parts, strain
from pbd_vs_fem.fem.material import lame_parameters
from pbd_vs_fem.fem.solvers import solve_dirichlet

from fem_cases import distorted_square


def field_dofs(space, u):
    """DOF vector of the vector field u(x) -> (n, 2), x (n, 2) (Lagrange DOFs)."""
    x = space.doflocs
    return u(x)[np.arange(len(x)), np.arange(len(x)) % 2]


@pytest.fixture(scope="module")
def mesh():
    return distorted_square(6, amplitude=0.3, seed=3, L=2.0)


def test_distorted_mesh_is_really_distorted(mesh):
    interior = mesh.interior_nodes()
    grid = np.round(mesh.p[:, interior] / (2.0 / 6))
    assert np.max(np.abs(mesh.p[:, interior] - grid * 2.0 / 6)) > 0.05


@pytest.mark.parametrize("order", [1, 2])
def test_dirichlet_patch_affine_field_exact(mesh, order):
    space = make_space(mesh, order)
    lam, mu = lame_parameters(1.0, 0.3, "stress")
    K = stiffness_parts(space).combine(lam, mu)
    a = np.array([0.1, -0.2])
    G = np.array([[0.01, 0.03], [-0.02, 0.015]])
    exact = field_dofs(space, lambda x: a + x @ G.T)
    fixed = space.vector.get_dofs().all()  # every boundary DOF, edge DOFs included
    u = solve_dirichlet(K, np.zeros(space.n_dofs), fixed, exact[fixed])
    assert np.max(np.abs(u - exact)) < 1e-13
    eps = strain(space, u)
    sym = 0.5 * (G + G.T)
    assert np.max(np.abs(eps - sym[:, :, None, None])) < 1e-13


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("plane", ["stress", "strain"])
def test_traction_patch_uniaxial(mesh, order, plane):
    """Rollers on x = 0 and y = 0, traction s0 on x = L: uniaxial stress."""
    E, nu, s0, L = 3.0, 0.3, 0.05, 2.0
    space = make_space(mesh, order)
    lam, mu = lame_parameters(E, nu, plane)
    K = stiffness_parts(space).combine(lam, mu)
    vb = space.vector
    left = vb.get_dofs(lambda x: np.isclose(x[0], 0)).all(["u^1"])
    bottom = vb.get_dofs(lambda x: np.isclose(x[1], 0)).all(["u^2"])
    fixed = np.union1d(left, bottom)
    f = traction(space, mesh.facets_satisfying(lambda x: np.isclose(x[0], L)), (s0, 0.0))
    u = solve_dirichlet(K, f, fixed, np.zeros(len(fixed)))
    eps = strain(space, u)
    Eeff = E if plane == "stress" else E / (1 - nu * nu)
    exx = s0 / Eeff
    eyy = -(nu if plane == "stress" else nu / (1 - nu)) * exx  # -eps_yy / eps_xx under uniaxial stress
    assert np.max(np.abs(eps[0, 0] - exx)) < 1e-13
    assert np.max(np.abs(eps[1, 1] - eyy)) < 1e-13
    assert np.max(np.abs(eps[0, 1])) < 1e-13
    exact = field_dofs(space, lambda x: x * [exx, eyy])
    assert np.max(np.abs(u - exact)) < 1e-13
    # reaction on the left rollers balances the applied force s0 * L
    r = K @ u - f
    assert r[left].sum() == pytest.approx(-s0 * L, rel=1e-12)
    # energy: 1/2 s0 exx * area, both as 1/2 u.f and as the integral of W
    U = 0.5 * s0 * exx * L * L
    assert 0.5 * u @ f == pytest.approx(U, rel=1e-12)
    assert np.sum(energy_density(eps, lam, mu) * space.dx) == pytest.approx(U, rel=1e-12)
