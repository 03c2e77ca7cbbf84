"""The lean P1 space and assembly give the matrices of the textbook ones."""

import numpy as np
import scipy.sparse as sp
import skfem

from pbd_vs_fem.fem.assembly import Assembler, body_force, make_space
from pbd_vs_fem.fem.linear import stiffness, stiffness_parts
from pbd_vs_fem.fem.mesh import mesh_shape
from pbd_vs_fem.fem.problem import project_to_vertices
from pbd_vs_fem.geometry import ASTMD638


def _mesh():
    return mesh_shape(ASTMD638("IV", scale=2.0), 3.0).mesh


def test_p1_space_has_one_point_and_the_stiffness_of_scikit_fem():
    m = _mesh()
    space = make_space(m, 1)
    assert space.dx.shape == (m.nelements, 1)
    lam, mu = 0.7, 0.4
    vb = skfem.Basis(m, skfem.ElementVector(skfem.ElementTriP1()))  # scikit-fem's own 3-point rule

    @skfem.BilinearForm
    def a(u, v, w):
        from skfem.helpers import ddot, sym_grad, trace

        eu, ev = sym_grad(u), sym_grad(v)
        return lam * trace(eu) * trace(ev) + 2 * mu * ddot(eu, ev)

    ref = skfem.asm(a, vb)
    K = stiffness(space, lam, mu)
    assert abs(K - ref).max() <= 1e-12 * abs(ref).max()
    parts = stiffness_parts(space)
    assert abs(parts.combine(lam, mu) - ref).max() <= 1e-12 * abs(ref).max()


def test_assembler_sums_duplicates_as_coo_does():
    for order in (1, 2):
        space = make_space(_mesh(), order)
        n = space.element_dofs.shape[0]
        L = np.random.default_rng(order).normal(size=(n, n, space.mesh.nelements))
        K = Assembler(space).matrix(L)
        d = space.element_dofs
        ref = sp.coo_matrix((L.ravel(), (np.broadcast_to(d[:, None], L.shape).ravel(),
                                         np.broadcast_to(d[None, :], L.shape).ravel())), shape=K.shape).tocsr()
        assert abs(K - ref).max() <= 1e-13 * abs(ref).max()
        assert K.has_sorted_indices


def test_projection_and_body_force_keep_their_exactness_on_the_one_point_rule():
    m = _mesh()
    space = make_space(m, 1)
    # a field constant per element (a P1 stress) projects to the vertices with
    # the exact P1 mass matrix: a constant field stays that constant
    out = project_to_vertices(space, np.full((1, m.nelements, 1), 2.5))
    assert np.allclose(out, 2.5, atol=1e-10)
    # a linear body force integrates exactly: its total is the integral of f
    f = body_force(space, lambda x: np.stack([x[0], 0 * x[0] + 1.0]))
    x, y = m.p
    area = 0.5 * np.abs((x[m.t[1]] - x[m.t[0]]) * (y[m.t[2]] - y[m.t[0]]) - (x[m.t[2]] - x[m.t[0]]) * (y[m.t[1]] - y[m.t[0]]))
    cx = x[m.t].mean(axis=0)
    assert np.isclose(f[0::2].sum(), np.sum(area * cx), rtol=1e-12)
    assert np.isclose(f[1::2].sum(), area.sum(), rtol=1e-12)
