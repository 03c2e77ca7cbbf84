import numpy as np
import pytest
import scipy.sparse as sp
import skfem

from pbd_vs_fem.fem.assembly import Assembler, make_space, tangent_local
from pbd_vs_fem.fem.linear import stiffness_parts
from pbd_vs_fem.fem.material import lame_3d, lame_parameters, neo_hookean_constants
from pbd_vs_fem.fem.solvers import rigid_body_modes

from fem_cases import distorted_square


def test_lame_parameters_known_values():
    assert lame_parameters(1.0, 1 / 3, "stress") == pytest.approx((0.375, 0.375))
    assert lame_parameters(1.0, 1 / 3, "strain") == pytest.approx((0.75, 0.375))
    assert lame_3d(2.0, 0.25) == pytest.approx((0.8, 0.8))
    # a 2D material may be auxetic or have nu above 1/2 in plane stress
    lam, mu = lame_parameters(1.0, -0.5, "stress")
    assert lam < 0 < lam + mu
    lam, mu = lame_parameters(1.0, 0.9, "stress")
    assert lam / mu == pytest.approx(2 * 0.9 / 0.1)


def test_plane_stress_constants_from_3d_condensation():
    E, nu = 1.7, 0.3
    lam, mu = lame_3d(E, nu)
    assert lame_parameters(E, nu, "stress")[0] == pytest.approx(2 * lam * mu / (lam + 2 * mu))


def test_neo_hookean_constants_branches():
    assert neo_hookean_constants(1.0, 0.3, "stress")[2] is True
    assert neo_hookean_constants(1.0, 0.3, "strain") == pytest.approx((*lame_3d(1.0, 0.3), False))
    lam, mu, c = neo_hookean_constants(1.0, 0.7, "stress")
    assert not c and (lam, mu) == pytest.approx(lame_parameters(1.0, 0.7, "stress"))


@pytest.mark.parametrize("E, nu, plane, match", [
    (1.0, 1.0, "stress", r"outside \(-1, 1\)"),
    (1.0, -1.0, "stress", r"outside \(-1, 1\)"),
    (1.0, 0.5, "strain", r"outside \(-1, 0\.5\)"),
    (0.0, 0.3, "stress", "E must be a positive number, got 0.0"),
    (1.0, "0.3", "stress", "nu must be a number"),
    (1.0, 0.3, "3d", "accepted: stress, strain"),
])
def test_bad_material_input(E, nu, plane, match):
    with pytest.raises(ValueError, match=match):
        lame_parameters(E, nu, plane)


@pytest.mark.parametrize("order", [1, 2])
def test_stiffness_matches_scikit_fem_and_kills_rigid_modes(order):
    from skfem.models.elasticity import linear_elasticity

    m = distorted_square(4, amplitude=0.3)
    space = make_space(m, order)
    K = stiffness_parts(space).combine(0.7, 0.4)
    ref = skfem.asm(linear_elasticity(0.7, 0.4), space.vector)
    assert abs(K - ref).max() < 1e-13
    B = rigid_body_modes(space.doflocs)
    assert np.max(np.abs(K @ B)) < 1e-13
    assert np.linalg.matrix_rank(B) == 3


def test_assembler_matches_coo_assembly():
    m = distorted_square(3)
    space = make_space(m, 2)
    local = np.random.default_rng(0).normal(size=(12, 12, m.nelements))
    d = space.element_dofs
    rows = np.broadcast_to(d[:, None, :], local.shape).ravel()
    cols = np.broadcast_to(d[None, :, :], local.shape).ravel()
    ref = sp.coo_matrix((local.ravel(), (rows, cols)), shape=(space.n_dofs,) * 2).tocsr()
    asm = Assembler(space)
    assert abs(asm.matrix(local) - ref).max() < 1e-13
    a, b = asm.matrix(local), asm.matrix(2 * local)
    assert np.array_equal(a.indices, b.indices) and np.array_equal(a.indptr, b.indptr)
    v = np.random.default_rng(1).normal(size=(12, m.nelements))
    assert np.allclose(asm.vector(v), np.bincount(d.ravel(), weights=v.ravel(), minlength=space.n_dofs))


def test_isotropic_tangent_assembles_to_the_linear_stiffness():
    """The tangent path with the constant isotropic tangent
    A_ijkl = lam d_ij d_kl + mu (d_ik d_jl + d_il d_jk) is the linear stiffness."""
    m = distorted_square(3, amplitude=0.2)
    space = make_space(m, 2)
    lam, mu = 0.7, 0.4
    d = np.eye(2)
    C = (lam * np.einsum("ij,kl->ijkl", d, d) + mu * (np.einsum("ik,jl->ijkl", d, d) + np.einsum("il,jk->ijkl", d, d)))
    A = np.broadcast_to(C[..., None, None], (2, 2, 2, 2, m.nelements, space.dx.shape[1])).copy()
    K = Assembler(space).matrix(tangent_local(space, A))
    ref = stiffness_parts(space).combine(lam, mu)
    assert abs(K - ref).max() < 1e-12 * abs(ref).max()
    assert abs(K - 2 * ref).max() > 0.1 * abs(ref).max()  # and the comparison can fail
