"""The elastic rule converges at O(a²) on a row-aligned manufactured case:
the unit square on the square lattice with every boundary site held by one
smooth finite-strain map (`refinement.bent_and_sheared`, Green strain up to
0.79), against P2 FEM with the same map on the whole boundary. No free edge
and no clamp corner, so nothing holds the order below 2 (the clamped
strip's corners give 1.63-1.78)."""

import numpy as np
import pytest

from pbd_vs_fem.case import FEMSettings, Rule
from pbd_vs_fem.comparisons.studies import refinement as R
from pbd_vs_fem.fem.held_boundary import solve_held
from pbd_vs_fem.geometry import Rectangle

SPACINGS = (1 / 8, 1 / 16, 1 / 32)
#: The FEM reference's mesh size in the test (the study takes 1/48; at
#: a = 1/32 the two references give errors 0.6 % apart, h = 1/48 and 1/96
#: 0.05 %).
H = 1 / 32


@pytest.fixture(scope="module")
def neo_hookean():
    return R.held_refinement(Rule("elastic", model="neo-hookean"), SPACINGS, h=H)


def test_every_boundary_site_is_held_at_the_map_and_only_those():
    case = R.held_square(1 / 4, Rule("elastic"))
    model = R.engines.pbd().build_model(case)
    lead = np.asarray(model.reference)[model.leader]
    on_edge = np.isclose(lead, 0.0) | np.isclose(lead, 1.0)
    assert len(lead) == 16 and on_edge.any(axis=1).all()
    d = case.leader_displacements(case.steps)[model.leader_region[model.leader]]
    np.testing.assert_array_equal(d, R.bent_and_sheared(lead))


def test_the_neo_hookean_rule_converges_to_neo_hookean_fem_at_second_order(neo_hookean):
    order = R.local_orders(neo_hookean)
    # measured: RMS / largest boundary displacement 1.05e-3, 2.67e-4,
    # 6.78e-5; orders 1.968, 1.980 (against h = 1/96 from a = 1/4 to 1/64:
    # 1.958, 1.967, 1.973, 1.980, rising to 2)
    assert 1.9 < order[-1] < 2.1
    assert order[-1] > order[0] > 1.9
    assert neo_hookean[-1].error_rms < 1e-4


def test_the_linear_rule_converges_to_linear_fem_at_second_order():
    lv = R.held_refinement(Rule("elastic", model="linear"), SPACINGS, h=H)
    order = R.local_orders(lv)
    # measured: 1.01e-3, 2.75e-4, 7.14e-5; orders 1.883, 1.943 (1.96 at 1/64)
    assert 1.9 < order[-1] < 2.1
    assert order[-1] > order[0]


def test_the_map_is_finite_strain_the_linear_rule_misses_neo_hookean_fem(neo_hookean):
    # the linear rule at the finest spacing stands 2.0e-2 from neo-Hookean
    # FEM, 300 times the neo-Hookean rule's error there: the case tells the
    # two energies apart
    lin = R.held_refinement(Rule("elastic", model="linear"), SPACINGS[-1:], h=H, reference_model="neo-hookean")
    assert lin[0].error_rms > 100 * neo_hookean[-1].error_rms


@pytest.mark.parametrize("model", ["linear", "neo-hookean"])
def test_the_fem_reference_holds_an_affine_map_exactly_both_engines_too(model):
    # a homogeneous deformation is in equilibrium with no body force in any
    # hyperelastic material: FEM and the rule must both return it
    G = np.array([[0.3, 0.2], [-0.1, 0.15]])

    def affine(q, side=1.0):
        return np.asarray(q) @ G.T

    ref = solve_held(Rectangle(1.0, 1.0), affine, FEMSettings(model=model, order=2, h=0.25))
    q = np.random.default_rng(0).uniform(0.05, 0.95, (20, 2))
    np.testing.assert_allclose(ref.displacement_at(q), affine(q), atol=1e-10)
    lv = R.held_refinement(Rule("elastic", model=model), (1 / 4,), h=0.25, displacement=affine)
    assert lv[0].error_rms < 1e-10
