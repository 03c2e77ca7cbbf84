"""The elastic rule converges at O(a²) on a row-aligned manufactured case:
the unit square on the square lattice with every boundary site held by one
smooth finite-strain map (`refinement.bent_and_sheared`, Green strain up to
0.79), against P2 FEM with the same map on the whole boundary. No free edge
and no clamp corner, so nothing holds the order below 2 (the clamped
strip's corners give 1.63-1.78). The orders themselves are recomputed at
the published spacings by test_held_numbers.py; here the case's set-up and
an affine map, which both engines and the FEM must return exactly."""

import numpy as np
import pytest

from pbd_vs_fem.case import FEMSettings, Rule
from pbd_vs_fem.comparisons.studies import refinement as R
from pbd_vs_fem.fem.held_boundary import solve_held
from pbd_vs_fem.geometry import Rectangle

def test_every_boundary_site_is_held_at_the_map_and_only_those():
    case = R.held_square(1 / 4, Rule("elastic"))
    model = R.engines.pbd().build_model(case)
    lead = np.asarray(model.reference)[model.leader]
    on_edge = np.isclose(lead, 0.0) | np.isclose(lead, 1.0)
    assert len(lead) == 16 and on_edge.any(axis=1).all()
    d = case.leader_displacements(case.steps)[model.leader_region[model.leader]]
    np.testing.assert_array_equal(d, R.bent_and_sheared(lead))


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
